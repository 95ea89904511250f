"""d3rlpy 2.8.1's IQL on a dynshift dataset, evaluated exactly as `dynshift train` evaluates.

The outside learner of the collapse experiment (docs/offline.md, "Why IQL fell"): the rows are
the dataset's own (`load_d3rlpy`, every transition present and aligned), the schedule is
dynshift's (the actor's cosine decay over `--horizon` steps, stopped at `--steps`), and every
`--eval-every` steps the deterministic policy plays `--eval-episodes` episodes of the target's
eval env from ``reset(seed=10000 + step + e)``, the seeds `dynshift train` uses. The run folder
gets metrics.csv (one row per evaluation) and run.json (config, data hash, versions).

d3rlpy pins gymnasium 1.0.0, so this runs in an environment of its own (as CI's d3rlpy check):

    python3 -m venv d3 && d3/bin/pip install torch==2.13.0 && d3/bin/pip install -e . d3rlpy==2.8.1
    d3/bin/python pipelines/learner_d3rlpy.py --dataset ID --seed 0 --out DIR [--reward-scaler none]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import d3rlpy
import gymnasium
import numpy as np
import torch
from d3rlpy.logging import NoopAdapterFactory

from dynshift.core.files import atomic_file
from dynshift.core.provenance import machine
from dynshift.data.minari_io import eval_env_spec, load, versions
from dynshift.filtering.d3rlpy_io import d3rlpy_arrays, kept_transitions
from dynshift.offline.compare import d4rl_references
from dynshift.offline.train import reference_scores, write_metrics


def evaluate(algo: d3rlpy.algos.IQL, spec: gymnasium.envs.registration.EnvSpec, step: int,
             episodes: int) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Returns and lengths of the deterministic policy, episode e from reset(seed=10000+step+e)."""
    returns, lengths = np.zeros(episodes), np.zeros(episodes, dtype=int)
    for e in range(episodes):
        env = gymnasium.make(spec)
        obs, _ = env.reset(seed=10_000 + step + e)
        done = False
        while not done:
            action = algo.predict(np.asarray(obs, dtype=np.float32)[None])[0]
            obs, reward, terminated, truncated, _ = env.step(action)
            returns[e] += float(reward)
            lengths[e] += 1
            done = terminated or truncated
    return returns, lengths


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=150_000)
    parser.add_argument("--horizon", type=int, default=300_000)
    parser.add_argument("--eval-every", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--reward-scaler", choices=("returns", "none"), default="returns")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()

    stored = load(args.dataset)
    data = kept_transitions(stored)
    dataset = d3rlpy.dataset.MDPDataset(**d3rlpy_arrays(data))
    spec = eval_env_spec(stored) or stored.spec.env_spec
    refs = reference_scores(stored)
    d3rlpy.seed(args.seed)
    scaler = (
        d3rlpy.preprocessing.ReturnBasedRewardScaler(multiplier=1000.0)
        if args.reward_scaler == "returns"
        else None
    )
    # d3rlpy's reproduction script for IQL (reproductions/offline/iql.py), its horizon ours
    config = d3rlpy.algos.IQLConfig(
        actor_learning_rate=3e-4,
        critic_learning_rate=3e-4,
        actor_optim_factory=d3rlpy.optimizers.AdamFactory(
            lr_scheduler_factory=d3rlpy.optimizers.CosineAnnealingLRFactory(T_max=args.horizon)
        ),
        batch_size=256,
        weight_temp=3.0,
        max_weight=100.0,
        expectile=0.7,
        reward_scaler=scaler,
    )
    algo = config.create(device="cpu:0")
    rows: list[dict[str, float]] = []
    began = time.perf_counter()
    work = args.out.parent / f".{args.out.name}.partial"
    work.mkdir(parents=True, exist_ok=True)

    def on_epoch(algo: d3rlpy.algos.IQL, epoch: int, total_step: int) -> None:
        returns, lengths = evaluate(algo, spec, total_step, args.eval_episodes)
        lo, hi = d4rl_references({"reference_scores": refs, "eval_env": spec.id})
        rows.append(
            {
                "step": total_step,
                "d4rl_score": float(np.mean(100 * (returns - lo) / (hi - lo))),
                "return": float(returns.mean()),
                "return_std": float(returns.std()),
                "length_mean": float(lengths.mean()),
                "length_min": int(lengths.min()),
                "seconds": time.perf_counter() - began,
            }
        )
        print(json.dumps(rows[-1]), flush=True)
        atomic_file(work / "metrics.csv", lambda path: write_metrics(path, rows))

    algo.fit(
        dataset,
        n_steps=args.steps,
        n_steps_per_epoch=args.eval_every,
        show_progress=False,
        logger_adapter=NoopAdapterFactory(),
        save_interval=10**9,
        epoch_callback=on_epoch,
    )
    record = {
        "learner": "d3rlpy IQL",
        "config": {**vars(args), "out": str(args.out), "d3rlpy": config.serialize()},
        "target": {"id": args.dataset, "content_sha256": data.content_hash()},
        "rows_seen_by_d3rlpy": int(dataset.transition_count),
        "eval_env": spec.id,
        "reference_scores": refs,
        "seconds": time.perf_counter() - began,
        "versions": {**versions(), "d3rlpy": d3rlpy.__version__, "torch": torch.__version__},
        "machine": machine(),
    }
    (work / "run.json").write_text(json.dumps(record, indent=2, default=str) + "\n")
    if args.out.exists():
        raise SystemExit(f"{args.out} exists; the run is left in {work}")
    work.rename(args.out)


if __name__ == "__main__":
    main()
