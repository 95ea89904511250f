"""The gap sweep: how well each scorer finds the target's dynamics as the shift grows (issue 12).

For every level of a shift family (a labelled, behaviour-matched source dataset per level),
every scorer is trained against the target and judged against the ground-truth labels:
precision of its top xi (share of the kept set among the xi fraction with the smallest true
gaps; random about xi) and Spearman(score, -gap). This tests the paper's central claim (the MI
gap stays informative where a dynamics-ratio classifier breaks down) on ground truth, without
IQL. Each finished (family, level, scorer, seed) is appended to the results file, so a killed
sweep resumes where it stopped.

    python pipelines/gap_sweep.py --target TARGET_ID \
        --level head:0.075:SOURCE_ID --level head:0.1:SOURCE_ID ... \
        --results docs/results/sweep/sweep.json --plot docs/results/sweep/sweep.png \
        --table docs/results/sweep/sweep.md
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from dynshift import data as datasets
from dynshift.core.provenance import machine
from dynshift.core.transitions import Transitions
from dynshift.filtering.select import label_agreement, roc_auc, saturation, select_top
from dynshift.leaderboard.judge import fit_metrics
from dynshift.scoring import make_scorer

SCORERS = ("model-domain", "model-delta", "model", "igdf", "igdf-tau", "dara", "random", "oracle")


def parse_level(text: str) -> tuple[str, float, str]:
    """FAMILY:LEVEL:DATASET_ID -> (family, level, id)."""
    family, level, dataset_id = text.split(":", 2)
    return family, float(level), dataset_id


def made_with(target: Transitions, source: Transitions) -> dict:
    """What a row was computed from and on: a resumed sweep can hold rows of several sittings,
    commits and machines, and the same seed gives the same row only on the same of each."""
    return {
        "target_sha256": target.content_hash(),
        "source_sha256": source.content_hash(),
        "versions": datasets.versions(),
        "machine": machine(),
    }


def measure(scorer_name: str, target: Transitions, source: Transitions, xi: float, seed: int):
    """One scorer trained and judged against the labels."""
    scorer = make_scorer(scorer_name, seed=seed)
    start = time.perf_counter()
    report = scorer.fit(target, source)
    scores = scorer.score(source)
    held = scorer.held_out if scorer.held_out is not None else target
    keep, _ = select_top(scores, xi)
    assert source.gaps is not None
    agreement = label_agreement(scores, source.gaps, keep)
    return {
        "precision": agreement["precision"],
        "random_precision": agreement["random_precision"],
        "spearman": agreement["spearman_score_vs_negative_gap"],
        "kept_over_source_gap": agreement["kept_over_source_gap"],
        "auc": roc_auc(scorer.score(held), scores),
        "saturation": saturation(scores, scorer.score(held)),
        "seconds": time.perf_counter() - start,
        "fit_metrics": fit_metrics(report),
    }


def run(args: argparse.Namespace, levels: list[tuple[str, float, str]]) -> list[dict]:
    """Measures every missing (family, level, scorer, seed); returns all rows."""
    done = json.loads(args.results.read_text()) if args.results.exists() else []
    have = {(r["family"], r["level"], r["scorer"], r["seed"]) for r in done}
    target = datasets.read_transitions(datasets.load(args.target))
    for family, level, dataset_id in levels:
        todo = missing(have, family, level, args.scorers.split(","), args.seeds)
        if not todo:
            continue
        source = datasets.read_transitions(datasets.load(dataset_id))
        if source.gaps is None:
            raise SystemExit(f"{dataset_id} has no dynamics-gap labels: collect it labelled")
        origin = made_with(target, source)
        for name, seed in todo:
            row = {"family": family, "level": level, "source": dataset_id, "scorer": name}
            row |= {"seed": seed, "xi": args.xi, "n_source": len(source)}
            row |= {"mean_gap": float(source.gaps.mean())}
            row |= measure(name, target, source, args.xi, seed) | {"made_with": origin}
            record(row, done, args.results)
    return done


def missing(
    have: set[tuple], family: str, level: float, scorers: list[str], seeds: int
) -> list[tuple[str, int]]:
    """The (scorer, seed) pairs of a level the results file does not hold yet."""
    return [(n, s) for n in scorers for s in range(seeds) if (family, level, n, s) not in have]


def record(row: dict, done: list[dict], results: Path) -> None:
    """Appends a finished measurement and rewrites the results file atomically (resumable)."""
    print(json.dumps(row), flush=True)
    done.append(row)
    tmp = results.with_suffix(".tmp")
    tmp.write_text(json.dumps(done, indent=1))
    os.replace(tmp, results)


def grouped(rows: list[dict]) -> dict[tuple[str, float, str], list[dict]]:
    """(family, level, scorer) -> its rows over seeds, in level order."""
    out: dict[tuple[str, float, str], list[dict]] = {}
    for r in sorted(rows, key=lambda r: (r["family"], r["level"], r["scorer"], r["seed"])):
        out.setdefault((r["family"], r["level"], r["scorer"]), []).append(r)
    return out


def table(rows: list[dict], scorers: list[str]) -> str:
    """Precision (mean +- std over seeds) and Spearman per level and scorer, in Markdown."""
    groups = grouped(rows)
    lines = [
        "| family | level | mean gap | " + " | ".join(scorers) + " |",
        "|---|---|---|" + "---|" * len(scorers),
    ]
    for family, level in sorted({(f, lv) for f, lv, _ in groups}):
        cells = []
        gap = next(r["mean_gap"] for r in rows if (r["family"], r["level"]) == (family, level))
        for name in scorers:
            group = groups.get((family, level, name), [])
            if not group:
                cells.append("")
                continue
            p = np.array([g["precision"] for g in group])
            rho = np.array([g["spearman"] for g in group])
            cells.append(f"{p.mean():.3f} +- {p.std():.3f} (rho {rho.mean():+.2f}, n={len(p)})")
        lines.append(f"| {family} | {level:g} | {gap:.3f} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def resolution_table(rows: list[dict]) -> str:
    """Per level, the source's mean true gap beside each residual model's held-out error on
    target rows it did not train on (both RMS over dimensions in the label's units): a gap
    well below the model's own error is one it cannot resolve."""
    key = "held_out_residual_mean"
    models = sorted({r["scorer"] for r in rows if key in r.get("fit_metrics", {})})
    if not models:
        return ""
    lines = [
        "| family | level | mean gap | " + " | ".join(f"{m} held-out error" for m in models) + " |",
        "|---|---|---|" + "---|" * len(models),
    ]
    for family, level in sorted({(r["family"], r["level"]) for r in rows}):
        here = [r for r in rows if (r["family"], r["level"]) == (family, level)]
        cells = []
        for m in models:
            errors = [
                r["fit_metrics"][key]
                for r in here
                if r["scorer"] == m and key in r.get("fit_metrics", {})
            ]
            cells.append(f"{np.mean(errors):.4f}" if errors else "")
        lines.append(
            f"| {family} | {level:g} | {here[0]['mean_gap']:.4f} | " + " | ".join(cells) + " |"
        )
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], scorers: list[str], path: Path) -> None:
    """Precision vs level, one panel per family, one line per scorer (mean, std bars)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = grouped(rows)
    families = sorted({f for f, _, _ in groups})
    fig, axes = plt.subplots(1, len(families), figsize=(5 * len(families), 4), squeeze=False)
    for ax, family in zip(axes[0], families, strict=True):
        for name in scorers:
            points = sorted((lv, g) for (f, lv, s), g in groups.items() if (f, s) == (family, name))
            if not points:
                continue
            x = [lv for lv, _ in points]
            p = [np.mean([r["precision"] for r in g]) for _, g in points]
            e = [np.std([r["precision"] for r in g]) for _, g in points]
            ax.errorbar(x, p, yerr=e, marker="o", capsize=3, label=name)
        xi = rows[0]["xi"]
        ax.axhline(xi, color="grey", linestyle=":", linewidth=1)
        ax.set_title(f"{family}: precision at xi = {xi:g} against the labels")
        ax.set_xlabel(LEVEL_AXIS.get(family, "level"))
        ax.set_ylabel("precision")
        ax.set_ylim(0, 1.05)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


LEVEL_AXIS = {"head": "torso capsule radius (stock 0.05)", "foot-mass": "foot mass multiplier"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--target", required=True)
    parser.add_argument("--level", action="append", required=True, help="FAMILY:LEVEL:ID")
    parser.add_argument("--scorers", default=",".join(SCORERS))
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--xi", type=float, default=0.25)
    parser.add_argument("--results", type=Path, required=True)
    parser.add_argument("--plot", type=Path)
    parser.add_argument("--table", type=Path)
    args = parser.parse_args()
    args.results.parent.mkdir(parents=True, exist_ok=True)
    rows = run(args, [parse_level(text) for text in args.level])
    scorers = args.scorers.split(",")
    text = table(rows, scorers)
    if resolution := resolution_table(rows):
        text += "\n" + resolution
    print(text)
    if args.table:
        args.table.write_text(text)
    if args.plot:
        plot(rows, scorers, args.plot)


if __name__ == "__main__":
    main()
