"""Recording and training overhead of `dynshift collect`, measured side by side.

1. Recording: a fixed policy (an untrained SAC actor) stepped by a plain loop in HalfCheetah-v5
   and Hopper-v5,
   against `rollout` + `write_dataset` (Minari file included) with the same policy and steps.
2. Training: `SACRun.train` (chunks, checkpoints, buffers, evaluation) against plain
   `SAC.learn` with SB3's `EvalCallback` at the same period and episodes.
3. Labels: recording a shifted env with simulator states (what `collect` writes) against the
   same plus dynamics-gap labels against the stock env (`collect --label-target`), and
   against recording without states (dynshift before labels).

    python benchmarks/bench_collect.py [--record-steps 50000] [--sac-steps 12000]
        [--only recording|training|labels] [--write FILE]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

import gymnasium

sys.path.insert(0, str(Path(__file__).parent))
from bench_envs import write_section

from dynshift import data as datasets
from dynshift.data.labels import Labeller, target_env
from dynshift.data.rollouts import recorded_rollout, rollout
from dynshift.data.sac import NumpyActor, SACConfig, SACRun, sampling
from dynshift.data.sim_state import STATE_KEY

SECTION = "## Collection (bench_collect.py)"


def plain_loop(env: gymnasium.Env, policy, steps: int) -> float:
    obs, _ = env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        if terminated or truncated:
            obs, _ = env.reset()
    return steps / (time.perf_counter() - start)


def recorded(env: gymnasium.Env, policy, steps: int, i: int) -> tuple[float, int]:
    start = time.perf_counter()
    data = rollout(env, policy, steps, seed=0)
    info = datasets.DatasetInfo(env.spec, env.spec, 0.0, 1.0, "benchmark", {}, "bench")
    datasets.write_dataset(f"bench/record{i}-v0", data, info)
    return steps / (time.perf_counter() - start), len(data.episode_bounds())


def bench_recording(env_id: str, steps: int) -> dict[str, float]:
    """Median over 3 alternating rounds of plain stepping and recording."""
    from stable_baselines3 import SAC

    env = gymnasium.make(env_id)
    actor = NumpyActor.from_sac(SAC("MlpPolicy", env, seed=0, device="cpu"))
    plain, rec = [], []
    with tempfile.TemporaryDirectory() as root:
        os.environ["MINARI_DATASETS_PATH"] = root
        for i in range(3):
            plain.append(plain_loop(env, sampling(actor, 0), steps))
            sps, episodes = recorded(env, sampling(actor, 0), steps, i)
            rec.append(sps)
    ratios = sorted(r / p for r, p in zip(rec, plain, strict=True))
    return {
        "env": env_id,
        "plain": sorted(plain)[1],
        "recorded": sorted(rec)[1],
        "ratio": ratios[1],
        "episodes": episodes,
    }


def _record_variant(env: gymnasium.Env, policy, steps: int, variant: str, i: int) -> float:
    """Seconds to record and write `steps` transitions: plain, +states, or +states+labels."""
    start = time.perf_counter()
    infos: dict = {}
    if variant == "plain":
        data = rollout(env, policy, steps, seed=0)
    else:
        stock = env.spec.kwargs["base_env"] if env.spec else "hopper"
        labeller = Labeller(env, target_env(stock)) if variant == "labelled" else None
        data, states = recorded_rollout(env, policy, steps, 0, labeller)
        infos[STATE_KEY] = (states.before, states.after)
        if labeller:
            infos.update(labeller.labels(data.next_observations).step_infos())
    info = datasets.DatasetInfo(env.spec, env.spec, 0.0, 1.0, "benchmark", {}, "bench")
    datasets.write_dataset(f"bench/{variant}{i}-v0", data, info, step_infos=infos)
    return time.perf_counter() - start


def bench_labels(preset: str, steps: int, rounds: int = 3) -> dict[str, float]:
    """Medians over alternating rounds of the three recording variants."""
    from stable_baselines3 import SAC

    import dynshift

    env = dynshift.make_env(preset)
    actor = NumpyActor.from_sac(SAC("MlpPolicy", env, seed=0, device="cpu"))
    times: dict[str, list[float]] = {"plain": [], "states": [], "labelled": []}
    with tempfile.TemporaryDirectory() as root:
        os.environ["MINARI_DATASETS_PATH"] = root
        for i in range(rounds):
            for variant in times:
                times[variant].append(_record_variant(env, sampling(actor, 0), steps, variant, i))
    med = {k: statistics.median(v) for k, v in times.items()}
    labelled_ratio = statistics.median(
        [lab / st for lab, st in zip(times["labelled"], times["states"], strict=True)]
    )
    states_ratio = statistics.median(
        [st / pl for st, pl in zip(times["states"], times["plain"], strict=True)]
    )
    return {"preset": preset, **med, "labelled_ratio": labelled_ratio, "states_ratio": states_ratio}


def render_labels(rows: list[dict], steps: int) -> str:
    lines = [
        "## Labels (bench_collect.py --only labels)",
        "",
        f"{date.today()}, {platform.machine()}, Python {platform.python_version()}, "
        f"{os.cpu_count()} cores. Command: `python benchmarks/bench_collect.py --only labels`.",
        "",
        f"Recording {steps} steps of a fixed policy (an untrained SAC actor) in a shifted env "
        "and writing the Minari dataset; seconds, medians of 3 alternating rounds; ratios are "
        "medians of per-round ratios.",
        "",
        "| source -> label target | no states (s) | with states (s) | labelled (s) "
        "| labelled / with states | goal | with states / no states |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['preset']} -> stock | {r['plain']:.2f} | {r['states']:.2f} | "
            f"{r['labelled']:.2f} | {r['labelled_ratio']:.2f}x | <= 1.3x | "
            f"{r['states_ratio']:.2f}x |"
        )
    lines += [
        "",
        "Labelled = what `collect --label-target` does: every 2048 recorded steps go to a "
        "background worker that replays them in the target model from their recorded states "
        "with MuJoCo's threaded `rollout` (GIL released, the cores the recording leaves), "
        "while the one-thread recording goes on. HalfCheetah's episodes are the full 1000 "
        "steps (little writing: the worst case for the ratio), the untrained Hopper falls "
        "after about 20 steps.",
        "",
    ]
    return "\n".join(lines)


def bench_training(steps: int, rounds: int = 2) -> dict[str, float]:
    """Same seed and settings, alternating; plus the per-chunk cost of a full-size buffer."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import EvalCallback

    sac = SACConfig(
        total_steps=steps, learning_starts=steps // 6, eval_every=steps // 3, eval_episodes=2
    )
    ours, plain = [], []
    for _ in range(rounds):
        with tempfile.TemporaryDirectory() as work:
            start = time.perf_counter()
            SACRun(Path(work), "hopper", "", 0, sac, device="cpu").train()
            ours.append(time.perf_counter() - start)
        start = time.perf_counter()
        model = SAC(
            "MlpPolicy", gymnasium.make("Hopper-v5"), seed=0, device="cpu", **sac.sb3_kwargs()
        )
        callback = EvalCallback(
            gymnasium.make("Hopper-v5"),
            eval_freq=sac.eval_every,
            n_eval_episodes=sac.eval_episodes,
            verbose=0,
        )
        model.learn(steps, callback=callback)
        plain.append(time.perf_counter() - start)
    # At full scale a chunk also saves and reloads a 1e6-transition buffer and the model.
    full = SAC("MlpPolicy", gymnasium.make("Hopper-v5"), device="cpu", **SACConfig().sb3_kwargs())
    with tempfile.TemporaryDirectory() as work:
        start = time.perf_counter()
        full.save(Path(work) / "m.zip")
        full.save_replay_buffer(Path(work) / "b.pkl")
        SAC.load(Path(work) / "m.zip", device="cpu").load_replay_buffer(Path(work) / "b.pkl")
        chunk_io = time.perf_counter() - start
    chunk_s = SACConfig().eval_every / (steps / statistics.median(plain))
    return {
        "ours_s": statistics.median(ours),
        "plain_s": statistics.median(plain),
        "overhead": statistics.median(ours) / statistics.median(plain) - 1.0,
        "chunk_io_s": chunk_io,
        "chunk_s": chunk_s,
    }


def render(recs: list[dict], train: dict[str, float], rec_steps: int, sac_steps: int) -> str:
    lines = [
        SECTION,
        "",
        f"{date.today()}, {platform.machine()}, Python {platform.python_version()}, "
        f"{os.cpu_count()} cores. Command: `python benchmarks/bench_collect.py`.",
        "",
        "| measurement | dynshift | plain | ratio / overhead | goal |",
        "|---|---|---|---|---|",
    ]
    for r in recs:
        lines.append(
            f"| record {rec_steps} {r['env']} steps ({r['episodes']} episodes), fixed policy "
            f"(steps/s) | {r['recorded']:,.0f} | {r['plain']:,.0f} | {r['ratio']:.2f}x | >= 0.8x |"
        )
    lines += [
        f"| SAC {sac_steps} steps, 3 chunks with evaluations, median of 2 (s) | "
        f"{train['ours_s']:.1f} | "
        f"{train['plain_s']:.1f} | {100 * train['overhead']:+.1f}% | <= +5% |",
        f"| full scale: save + reload of model and a 1e6 buffer per 10000-step chunk (s) | "
        f"{train['chunk_io_s']:.1f} | {train['chunk_s']:.0f} s per chunk | "
        f"{100 * train['chunk_io_s'] / train['chunk_s']:+.1f}% | <= +5% |",
        "",
        "Recording = `rollout` into arrays plus `write_dataset` (EpisodeBuffers, "
        "`create_dataset_from_buffers`, provenance, atomic rename); medians of 3 alternating "
        "rounds. The fixed policy is an untrained SAC actor: in HalfCheetah its episodes are "
        "the full 1000 steps, in Hopper it falls after about 22 steps, the worst case for "
        "Minari's layout of one HDF5 group per episode (about 1.3 ms each, five h5py "
        "`create_dataset` calls). Training = chunked `SACRun.train` (checkpoint, replay buffer "
        "and run.json per chunk, NumPy evaluation) against `SAC.learn` with SB3's `EvalCallback`.",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--record-steps", type=int, default=50_000)
    parser.add_argument("--sac-steps", type=int, default=12000)
    parser.add_argument("--only", choices=("recording", "training", "labels"), default=None)
    parser.add_argument("--write", type=Path, default=None)
    args = parser.parse_args()
    texts = []
    if args.only in (None, "recording", "training"):
        recs = [bench_recording(env, args.record_steps) for env in ("HalfCheetah-v5", "Hopper-v5")]
        train = bench_training(args.sac_steps)
        texts.append(render(recs, train, args.record_steps, args.sac_steps))
    if args.only in (None, "labels"):
        steps = args.record_steps // 2
        rows = [bench_labels(p, steps) for p in ("halfcheetah-broken", "hopper-morph")]
        texts.append(render_labels(rows, steps))
    for text in texts:
        print(text)
        if args.write:
            write_section(args.write, text)


if __name__ == "__main__":
    main()
