"""The collapse experiment's report: every learner on the same rows, on D4RL's scale.

Reads the landed runs under ``--results`` (``VARIANT/RUN/`` with run.json and metrics.csv, from
pipelines/learner_experiment.py and pipelines/learner_d3rlpy.py) and writes ``learner.md`` (a
table per learner and method over seeds: the final score, the mean of the last three
evaluations, the best mean of three consecutive evaluations, the last three's share of that
best, the episode lengths at the end; a 95% bootstrap interval over seeds; the data's content
hash of every run) and ``curves.png`` (each run's D4RL score at every evaluation).

    python pipelines/learner_report.py --results docs/results/learner

``--also LEARNER=GLOB`` adds runs recorded elsewhere as a learner of their own: the default
adds the old grid's 100%-target runs (dynshift's IQL before the fix, on 1e6 rows of the same
policy, the same schedule, three seeds and three draws of their own) as ``as-before (grid)``.
A row lists the content hash of every draw its seeds trained on, and the report says which
dataset each hash is and where its runs trained: rows drawn on another machine (another CPU's
floating point) are the same distribution, not the same bytes. ``--policy`` names the policy
file that recorded the rows drawn for this folder (learner-experiment.sh passes its own).
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from dynshift.data.policy_file import read_policy
from dynshift.offline.compare import bootstrap_interval, evaluation_scores, evaluations

ALSO = ("as-before (grid)=docs/results/grid/s*/b150000/target-only-100pct",)
ALSO_NOTES = {  # what a learner added with --also is, in the report's words
    "as-before (grid)": "dynshift's IQL before the fix (raw rewards, standardised states, "
    "log-std floor -20), the old grid's runs on 100% of its targets",
    "default (grid v2 unit)": "the default learner before its update-order fix, as the grid "
    "v2 unit of the same seed trained it on its own draw of the rows (its hash under data), to "
    "1.5e5 of a 3e5-step schedule",
    "default (grid v3 unit)": "the default learner as the grid v3 unit of the same seed "
    "trained it on its draw of the rows (its hash under data), to 1.5e5 of a 3e5-step schedule",
}


def run_summary(
    folder: Path, at: int | None = None, learner: str | None = None
) -> dict[str, Any] | None:
    """One run's scores on D4RL's scale up to step `at` (all: None) and what it trained on;
    None for a run that has not reached `at`. `learner`: the run's row, when its folder's
    parent does not name it (then the method is target-only)."""
    run = json.loads((folder / "run.json").read_text())
    steps, scores = evaluation_scores(folder, "d4rl", run)
    rows = evaluations(folder)
    if at is not None:
        if steps[-1] < at:
            return None
        keep = steps <= at
        steps, scores, rows = (
            steps[keep],
            scores[keep],
            [r for r, k in zip(rows, keep, strict=True) if k],
        )
    best3 = max(scores[i : i + 3].mean() for i in range(len(scores) - 2))
    last3 = float(scores[-3:].mean())
    seed = run["seed"] if "seed" in run else run["config"]["seed"]
    return {
        "folder": folder,
        "learner": learner or folder.parent.name,
        "method": "target-only" if learner else folder.name.rsplit("-s", 1)[0],
        "seed": int(seed),
        "steps": steps,
        "scores": scores,
        "final": float(scores[-1]),
        "last3": last3,
        "best3": float(best3),
        "held": last3 / best3 if best3 > 0 else float("nan"),
        "length_end": float(np.mean([r.get("length_mean", np.nan) for r in rows[-3:]])),
        "data": run["target"]["content_sha256"][:8],
        "dataset": run["target"]["id"],
        "cpu": run["machine"]["cpu"],
        "reward_factor": run.get("reward_factor"),
    }


def table(runs: list[dict[str, Any]]) -> list[str]:
    """Markdown rows: learner x method over seeds."""
    cells: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in runs:
        cells[(r["learner"], r["method"])].append(r)
    lines = [
        "| learner | method | seeds | final | last 3 (95% interval) | per seed | best 3 "
        "| last 3 / best 3 | episode length (last 3) | step | data |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (learner, method), group in sorted(cells.items()):
        group.sort(key=lambda r: r["seed"])
        last3 = np.array([r["last3"] for r in group])
        low, high = bootstrap_interval(last3)
        per_seed = " / ".join(f"{v:.1f}" for v in last3)
        held = " / ".join(f"{r['held']:.2f}" for r in group)
        lines.append(
            f"| {learner} | {method} | {','.join(str(r['seed']) for r in group)} "
            f"| {np.mean([r['final'] for r in group]):.1f} | {last3.mean():.1f} "
            f"[{low:.1f}, {high:.1f}] | {per_seed} | {np.mean([r['best3'] for r in group]):.1f} "
            f"| {held} | {_length(group)} "
            f"| {int(group[0]['steps'][-1])} | {', '.join(sorted({r['data'] for r in group}))} |"
        )
    return lines


def _length(group: list[dict[str, Any]]) -> str:
    lengths = [r["length_end"] for r in group]
    return "not recorded" if np.isnan(lengths).any() else f"{np.mean(lengths):.0f}"


def curves(runs: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    names = sorted({(r["learner"], r["method"]) for r in runs})
    colours = {name: f"C{i}" for i, name in enumerate(names)}
    for r in sorted(runs, key=lambda r: (r["learner"], r["method"], r["seed"])):
        name = (r["learner"], r["method"])
        label = (
            f"{name[0]} {name[1]}"
            if r["seed"] == min(x["seed"] for x in runs if (x["learner"], x["method"]) == name)
            else None
        )
        ax.plot(r["steps"], r["scores"], color=colours[name], marker=".", alpha=0.8, label=label)
    ax.set_xlabel("gradient step")
    ax.set_ylabel("D4RL-normalised score")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def draws(runs: list[dict[str, Any]]) -> list[str]:
    """One line per draw of rows: its hash, dataset id, learners and the CPUs they trained on."""
    by_hash: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in runs:
        by_hash[r["data"]].append(r)
    return [
        f"- `{data}`: `{group[0]['dataset']}` "
        f"({', '.join(sorted({r['learner'] for r in group}))}; trained on "
        f"{' and '.join(sorted({r['cpu'] for r in group}))})"
        for data, group in sorted(by_hash.items())
    ]


def report(
    results: Path, at: int, also: tuple[str, ...] = ALSO, policy: str | None = None
) -> tuple[str, list[dict[str, Any]]]:
    """learner.md's text from the runs landed under `results` and those `also` names
    (LEARNER=GLOB), and the runs for the curves; `policy`: the file that recorded the rows
    drawn for `results`."""
    folders: list[tuple[Path, str | None]] = [
        (p.parent, None) for p in sorted(results.glob("*/*/run.json"))
    ]
    extra = [item.partition("=")[::2] for item in also]
    for learner, pattern in extra:
        folders += [(p, learner) for p in sorted(Path().glob(pattern))]
    runs = [r for f, name in folders if (r := run_summary(f, None, name)) is not None]
    common = [r for f, name in folders if (r := run_summary(f, at, name)) is not None]
    recorded = ""
    if policy:
        sha = read_policy(policy).sha256
        recorded = f" The rows drawn for this folder were recorded by `{policy}` ({sha[:8]})."
    added = {r["learner"] for r in runs}
    notes = [
        f"- `{name}`: {ALSO_NOTES.get(name, 'runs')} (`{pattern}`)."
        for name, pattern in extra
        if name in added
    ]
    lines = [
        "# The collapse experiment: every learner on the same rows",
        "",
        "Generated by `python pipelines/learner_report.py --results "
        f"{results.as_posix()}` from the runs landed under it. Scores on D4RL's scale "
        "(Hopper: random -20.3, expert 3234.3); last 3 = mean of the last three evaluations, "
        "best 3 = the best mean of three consecutive evaluations; the "
        "interval is a 95% bootstrap over seeds; data = the first 8 hex digits of the rows' "
        "content hash, one per draw its seeds trained on (a draw of the same dataset id on "
        f"another CPU is another set of rows of the same policy).{recorded}",
        "",
        *notes,
        *([""] if notes else []),
        "The draws:",
        "",
        *draws(runs),
        "",
        f"## Every run at step {at} (the evaluations up to it)",
        "",
        *table(common),
        "",
        "## Every run at its last evaluation",
        "",
        *table(runs),
        "",
        "![curves](curves.png)",
        "",
    ]
    return "\n".join(lines), runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--results", type=Path, default=Path("docs/results/learner"))
    parser.add_argument("--at", type=int, default=100_000, help="the common step of table 1")
    parser.add_argument("--also", nargs="*", default=list(ALSO), help="LEARNER=GLOB (doc)")
    parser.add_argument("--policy", help="the policy file that recorded the rows drawn here")
    args = parser.parse_args()
    text, runs = report(args.results, args.at, tuple(args.also), args.policy)
    (args.results / "learner.md").write_text(text)
    curves(runs, args.results / "curves.png")
    print(text)


if __name__ == "__main__":
    main()
