"""`dynshift train` and `dynshift compare`: IQL runs scored on the target env, and their table.

A run folder holds ``run.json`` (config, datasets and their hashes, final score), ``metrics.csv``
(step, normalised score, losses), ``policy.pt`` (actor state dict and state normaliser, tensors
only), ``curve.png`` and, for igdf and dara without ``--scorer-model``, the scorer it trained.
It is built in a temp folder and renamed into place when training ends.
"""

from __future__ import annotations

import csv
import json
import time
from collections import defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch

from dynshift import datasets
from dynshift.datasets import Transitions
from dynshift.errors import DynshiftError
from dynshift.offline.iql import IQL, IQLConfig
from dynshift.offline.sampling import METHODS, Arrays, Sampler, dara_rewards
from dynshift.rollouts import episode_returns
from dynshift.scoring import load_scorer, make_scorer
from dynshift.scoring.base import Normaliser, check_data
from dynshift.variants import atomic_dir

ProgressHook = Any  # (step, total, last normalised score) -> None


@dataclass(frozen=True)
class TrainConfig:
    """One offline RL run.

    Attributes:
        target: Target dataset id (its eval env scores the policy).
        source: Source dataset id (a curated one for igdf-static). Optional for target-only,
            which ignores its data but records it, so that its runs share the task row.
        method: One of `METHODS`.
        scorer_model: A scorer saved by `dynshift filter --save-model` (igdf, dara).
        xi: Kept fraction of each step's source sample (igdf).
        alpha: Weight scale of kept source rows in the Q loss (igdf).
        eta: DARA's reward-correction coefficient.
        eval_every: Gradient steps between evaluations.
        eval_episodes: Episodes per evaluation.
        iql: IQL hyper-parameters (steps, seed, ...).
    """

    target: str
    method: str
    source: str | None = None
    scorer_model: Path | None = None
    xi: float = 0.25
    alpha: float = 1.0
    eta: float = 0.1
    eval_every: int = 5000
    eval_episodes: int = 10
    iql: IQLConfig = field(default_factory=IQLConfig)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise DynshiftError(f"unknown method {self.method!r}; valid: {', '.join(METHODS)}")
        if self.method != "target-only" and not self.source:
            raise DynshiftError(f"method {self.method} needs --source")
        if self.eval_every < 1 or self.eval_episodes < 1:
            raise DynshiftError("--eval-every and --eval-episodes must be >= 1")


def evaluate(
    actor: Any, env: gymnasium.Env, norm: Normaliser, episodes: int, seed: int
) -> list[float]:
    """Returns of the deterministic (mean) action in `env`."""
    mean, std = torch.from_numpy(norm.mean), torch.from_numpy(norm.std)

    def policy(obs: np.ndarray) -> np.ndarray:
        s = (torch.as_tensor(obs, dtype=torch.float32) - mean) / std
        return actor.act(s[None])[0].numpy()

    return episode_returns(env, policy, episodes, seed)


def _scores(
    config: TrainConfig, target: Transitions, source: Transitions, folder: Path
) -> np.ndarray | None:
    """h for igdf, delta for dara: from the given scorer or one trained (and saved) here."""
    if config.method not in ("igdf", "dara"):
        return None
    if config.scorer_model is not None:
        scorer = load_scorer(config.scorer_model)
        kind = scorer.config_dict()["scorer"]
        if (config.method == "dara") != (kind == "dara"):
            raise DynshiftError(
                f"--scorer-model holds a {kind} scorer; method {config.method} "
                f"needs {'dara' if config.method == 'dara' else 'igdf'}"
            )
    else:
        scorer = make_scorer(config.method, seed=config.iql.seed)
        scorer.fit(target, source)
        scorer.save(folder / "scorer")
    return scorer.score(source)


def _task_source(config: TrainConfig, source_ds: Any) -> str | None:
    """The source id of the task row: for igdf-static, the dataset the curated one came from.

    A curated source is a view of the original one, so its runs belong in the same row as the
    other methods' (the run's own `source.id` still names the curated dataset).
    """
    if config.method == "igdf-static" and source_ds is not None:
        origin = datasets.provenance(source_ds).get("filter", {}).get("source", {}).get("id")
        return origin or config.source
    return config.source


def _run(config: TrainConfig, folder: Path, progress: ProgressHook | None) -> dict[str, Any]:
    target_ds = datasets.load(config.target)
    source_ds = datasets.load(config.source) if config.source else None  # checks the id
    uses_source = source_ds is not None and config.method != "target-only"
    target = datasets.read_transitions(target_ds)
    source = datasets.read_transitions(source_ds) if uses_source else None
    check_data(target, source if source is not None else target)
    eval_spec = datasets.eval_env_spec(target_ds) or target_ds.spec.env_spec
    meta = target_ds.storage.metadata
    ref_min, ref_max = meta.get("ref_min_score"), meta.get("ref_max_score")
    if ref_min is None or ref_max is None:
        raise DynshiftError(f"{config.target} has no reference scores to normalise with")
    folder.mkdir(parents=True)
    scores = _scores(config, target, source, folder) if source is not None else None
    states = [target.observations] + ([source.observations] if source is not None else [])
    norm = Normaliser.fit(*states)
    source_rewards = None
    if config.method == "dara":
        source_rewards = dara_rewards(source.rewards, scores, config.eta)
    arrays_t = Arrays.of(target, norm.mean, norm.std)
    arrays_s = (
        Arrays.of(source, norm.mean, norm.std, source_rewards) if source is not None else None
    )
    sampler = Sampler(
        config.method,
        arrays_t,
        arrays_s,
        config.iql.batch,
        config.iql.seed,
        scores=scores,
        xi=config.xi,
        alpha=config.alpha,
    )
    model = IQL(config.iql, target.observations.shape[1], target.actions.shape[1])
    env = gymnasium.make(eval_spec)
    rows, start, last = [], time.perf_counter(), None
    for step in range(1, config.iql.steps + 1):
        losses = model.update(sampler.sample())
        if step % config.eval_every == 0 or step == config.iql.steps:
            returns = evaluate(model.actor, env, norm, config.eval_episodes, 10_000 + step)
            score = datasets.normalised_score(np.array(returns), ref_min, ref_max)
            last = float(score.mean())
            rows.append(
                {
                    "step": step,
                    "normalised_score": last,
                    "normalised_std": float(score.std()),
                    "return": float(np.mean(returns)),
                    **losses,
                }
            )
        if progress and (step % 100 == 0 or step == config.iql.steps):
            progress(step, config.iql.steps, last)
    _write_outputs(folder, rows, model, norm)
    return {
        "config": {**asdict(config), "scorer_model": str(config.scorer_model or "")},
        "task": f"{_task_source(config, source_ds) or '-'} -> {config.target}",
        "method": config.method,
        "seed": config.iql.seed,
        "eval_env": eval_spec.id,
        "final_normalised_score": rows[-1]["normalised_score"],
        "target": {"id": config.target, "content_sha256": target.content_hash()},
        "source": {
            "id": config.source,
            "used": source is not None,
            "content_sha256": source.content_hash() if source is not None else None,
        },
        "steps_per_second": config.iql.steps / (time.perf_counter() - start),
        "versions": datasets.versions(),
    }


def _write_outputs(folder: Path, rows: list[dict], model: IQL, norm: Normaliser) -> None:
    with open(folder / "metrics.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    torch.save(
        {**{f"actor.{k}": v for k, v in model.actor.state_dict().items()}, **norm.tensors()},
        folder / "policy.pt",
    )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot([r["step"] for r in rows], [r["normalised_score"] for r in rows], marker="o")
    ax.set_xlabel("gradient step")
    ax.set_ylabel("normalised score (target env)")
    fig.tight_layout()
    fig.savefig(folder / "curve.png", dpi=110)
    plt.close(fig)


def train(
    config: TrainConfig, out: Path, force: bool = False, progress: ProgressHook | None = None
) -> dict[str, Any]:
    """Runs IQL for `config` and writes the run folder `out` (atomically)."""
    out = Path(out)
    if out.exists() and not force:
        raise DynshiftError(f"{out} exists; pass --force to replace it")
    record: dict[str, Any] = {}

    def fill(folder: Path) -> None:
        record.update(_run(config, folder, progress))
        (folder / "run.json").write_text(json.dumps(record, indent=2, default=str) + "\n")

    atomic_dir(out, fill, replace=True)
    return record


def compare(run_dirs: list[Path], baseline: str | None = None) -> str:
    """The paper-style table: task x method, mean +- std over seeds, change against `baseline`."""
    results: dict[tuple[str, str], list[float]] = defaultdict(list)
    for folder in run_dirs:
        path = Path(folder) / "run.json"
        if not path.exists():
            raise DynshiftError(f"{folder} is not a run folder (no run.json)")
        run = json.loads(path.read_text())
        results[(run["task"], run["method"])].append(run["final_normalised_score"])
    methods = [m for m in METHODS if any(k[1] == m for k in results)]
    if baseline is not None and baseline not in methods:
        raise DynshiftError(f"baseline {baseline!r} has no runs; methods: {', '.join(methods)}")
    lines = ["| task | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    for task in sorted({k[0] for k in results}):
        cells = []
        base = results.get((task, baseline)) if baseline else None
        for m in methods:
            scores = results.get((task, m))
            if not scores:
                cells.append("")
                continue
            cell = f"{np.mean(scores):.1f} +- {np.std(scores):.1f} (n={len(scores)})"
            if base and m != baseline:
                cell += f", {np.mean(scores) - np.mean(base):+.1f} vs {baseline}"
            cells.append(cell)
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
