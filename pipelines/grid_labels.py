"""What each grid run drew from the source, against the true dynamics gap.

The grid's source is labelled (every row carries its gap to the target's dynamics), so the
rows each method trained on can be judged as the leaderboard judges a filter, but as IQL saw
them: igdf's per-batch top xi and its TD weights included (`Sampler.drawn_source`), and where
each run's scores rank the source's falls (its terminal rows and the steps leading to them)
against where the labels rank them. This asks the grid's closing question: does a scorer's
precision against the labels predict its IQL score, and if not, what else its choice changes?

For every unit whose stack part has landed at `--budget`, each run that trains on the source
is prepared again on the unit's data, with the scorer it trained (saved in the unit's work
folder) or, where that folder is gone, one refitted with the run's seed (recorded as such: a
refit on another machine may rank a little differently). `--scorer NAME` also judges a
scorer no run trained, fitted with the unit's seed on its data, by what `dynshift filter` would
keep with it: the candidates for `train --method igdf`'s default, on the grid's own data. The
result lands as labels.json in the unit folder; `grid_report.py` tables it beside the scores.

    MINARI_DATASETS_PATH=/work/grid-minari python pipelines/grid_labels.py \
        --units docs/results/grid-v2 --budget 150000 --work workdir/grid \
        --scorer model-shared-gap --scorer model-domain-gap
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from dynshift.core.provenance import machine
from dynshift.core.transitions import Transitions
from dynshift.filtering.select import average_ranks, label_agreement, select_top
from dynshift.offline.methods import METHODS
from dynshift.offline.runner import partial_folder
from dynshift.offline.train import (
    RunData,
    TrainConfig,
    config_of,
    content_hashes,
    prepared_again,
    read_data,
    trained_scorer,
)
from dynshift.offline.units import RUN_NAMES, candidate_runs, landed_parts
from dynshift.scoring import SCORERS, make_scorer

LABELS = "labels.json"


def stack_units(results: Path, budget: int) -> list[Path]:
    """Unit folders at `budget` whose stack part has landed, by seed."""
    found = [p.parent for p in Path(results).glob(f"s*/b{budget}/unit.json")]
    return sorted(
        (f for f in found if "stack" in landed_parts(f)), key=lambda p: int(p.parent.name[1:])
    )


def saved_scorer(work: Path, unit: Path, name: str) -> Path | None:
    """The work folder holding the scorer `name`'s run trained, if it is still there."""
    run = work / "runs" / unit.parent.name / name
    for folder in (run, partial_folder(run)):
        if (folder / "scorer").exists():
            return folder
    return None


def scorer_from(config: TrainConfig, saved: Path | None) -> str:
    """Whose scores the run was prepared with: "saved" (the run's own), "refit" (the run's
    seed, fitted again here) or "" (the method's scores are fixed, or it has none)."""
    if trained_scorer(config.method, config.scorer, config.scorer_model) is None:
        return ""
    return "saved" if saved is not None else "refit"


def fall_ranks(scores: np.ndarray, data: Transitions, before: int = 5) -> dict[str, float]:
    """Where the falls sit in a ranking: the mean percentile (1 = the best-scored row, 0.5 a
    uniform draw) of the terminal rows, and of the `before` rows leading to one in the same
    episode. A residual model errs most where the body falls, so it can rank a source's falls
    last whatever their true gap."""
    rank = (average_ranks(scores) - 1) / max(1, len(scores) - 1)
    ends = {end - 1: start for start, end in data.episode_bounds() if data.terminals[end - 1]}
    leading = [i for end, start in ends.items() for i in range(max(start, end - before), end)]
    return {
        "terminal_rank": float(rank[list(ends)].mean()) if ends else float("nan"),
        "pre_terminal_rank": float(rank[leading].mean()) if leading else float("nan"),
    }


def _record(unit: Path, name: str) -> dict[str, Any]:
    return json.loads((unit / name / "run.json").read_text())


def unit_data(unit: Path, record: dict[str, Any]) -> RunData:
    """The unit's stack data (every run of the stack reads the same two) as its run `record`
    names it, checked by hash."""
    data = read_data(config_of(record["config"]))
    if content_hashes(data)["source"] != record["source"]["content_sha256"]:
        raise SystemExit(f"{unit}: the source under {record['config']['source']} is not the unit's")
    if data.source is None or data.source.gaps is None:
        raise SystemExit(f"{unit}: the unit's source carries no labels")
    return data


def filter_view(scores: np.ndarray, source: Transitions, xi: float) -> dict[str, float]:
    """What `dynshift filter` would keep by `scores` (the top xi of the whole source): its
    precision against the labels, its terminal share and where it ranks the falls."""
    assert source.gaps is not None
    keep = select_top(scores, xi)[0]
    agreement = label_agreement(scores, source.gaps, keep)
    return {
        "filter_precision": agreement["precision"],
        "filter_terminal_share": float(source.terminals[keep].mean()),
        **fall_ranks(scores, source),
    }


def unit_runs(unit: Path) -> list[str]:
    """Every run the unit has landed that draws from the source."""
    names = (*RUN_NAMES, *candidate_runs(unit))
    return [n for n in names if METHODS.get(_record(unit, n)["config"]["method"]).needs_source]


def run_labels(
    unit: Path, names: list[str], work: Path, data: RunData, draws: int
) -> dict[str, Any]:
    """Each source-drawing run of `names`: `drawn_source`, the filter's view of its scores
    and where its scorer came from."""
    assert data.source is not None and data.source.gaps is not None
    runs: dict[str, Any] = {}
    for name in names:
        record = _record(unit, name)
        config = config_of(record["config"])
        saved = saved_scorer(work, unit, name)
        sampler = prepared_again(record, saved, data)
        scores = sampler.scores.numpy() if sampler.scores is not None else None
        runs[name] = {
            **sampler.drawn_source(data.source.gaps, draws),
            **(filter_view(scores, data.source, config.xi) if scores is not None else {}),
            "scorer_from": scorer_from(config, saved),
        }
    return runs


def scorer_labels(name: str, data: RunData, seed: int, xi: float) -> dict[str, Any]:
    """A scorer none of the runs trained, fitted with the unit's seed on its data: what it
    would have kept, and its fit-and-score time."""
    assert data.source is not None
    began = time.perf_counter()
    scorer = make_scorer(name, seed=seed)
    scorer.fit(data.target, data.source)
    scores = scorer.score(data.source)
    return {**filter_view(scores, data.source, xi), "seconds": time.perf_counter() - began}


def measure(unit: Path, args: argparse.Namespace) -> dict[str, Any] | None:
    """The unit's labels.json, measured where missing (or everything, with --force); None
    when there is nothing new to write."""
    out = unit / LABELS
    old = json.loads(out.read_text()) if out.exists() and not args.force else None
    wanted = [s for s in args.scorer if old is None or s not in old.get("scorers", {})]
    runs = [n for n in unit_runs(unit) if old is None or n not in old["runs"]]
    if old is not None and not wanted and not runs:
        return None
    igdf = _record(unit, "igdf")
    data = unit_data(unit, igdf)
    assert data.source is not None and data.source.gaps is not None
    seed = int(unit.parent.name[1:])
    labels = old or {
        "draws": args.draws,
        "machine": machine(),
        "labels": fall_ranks(-data.source.gaps, data.source),  # the labels' own ranking
        "runs": {},
    }
    labels["runs"] |= run_labels(unit, runs, args.work, data, args.draws)
    xi = config_of(igdf["config"]).xi
    scorers = labels.setdefault("scorers", {})
    for name in wanted:
        scorers[name] = scorer_labels(name, data, seed, xi)
    return labels


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--units", type=Path, required=True, help="a results folder of units")
    parser.add_argument("--budget", type=int, required=True)
    parser.add_argument("--work", type=Path, required=True, help="the units' work folder")
    parser.add_argument("--draws", type=int, default=1000, help="batches drawn per run")
    parser.add_argument(
        "--scorer", action="append", default=[], choices=SCORERS.names(),
        help="also judge this scorer on each unit's data, fitted with the unit's seed",
    )  # fmt: skip
    parser.add_argument("--force", action="store_true", help="measure units measured before")
    args = parser.parse_args()
    if args.draws < 1:
        parser.error(f"--draws must be at least 1, got {args.draws}")
    for unit in stack_units(args.units, args.budget):
        labels = measure(unit, args)
        out = unit / LABELS
        if labels is None:
            print(f"{out}: measured before")
            continue
        temp = out.with_name(f".{LABELS}.tmp")
        temp.write_text(json.dumps(labels, indent=1) + "\n")
        temp.replace(out)
        runs = labels["runs"] | labels["scorers"]
        precision = {k: v.get("precision", v.get("filter_precision")) for k, v in runs.items()}
        print(f"{out}: " + ", ".join(f"{k} {v:.3f}" for k, v in precision.items()))


if __name__ == "__main__":
    main()
