"""The IQL grid's report: tables with bootstrap intervals, orderings and curves.

Reads finished run folders (`train`'s run.json and metrics.csv): the methods trained on the
small target (+ source) and target-only trained on 100% of the target data, either as folders
(``--runs``/``--full``) or as the units `dynshift unit` landed at one budget (``--units``).
Writes, for the final evaluation, the mean of the last three and the mean over the run's second
half (`SCORES`), against the measured expert and against D4RL's references: mean +- std, a 95%
percentile-bootstrap interval over seeds and the share of the 100%-target score; the orderings
the paper claims as bootstrap intervals of the differences with P(difference > 0); how much
each method trains on the source (rows, Q-loss weight); and the mean learning curve of every
method, with a table of where it starts, peaks and ends.

    python pipelines/grid_report.py --runs workdir/behaviour/runs/*/ \
        --full workdir/behaviour/runs-full/*/ --out docs/results/matched/grid
    python pipelines/grid_report.py --units docs/results/grid --budget 150000 \
        --out docs/results/grid/report-b150000
    python pipelines/grid_report.py --units docs/results/grid --update docs/results.md
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dynshift.filtering.select import spearman
from dynshift.offline.compare import (
    REFERENCES,
    SECOND_HALF,
    MethodScores,
    bootstrap_difference,
    d4rl_references,
    evaluation_scores,
    method_scores,
    run_score,
)
from dynshift.offline.train import run_source_shares
from dynshift.offline.units import (
    FULL_BC,
    FULL_RUN,
    GRID_SCORER,
    PARTS,
    RUN_NAMES,
    budgets,
    candidate_runs,
    landed_parts,
    landed_units,
    partial_units,
)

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
DEFAULT_IGDF = f"igdf-{GRID_SCORER}"  # the units' igdf run with the leaderboard's scorer then
FULL = "target-only (100% target)"
FULL_NAMES = {FULL_RUN: FULL, FULL_BC: "bc (100% target)"}
UNIT_ORDERINGS = (  # curation against its controls, and the paper's claims
    (DEFAULT_IGDF, "balanced"),
    ("igdf", "balanced"),
    ("oracle", "balanced"),
    (DEFAULT_IGDF, "target-only"),
    ("igdf", "target-only"),
    ("oracle", "target-only"),
    ("dara", "mix"),
    (DEFAULT_IGDF, "igdf"),
    ("balanced", "target-only"),
    ("mix", "target-only"),
    ("target-only", "bc"),  # IQL above its floor, on the 10% and on 100% of the target
    (FULL, FULL_NAMES[FULL_BC]),
)
# the windows a run's score averages (`run_score`): its final evaluation, its last three, and
# every evaluation of its second half; the orderings and the labels' Spearman use the last two
SCORES = {"final": 1, "last-3": 3, "second-half": SECOND_HALF}
ORDERED_BY = ("last-3", "second-half")
UNIT_REFERENCE = "d4rl"  # the units' headline: their measured expert can sit below the medium
AXIS = {"target": "measured expert = 100", "d4rl": "D4RL's expert = 100"}
ONE_SEED = "one seed: none"  # an interval or P(> 0) over a single seed would read as certainty
Rows = Callable[[int | None, str], list[MethodScores]]  # (last, reference) -> the table's rows


def scores(
    runs: list[Path], full: list[Path], last: int | None, reference: str
) -> list[MethodScores]:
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


def shared_candidates(units: list[Path]) -> list[str]:
    """The runs of the scorers part (`dynshift unit --part scorers`) every unit has landed."""
    if not units:
        return []
    found = [set(candidate_runs(unit)) for unit in units]
    return sorted(set.intersection(*found))


def unit_orderings(units: list[Path]) -> tuple[tuple[str, str], ...]:
    """`UNIT_ORDERINGS`, and each candidate scorer's igdf run against the controls and the
    two scorers it might replace."""
    extra = [
        (run, other)
        for run in shared_candidates(units)
        for other in ("balanced", "target-only", "igdf", DEFAULT_IGDF)
    ]
    return (*UNIT_ORDERINGS, *extra)


def unit_scores(units: list[Path], last: int | None, reference: str) -> list[MethodScores]:
    """Every run of the landed units by its run name (each seed drew its own data, so the
    runs of one method share no dataset id), the runs on 100% of the target last; a run that
    some unit lacks (units landed before bc joined the grid) is left out."""
    rows = []
    names = (*RUN_NAMES, *shared_candidates(units), *FULL_NAMES)
    for name in [n for n in names if all((unit / n / "run.json").exists() for unit in units)]:
        folders = tuple(unit / name for unit in units)
        records = [json.loads((f / "run.json").read_text()) for f in folders]
        values = np.array(
            [run_score(f, last, reference, r) for f, r in zip(folders, records, strict=True)]
        )
        seeds = tuple(r["seed"] for r in records)
        rows.append(MethodScores("grid", FULL_NAMES.get(name, name), seeds, values, folders))
    return rows


def landed_table(units: list[Path]) -> str:
    """Which units the report is built from: seed, budget, when and where each part landed,
    and the data's hashes (the 100% target's as each part drew it: the same unless the parts
    ran on machines whose rollouts differ)."""
    lines = [
        "| seed | budget | landed | machine | policy (sha256) | target (sha256) "
        "| source (sha256) | 100% target (sha256) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    policies: dict[str, Path] = {}
    for unit in units:
        u = json.loads((unit / "unit.json").read_text())
        stack, full = u["parts"]["stack"], u["parts"]["full"]
        for part in (stack, full):
            policies.setdefault(part["policy"]["policy_sha256"][:12], unit)
        machines = {f"{p['machine']['cpu']}, {p['machine']['cores']} cores" for p in (stack, full)}
        whole = [p["data"]["target_full"]["content_sha256"][:12] for p in (stack, full)]
        lines.append(
            f"| {u['config']['seed']} | {u['config']['budget']} "
            f"| {max(stack['ended'], full['ended'])[:10]} | {'; '.join(sorted(machines))} "
            f"| {stack['policy']['policy_sha256'][:12]} "
            f"| {stack['data']['target']['content_sha256'][:12]} "
            f"| {stack['data']['source']['content_sha256'][:12]} "
            f"| {' / '.join(dict.fromkeys(whole))} |"
        )
    if len(policies) > 1:  # seeds of one table must share the behaviour policy
        raise SystemExit(
            "the units were recorded by different policies: "
            + ", ".join(f"{h} ({unit})" for h, unit in policies.items())
            + "; report them apart (--units of one policy) or rerun the odd ones"
        )
    return "\n".join(lines) + "\n"


def expert_note(units: list[Path]) -> str:
    """Why the units' tables use D4RL's references: the expert the data measured (for a policy
    of an early short run, its run's last SAC evaluation) against the medium checkpoint that
    recorded the data."""
    policy = json.loads((units[0] / "unit.json").read_text())["parts"]["full"]["policy"]
    d4rl = d4rl_references(json.loads((units[0] / FULL_RUN / "run.json").read_text()))
    scale = f"D4RL's references (0 = return {d4rl[0]:.1f}, 100 = return {d4rl[1]:.1f})"
    if "expert_checkpoint" not in policy:  # a pair of `expert-unit`: its own expert is real
        return f"The scores here use {scale}; the report also has the data's own.\n"
    expert, medium = policy["expert_checkpoint"], policy["checkpoint"]
    verdict = "below" if expert["return"] < medium["return"] else "above"
    return (
        f"The data's measured expert is the shipped policy's last SAC evaluation (step "
        f"{expert['step']}, return {expert['return']:.0f}), {verdict} the medium checkpoint "
        f"that recorded the data (step {medium['step']}, return {medium['return']:.0f}), so "
        f"the scores here use {scale}; the report has both.\n"
    )


def pending(results: Path) -> str:
    """The unit folders with one part landed, which the tables leave out, and the recipe's
    command for the rest (it passes the policy the grid is pinned to)."""
    lines = []
    for unit in partial_units(results):
        done = landed_parts(unit)
        left = [p for p in PARTS if p not in done]
        seed, budget = unit.parent.name[1:], unit.name[1:]
        lines.append(
            f"- seed {seed} at {budget} steps: {_parts(done)} landed, {_parts(left)} not yet "
            f"(`SEEDS={seed} BUDGET={budget} PART={left[0]} bash pipelines/grid-units.sh`)"
        )
    if not lines:
        return ""
    return "Landed in part, so not in the tables:\n\n" + "\n".join(lines) + "\n"


def _parts(names: list[str]) -> str:
    """'the stack part', 'the full and scorers parts': the parts named in a sentence."""
    if len(names) == 1:
        return f"the {names[0]} part"
    return f"the {', '.join(names[:-1])} and {names[-1]} parts"


def score_table(rows: list[MethodScores]) -> str:
    """Method rows: mean +- std, the 95% interval, seeds, share of the 100%-target score."""
    full = next(r for r in rows if r.method == FULL).mean
    lines = [
        "| method | mean +- std | 95% interval | seeds | % of 100% target |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        low, high = r.interval()
        interval = f"[{low:.1f}, {high:.1f}]" if len(r.scores) > 1 else ONE_SEED
        lines.append(
            f"| {r.method} | {r.mean:.1f} +- {r.std:.1f} | {interval} "
            f"| {len(r.scores)} | {100 * r.mean / full:.0f}% |"
        )
    return "\n".join(lines) + "\n"


def ordering_table(
    rows: list[MethodScores], orderings: tuple[tuple[str, str], ...] = ORDERINGS
) -> str:
    """Each claimed ordering: the difference of means, its 95% interval, P(difference > 0)."""
    by = {r.method: r.scores for r in rows}
    lines = ["| ordering | difference | 95% interval | P(> 0) |", "|---|---|---|---|"]
    for better, worse in orderings:
        if better not in by or worse not in by:
            continue
        low, high, p = bootstrap_difference(by[better], by[worse])
        diff = by[better].mean() - by[worse].mean()
        spread = f"[{low:+.1f}, {high:+.1f}] | {p:.2f}"
        if min(len(by[better]), len(by[worse])) < 2:
            spread = f"{ONE_SEED} | {ONE_SEED}"
        lines.append(f"| {better} >= {worse} | {diff:+.1f} | {spread} |")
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


LABELS = "labels.json"  # written into a unit folder by grid_labels.py


def half_source(method: str) -> bool:
    """Whether a grid run draws B/2 of its batch from the source (balanced, every igdf run and
    oracle), so that runs of it differ in which source rows they draw, not how many."""
    return method in ("balanced", "oracle", "igdf") or method.startswith("igdf-")


def _falls(mean: dict[str, float]) -> str:
    """A run's falls' ranks (grid_labels.fall_ranks), or a dash for one drawn uniformly."""
    if "terminal_rank" not in mean:
        return "-"
    return f"{mean['terminal_rank']:.2f}, {mean['pre_terminal_rank']:.2f}"


def label_table(windows: dict[str, list[MethodScores]]) -> tuple[str, dict[str, Any]]:
    """What the source rows each method drew hold of the true gap (`grid_labels.py`), beside
    its scores (`ORDERED_BY`'s windows), and whether precision predicts a score: Spearman over
    the runs, for every method that draws from the source and for those that draw half their
    rows from it (which differ in which rows, not how many). Empty while some unit has no
    labels.json."""
    rows = windows[ORDERED_BY[0]]
    folders = {f.parent for r in rows for f in r.folders}
    if not all((u / LABELS).exists() for u in folders):
        return "", {}
    labels = {u: json.loads((u / LABELS).read_text()) for u in folders}
    measured = {
        r.method: runs
        for r in rows
        if None not in (runs := [labels[f.parent]["runs"].get(f.name) for f in r.folders])
    }  # a method that draws no source rows has none
    if not measured:
        return "", {}
    lines = [
        "| method | precision (random) | drawn / source mean gap (Q-weighted) "
        "| drawn / source mean reward | terminal share (source's) "
        f"| falls' rank: terminal, 5 before | {' | '.join(f'{n} score' for n in ORDERED_BY)} |",
        "|---|---|---|---|---|---|" + "---|" * len(ORDERED_BY),
    ]
    by = {name: {r.method: r for r in windows[name]} for name in ORDERED_BY}
    for method, runs in measured.items():
        mean = _mean(runs)
        lines.append(
            f"| {method} | {mean['precision']:.3f} ({mean['random_precision']:.2f}) "
            f"| {mean['gap_ratio']:.2f} ({mean['weighted_gap_ratio']:.2f}) "
            f"| {mean['reward_ratio']:.2f} "
            f"| {mean['terminal_share']:.4f} ({mean['source_terminal_share']:.4f}) "
            f"| {_falls(mean)} | "
            + " | ".join(f"{by[name][method].mean:.1f}" for name in ORDERED_BY)
            + " |"
        )
    half = [m for m in measured if half_source(m)]
    rho: dict[str, dict[str, float]] = {}
    for name in ORDERED_BY:
        rho[name] = {
            group: _rank_agreement(measured, by[name], methods)
            for group, methods in (("all", list(measured)), ("half", half))
        }
        lines.append(
            f"\nSpearman(precision, {name} score) over the {len(measured) * len(rows[0].folders)}"
            f" runs that draw from the source: {rho[name]['all']:+.2f}; over the "
            f"{len(half) * len(rows[0].folders)} that draw half their rows from it "
            f"({', '.join(half)}): {rho[name]['half']:+.2f}."
        )
    units = [labels[f.parent] for f in rows[0].folders]
    if all("labels" in u for u in units):  # labels.json from before the falls were measured
        truth = _falls(_mean([u["labels"] for u in units]))
        lines.append(
            f"\nThe labels themselves rank the falls at {truth} "
            "(a uniform draw: 0.50): a scorer far below that discards the source's falls beyond "
            "their gap."
        )
    lines.append(filter_table(measured, units))
    return "\n".join(lines) + "\n", {"runs": measured, "spearman": rho}


def _rank_agreement(
    measured: dict[str, list[dict[str, float]]], rows: dict[str, MethodScores], methods: list[str]
) -> float:
    """Spearman(precision, score) over every run (seed) of `methods`."""
    points = [
        (run["precision"], score)
        for m in methods
        for run, score in zip(measured[m], rows[m].scores, strict=True)
    ]
    return spearman(*np.array(points).T) if points else float("nan")


def filter_table(measured: dict[str, list[dict[str, float]]], units: list[dict[str, Any]]) -> str:
    """What `dynshift filter` would keep by each scorer (the top xi of the whole source): the
    runs' own and the scorers `grid_labels.py --scorer` fitted with each unit's seed (those
    judged on every unit)."""
    found = {m: runs for m, runs in measured.items() if "filter_precision" in runs[0]}
    shared = set.intersection(*(set(u.get("scorers", {})) for u in units))
    found |= {
        f"{name} (not trained)": [u["scorers"][name] for u in units] for name in sorted(shared)
    }
    if not found:
        return ""
    lines = [
        "\nWhat `dynshift filter` would keep by each scorer's scores (the top xi of the whole "
        "source), on the same data:\n",
        "| scores of | precision | kept terminal share | falls' rank: terminal, 5 before |",
        "|---|---|---|---|",
    ]
    for name, runs in found.items():
        mean = _mean(runs)
        lines.append(
            f"| {name} | {mean['filter_precision']:.3f} | {mean['filter_terminal_share']:.4f} "
            f"| {_falls(mean)} |"
        )
    return "\n".join(lines)


def _mean(runs: list[dict[str, Any]]) -> dict[str, float]:
    """The mean over seeds of each measure the runs share (their numbers only)."""
    return {k: float(np.mean([r[k] for r in runs])) for k in runs[0] if k != "scorer_from"}


def curves(rows: list[MethodScores], reference: str) -> dict[str, dict[str, list[float]]]:
    """Per column: evaluation steps and the mean and std over seeds of the normalised score."""
    out = {}
    for r in rows:
        seeds = [evaluation_scores(folder, reference) for folder in r.folders]
        n = min(len(scores) for _, scores in seeds)
        values = np.array([scores[:n] for _, scores in seeds])
        out[r.method] = {
            "step": seeds[0][0][:n].tolist(),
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


def plot(curve: dict[str, dict[str, list[float]]], reference: str, path: Path) -> None:
    """Mean learning curves (normalised under `reference`), one std shaded."""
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
    ax.set_ylabel(f"normalised score ({AXIS[reference]})")
    ax.set_title("IQL on Hopper-v5: mean over seeds, one std shaded")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(runs: list[Path], full: list[Path], out: Path) -> str:
    """Writes grid.md, grid.json and curves.png under `out`; returns the Markdown."""
    return write_report(lambda last, ref: scores(runs, full, last, ref), ORDERINGS, out)


def _seed_word(units: list[Path]) -> str:
    return "seeds" if len(units) > 1 else "seed"


def units_report(results: Path, budget: int, out: Path) -> str:
    """The report of every unit landed under `results` at `budget` (saying which)."""
    units = landed_units(results, budget)
    if not units:
        raise SystemExit(f"no unit has landed at {budget} steps under {results}")
    header = (
        f"### The units this report is built from ({len(units)} {_seed_word(units)})\n\n"
        + landed_table(units)
        + "\n"
        + expert_note(units)
    )
    if waiting := pending(results):
        header += "\n" + waiting
    rows: Rows = lambda last, ref: unit_scores(units, last, ref)  # noqa: E731
    return write_report(rows, unit_orderings(units), out, header, UNIT_REFERENCE)


BLOCK = ("<!-- grid units: {} -->", "<!-- end grid units -->")


def summary(results: Path) -> str:
    """What docs/results.md quotes of the landed units: at each budget (largest first), the
    units, their scores (`SCORES`) against D4RL's references, and the orderings."""
    landed, waiting = budgets(results), pending(results)
    if not landed:
        return (
            "No grid unit has landed whole yet. `SEEDS=0 bash pipelines/grid-units.sh` runs "
            "and lands the first (without SEEDS, every seed).\n"
            + ("\n" + waiting if waiting else "")
        )
    parts = [waiting] if waiting else []
    for budget in reversed(landed):
        units = landed_units(results, budget)
        seeds = ", ".join(u.parent.name[1:] for u in units)
        parts.append(
            f"#### At {budget} IQL steps ({_seed_word(units)} {seeds})\n\n" + landed_table(units)
        )
        parts.append(expert_note(units))
        rows = {name: unit_scores(units, last, UNIT_REFERENCE) for name, last in SCORES.items()}
        for name, table in rows.items():
            parts.append(f"{name} score, {AXIS[UNIT_REFERENCE]}:\n\n")
            parts.append(score_table(table))
        for name in ORDERED_BY:
            parts.append(f"Orderings ({name} score), bootstrap over seeds:\n\n")
            parts.append(ordering_table(rows[name], unit_orderings(units)))
        if labels := label_table(rows)[0]:
            parts.append("What the drawn source rows hold of the true gap (`grid_labels.py`):\n\n")
            parts.append(labels)
    return "\n".join(parts)


def update_page(page: Path, results: Path) -> None:
    """Rewrites the page's grid-units block (between `BLOCK`'s markers) from `results`."""
    text = page.read_text()
    start, end = BLOCK[0].format(results), BLOCK[1]
    if start not in text or end not in text:
        raise SystemExit(f"{page} has no block {start} ... {end}")
    head, rest = text.split(start, 1)
    tail = rest.split(end, 1)[1]
    page.write_text(f"{head}{start}\n{summary(results)}{end}{tail}")


def write_report(
    rows_of: Rows,
    orderings: tuple[tuple[str, str], ...],
    out: Path,
    header: str = "",
    reference: str = "target",
) -> str:
    """grid.md, grid.json and curves.png under `out` from the rows `rows_of` gives; the
    orderings and curves normalise under `reference` (the tables under both)."""
    out.mkdir(parents=True, exist_ok=True)
    parts, tables = [header] if header else [], {}
    record: dict[str, Any] = {}
    for ref in REFERENCES:
        for name, last in SCORES.items():
            rows = tables[(name, ref)] = rows_of(last, ref)
            parts.append(f"### {name} score, normalised with {REFERENCES[ref]}\n")
            parts.append(score_table(rows))
            record[f"{name}/{ref}"] = {
                r.method: {"seeds": list(r.seeds), "scores": r.scores.tolist()} for r in rows
            }
    windows = {name: tables[(name, reference)] for name in ORDERED_BY}
    for name, rows in windows.items():
        parts.append(f"### Orderings ({name} score, {AXIS[reference]}), bootstrap over seeds\n")
        parts.append(ordering_table(rows, orderings))
    rows = windows[ORDERED_BY[0]]  # every window holds the same runs: their shares and curves
    parts.append("### What each method trains on (mean over seeds)\n")
    table, record["source_shares"] = share_table(rows)
    parts.append(table)
    table, record["labels"] = label_table(windows)
    if table:
        parts.append("### What the drawn source rows hold of the true gap (mean over seeds)\n")
        parts.append(table)
    curve = record["curves"] = curves(rows, reference)
    parts.append(f"### Mean learning curves ({AXIS[reference]}; mean over seeds per evaluation)\n")
    parts.append(curve_table(curve))
    text = "\n".join(parts)
    (out / "grid.md").write_text(text)
    (out / "grid.json").write_text(json.dumps(record, indent=1))
    plot(curve, reference, out / "curves.png")
    return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, nargs="+")
    parser.add_argument("--full", type=Path, nargs="+")
    parser.add_argument("--units", type=Path, help="a results folder of landed units")
    parser.add_argument("--budget", type=int, help="with --units: the budget to report")
    parser.add_argument("--out", type=Path)
    parser.add_argument("--update", type=Path, help="with --units: rewrite this page's block")
    args = parser.parse_args()
    if args.units is not None and args.update is not None:
        update_page(args.update, args.units)
    elif args.out is None:
        parser.error("give --out (or --units with --update)")
    elif args.units is not None:
        if args.budget is None or args.runs or args.full:
            parser.error("--units takes --budget, and no --runs or --full")
        print(units_report(args.units, args.budget, args.out))
    elif args.runs and args.full:
        print(report(args.runs, args.full, args.out))
    else:
        parser.error("give --runs and --full, or --units and --budget")


if __name__ == "__main__":
    main()
