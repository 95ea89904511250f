"""The IQL grid's report (issue 12): tables with bootstrap intervals, orderings and curves.

Reads finished run folders (`train`'s run.json and metrics.csv): the methods trained on the
small target (+ source) and target-only trained on 100% of the target data. Writes, for the
final evaluation and the mean of the last three, against the measured expert and against
D4RL's references: mean +- std, a 95% percentile-bootstrap interval over seeds and the share of
the 100%-target score; the orderings the paper claims (IGDF >= DARA >= mix, curation above
target-only) as bootstrap intervals of the differences with P(difference > 0); how much each
method trains on the source (rows, Q-loss weight); and the mean learning curve of every
method, with a table of where it starts, peaks and ends.

    python pipelines/grid_report.py --runs workdir/behaviour/runs/*/ \
        --full workdir/behaviour/runs-full/*/ --out docs/results/matched/grid
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dynshift.offline.compare import (
    REFERENCES,
    MethodScores,
    bootstrap_difference,
    evaluations,
    method_scores,
)
from dynshift.offline.train import run_source_shares

FULL = "target-only (100% target)"
ORDERINGS = (  # (better, worse): what the paper's tables claim
    ("igdf", "dara"),
    ("dara", "mix"),
    ("igdf", "mix"),
    ("igdf", "target-only"),
    ("mix", "target-only"),
    ("balanced", "mix"),
    ("oracle", "igdf"),
    ("igdf", "igdf-shuffled"),  # the filter's choice of rows, at igdf's weights
    ("igdf-shuffled", "balanced"),  # igdf's down-weighting of the source, without its filter
)
SCORES = {"final": 1, "last-3": 3}


def scores(runs: list[Path], full: list[Path], last: int, reference: str) -> list[MethodScores]:
    """The grid's methods, then target-only on 100% of the target under its own name."""
    grid = method_scores(runs, last, reference)
    tasks = {m.task for m in grid}
    if len(tasks) != 1:
        raise SystemExit(f"--runs must hold one task, got {sorted(tasks)}")
    whole_runs = method_scores(full, last, reference)
    if len(whole_runs) != 1:
        raise SystemExit(f"--full must hold one method's runs, got {len(whole_runs)} columns")
    whole = whole_runs[0]
    return [*grid, MethodScores(whole.task, FULL, whole.seeds, whole.scores, whole.folders)]


def score_table(rows: list[MethodScores]) -> str:
    """Method rows: mean +- std, the 95% interval, seeds, share of the 100%-target score."""
    full = next(r for r in rows if r.method == FULL).mean
    lines = [
        "| method | mean +- std | 95% interval | seeds | % of 100% target |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        low, high = r.interval()
        lines.append(
            f"| {r.method} | {r.mean:.1f} +- {r.std:.1f} | [{low:.1f}, {high:.1f}] "
            f"| {len(r.scores)} | {100 * r.mean / full:.0f}% |"
        )
    return "\n".join(lines) + "\n"


def ordering_table(rows: list[MethodScores]) -> str:
    """Each claimed ordering: the difference of means, its 95% interval, P(difference > 0)."""
    by = {r.method: r.scores for r in rows}
    lines = ["| ordering | difference | 95% interval | P(> 0) |", "|---|---|---|---|"]
    for better, worse in ORDERINGS:
        if better not in by or worse not in by:
            continue
        low, high, p = bootstrap_difference(by[better], by[worse])
        diff = by[better].mean() - by[worse].mean()
        lines.append(f"| {better} >= {worse} | {diff:+.1f} | [{low:+.1f}, {high:+.1f}] | {p:.2f} |")
    return "\n".join(lines) + "\n"


def share_table(rows: list[MethodScores]) -> tuple[str, dict[str, list[dict[str, float]]]]:
    """How much each method trains on the source, per seed's run: rows (what V and the policy
    see) and the Q loss's weight (`Sampler.source_shares`)."""
    measured = {r.method: [run_source_shares(f) for f in r.folders] for r in rows}
    lines = [
        "| method | source share of the rows (V, policy) | source share of the Q-loss weight |",
        "|---|---|---|",
    ]
    for method, shares in measured.items():
        row, weight = (np.mean([s[key] for s in shares]) for key in ("rows", "q_weight"))
        lines.append(f"| {method} | {row:.3f} | {weight:.3f} |")
    return "\n".join(lines) + "\n", measured


def curves(rows: list[MethodScores]) -> dict[str, dict[str, list[float]]]:
    """Per column: evaluation steps and the mean and std over seeds of the normalised score."""
    out = {}
    for r in rows:
        seeds = [evaluations(folder) for folder in r.folders]
        n = min(len(evals) for evals in seeds)
        values = np.array([[e["normalised_score"] for e in evals[:n]] for evals in seeds])
        out[r.method] = {
            "step": [e["step"] for e in seeds[0][:n]],
            "mean": values.mean(0).tolist(),
            "std": values.std(0).tolist(),
        }
    return out


def curve_table(curve: dict[str, dict[str, list[float]]]) -> str:
    """What the mean curves do: where they start, peak and end (is the policy still moving?)."""
    lines = [
        "| method | first evaluation | peak (step) | mean of the last 3 | last 3 - peak |",
        "|---|---|---|---|---|",
    ]
    for method, c in curve.items():
        mean = np.array(c["mean"])
        peak = int(mean.argmax())
        end = mean[-3:].mean()
        lines.append(
            f"| {method} | {mean[0]:.1f} | {mean[peak]:.1f} ({c['step'][peak]:.0f}) "
            f"| {end:.1f} | {end - mean[peak]:+.1f} |"
        )
    return "\n".join(lines) + "\n"


def plot(curve: dict[str, dict[str, list[float]]], path: Path) -> None:
    """Mean learning curves (score against the measured expert), one std shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for method, c in curve.items():
        mean, std = np.array(c["mean"]), np.array(c["std"])
        style = "--" if method == FULL else "-"
        ax.plot(c["step"], mean, style, label=method)
        ax.fill_between(c["step"], mean - std, mean + std, alpha=0.15)
    ax.set_xlabel("IQL steps")
    ax.set_ylabel("normalised score (measured expert = 100)")
    ax.set_title("IQL on Hopper-v5: mean over seeds, one std shaded")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(runs: list[Path], full: list[Path], out: Path) -> str:
    """Writes grid.md, grid.json and curves.png under `out`; returns the Markdown."""
    out.mkdir(parents=True, exist_ok=True)
    parts, record, tables = [], {}, {}
    for reference in REFERENCES:
        for name, last in SCORES.items():
            rows = tables[(name, reference)] = scores(runs, full, last, reference)
            parts.append(f"### {name} score, normalised with {REFERENCES[reference]}\n")
            parts.append(score_table(rows))
            record[f"{name}/{reference}"] = {
                r.method: {"seeds": list(r.seeds), "scores": r.scores.tolist()} for r in rows
            }
    rows = tables[("last-3", "target")]
    parts.append("### Orderings (last-3 score, measured expert), bootstrap over seeds\n")
    parts.append(ordering_table(rows))
    parts.append("### What each method trains on (mean over seeds)\n")
    table, record["source_shares"] = share_table(rows)
    parts.append(table)
    curve = record["curves"] = curves(rows)
    parts.append("### Mean learning curves (measured expert; mean over seeds per evaluation)\n")
    parts.append(curve_table(curve))
    text = "\n".join(parts)
    (out / "grid.md").write_text(text)
    (out / "grid.json").write_text(json.dumps(record, indent=1))
    plot(curve, out / "curves.png")
    return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, nargs="+", required=True)
    parser.add_argument("--full", type=Path, nargs="+", required=True)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    print(report(args.runs, args.full, args.out))


if __name__ == "__main__":
    main()
