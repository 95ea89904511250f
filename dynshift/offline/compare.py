"""`dynshift compare`: the paper-style table of run folders, task x method over seeds.

A run's score is its final evaluation or the mean of its last N (the paper's table reports the
final one; the mean of the last few is steadier against one lucky or unlucky evaluation), in
D4RL's normalisation against the target dataset's references (a measured expert) or against
D4RL's own constants. Over seeds: mean, std and a percentile-bootstrap interval of the mean.
"""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dynshift.core.errors import DynshiftError
from dynshift.data.minari_io import normalised_score
from dynshift.envs.base import get_base_env
from dynshift.offline.methods import METHODS
from dynshift.offline.runner import in_progress

REFERENCES = {
    "target": "the target dataset's references (a random policy and a measured expert)",
    "d4rl": "D4RL's random and expert reference returns of the eval env",
}
BOOTSTRAP_RESAMPLES = 10_000


@dataclass(frozen=True)
class MethodScores:
    """One task x method: each seed's score, in the order of its run folders.

    `method` is the method's name, with the settings that tell its runs apart where runs of it
    differ beyond the seed (see `labels`).
    """

    task: str
    method: str
    seeds: tuple[int, ...]
    scores: np.ndarray
    folders: tuple[Path, ...]  # the runs, in the same order

    @property
    def mean(self) -> float:
        return float(self.scores.mean())

    @property
    def std(self) -> float:
        return float(self.scores.std())

    def interval(self, confidence: float = 0.95) -> tuple[float, float]:
        """Percentile-bootstrap interval of the mean over seeds."""
        return bootstrap_interval(self.scores, confidence)


def run_folders(paths: list[Path]) -> list[Path]:
    """Run folders, a folder of runs (what `train` with several runs writes) expanded."""
    out = []
    for folder in map(Path, paths):
        if (folder / "run.json").exists():
            out.append(folder)
            continue
        inner = sorted(p.parent for p in folder.glob("*/run.json"))
        if not inner and (training := in_progress(folder)):
            runs = "; ".join(map(str, training))
            raise DynshiftError(f"{folder} holds no finished run yet (training: {runs})")
        if not inner:
            raise DynshiftError(f"{folder} is not a run folder, nor a folder of runs (no run.json)")
        out += inner
    return out


def bootstrap_interval(
    values: np.ndarray, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float]:
    """Percentile interval of the mean of `values` resampled with replacement.

    Seeded, so a table is the same on every run; with one value the interval is that value.
    """
    return _percentiles(_resampled_means(values, np.random.default_rng(seed)), confidence)


def bootstrap_difference(
    a: np.ndarray, b: np.ndarray, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """The interval of mean(a) - mean(b), each resampled on its own, and P(difference > 0)."""
    rng = np.random.default_rng(seed)
    diff = _resampled_means(a, rng) - _resampled_means(b, rng)
    return (*_percentiles(diff, confidence), float((diff > 0).mean()))


def _resampled_means(values: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    return rng.choice(values, size=(BOOTSTRAP_RESAMPLES, len(values))).mean(axis=1)


def _percentiles(samples: np.ndarray, confidence: float) -> tuple[float, float]:
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(samples, [tail, 100 - tail])
    return float(low), float(high)


def evaluations(folder: Path) -> list[dict[str, float]]:
    """A run's metrics.csv rows, numbers parsed; a blank cell (a loss that the row's stack
    did not train: a `bc` run's critics in a stack of `bc` runs alone) is left out."""
    with (folder / "metrics.csv").open() as f:
        return [{k: float(v) for k, v in row.items() if v != ""} for row in csv.DictReader(f)]


def evaluation_scores(
    folder: Path, reference: str = "target", run: dict[str, Any] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """A run's evaluation steps and its normalised score at each, under `reference`.

    `run` is the folder's run.json when the caller has read it already.
    """
    if reference not in REFERENCES:
        raise DynshiftError(f"unknown reference {reference!r}; valid: {', '.join(REFERENCES)}")
    rows = evaluations(folder)
    steps = np.array([r["step"] for r in rows])
    if reference == "target":
        return steps, np.array([r["normalised_score"] for r in rows])
    low, high = d4rl_references(run or json.loads((folder / "run.json").read_text()))
    return steps, normalised_score(np.array([r["return"] for r in rows]), low, high)


SECOND_HALF = None  # `run_score`'s window: every evaluation past half the run's last step


def run_score(
    folder: Path,
    last: int | None = 1,
    reference: str = "target",
    run: dict[str, Any] | None = None,
) -> float:
    """The mean normalised score of a run's last `last` evaluations (1: the final one).

    ``last=SECOND_HALF`` averages every evaluation past half the run's last step: a policy
    that swings between two gaits from one checkpoint to the next (IQL on Hopper's medium
    data: 35 or 87 on D4RL's scale, every episode of an evaluation alike) makes the last few a
    draw of those swings, and the second half's mean measures how often it hops.
    """
    steps, scores = evaluation_scores(folder, reference, run)
    if last is SECOND_HALF:
        return float(np.mean(scores[steps > steps[-1] / 2]))
    if last < 1 or len(scores) < last:
        raise DynshiftError(
            f"{folder} has {len(scores)} evaluation(s); --last must be 1..{len(scores)}, got {last}"
        )
    return float(np.mean(scores[-last:]))


def d4rl_references(run: dict[str, Any]) -> tuple[float, float]:
    """D4RL's (random, expert) returns for a run: recorded in run.json, else its eval env's."""
    refs = run.get("reference_scores", {})
    if "d4rl_ref_min_score" in refs and "d4rl_ref_max_score" in refs:
        return refs["d4rl_ref_min_score"], refs["d4rl_ref_max_score"]
    try:  # runs before run.json recorded them were all scored in a stock env
        base = get_base_env(run["eval_env"])
    except DynshiftError:
        raise DynshiftError(
            f"run in {run['eval_env']} records no D4RL references; use --reference target"
        ) from None
    return base.d4rl_random, base.d4rl_expert


# What may differ between the seeds of one cell: the seed itself, and what the task names.
NOT_SETTINGS = frozenset({"iql.seed", "scorer_model", "source", "target", "method"})


def settings(config: dict[str, Any], prefix: str = "") -> dict[str, str]:
    """A run config flattened to ``key -> value`` (``iql.steps``), less `NOT_SETTINGS`."""
    flat = {}
    for key, value in config.items():
        name = prefix + key
        if isinstance(value, dict) and key != "scorer_settings":
            flat.update(settings(value, f"{name}."))
        elif name not in NOT_SETTINGS:
            flat[name] = json.dumps(value, sort_keys=True)
    return flat


def labels(runs: list[dict[str, Any]]) -> list[str]:
    """Each run's column: its method, plus the settings that tell its runs of a task apart.

    Averaging runs of one method at different budgets or xi into one cell would be silently
    wrong, so such runs get columns of their own, e.g. ``igdf (xi=0.5)``.
    """
    flat = [settings(run["config"]) for run in runs]
    out = []
    for run, mine in zip(runs, flat, strict=True):
        peers = [
            f
            for r, f in zip(runs, flat, strict=True)
            if (r["task"], r["method"]) == (run["task"], run["method"])
        ]
        # a key some runs lack came with a later dynshift: nothing to compare it with
        shared = sorted(set.intersection(*(set(f) for f in peers)))
        differ = [k for k in shared if len({f[k] for f in peers}) > 1]
        suffix = ", ".join(f"{k}={json.loads(mine[k])}" for k in differ)
        out.append(f"{run['method']} ({suffix})" if suffix else run["method"])
    return out


def method_scores(
    run_dirs: list[Path], last: int | None = 1, reference: str = "target"
) -> list[MethodScores]:
    """Every task x method of the runs, methods in registry order (unregistered ones last).

    Runs of one method whose settings differ (beyond the seed) are separate entries, named by
    `labels`.
    """
    folders = run_folders(run_dirs)
    runs = [json.loads((folder / "run.json").read_text()) for folder in folders]
    cells: dict[tuple[str, str], list[tuple[int, float, Path]]] = defaultdict(list)
    for folder, run, label in zip(folders, runs, labels(runs), strict=True):
        score = run_score(folder, last, reference, run)
        cells[(run["task"], label)].append((run["seed"], score, folder))
    keys = sorted(cells, key=lambda k: (k[0], _order(k[1])))
    return [
        MethodScores(
            task,
            method,
            tuple(seed for seed, _, _ in cells[(task, method)]),
            np.array([score for _, score, _ in cells[(task, method)]]),
            tuple(folder for _, _, folder in cells[(task, method)]),
        )
        for task, method in keys
    ]


def compare(
    run_dirs: list[Path],
    baseline: str | None = None,
    last: int = 1,
    reference: str = "target",
) -> str:
    """The paper-style table: task x method, mean +- std [95% interval], change vs `baseline`.

    A folder of runs (the --out of a stacked `train`) counts as all the runs in it.
    """
    results = {(r.task, r.method): r for r in method_scores(run_dirs, last, reference)}
    methods = sorted({m for _, m in results}, key=_order)
    if baseline is not None and baseline not in methods:
        raise DynshiftError(f"baseline {baseline!r} has no runs; methods: {', '.join(methods)}")
    lines = ["| task | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    for task in sorted({t for t, _ in results}):
        base = results.get((task, baseline)) if baseline else None
        cells = [_cell(results.get((task, m)), base if m != baseline else None) for m in methods]
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _order(label: str) -> tuple[int, str]:
    """Registry order of the label's method, unregistered methods after them by name."""
    names, method = METHODS.names(), label.split(" (")[0]
    return (names.index(method) if method in names else len(names), label)


def _cell(scores: MethodScores | None, base: MethodScores | None) -> str:
    if scores is None:
        return ""
    cell = f"{scores.mean:.1f} +- {scores.std:.1f}"
    if len(scores.scores) > 1:
        low, high = scores.interval()
        cell += f" [{low:.1f}, {high:.1f}]"
    cell += f" (n={len(scores.scores)})"
    if base is not None:
        cell += f", {scores.mean - base.mean:+.1f} vs {base.method}"
    return cell
