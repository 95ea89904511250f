"""`dynshift leaderboard`: build the suite, judge the scorers, write the table and the plot.

The data is recorded first (cached: a dataset that exists is reused), then every missing
(case, scorer, seed) row is measured, `jobs` at a time in worker processes of one torch thread
each, and appended to ``results.json`` as it finishes; ``leaderboard.md`` and
``leaderboard.png`` are rebuilt from all rows at the end. A killed run resumes where it
stopped. A board is one recording: a row measured on other bytes under the same dataset ids
(another machine's rollouts) is measured again on this machine's.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dynshift.core.errors import DynshiftError
from dynshift.core.files import atomic_write_text, check_writable_dir
from dynshift.leaderboard.judge import (
    Results,
    by_case,
    made_with,
    measure,
    scorer_factory,
    seeded,
    skill,
    standings,
)
from dynshift.leaderboard.suite import (
    SUITES,
    Case,
    SuiteConfig,
    case_bytes,
    case_ids,
    case_recorded,
    read_case,
    record_case,
)


@dataclass(frozen=True)
class BoardConfig:
    """One leaderboard run.

    Attributes:
        suite: "quick" (Hopper, under 40 minutes on 2 cores) or "full" (three envs).
        scorers: The scorers to judge (registered names, entry points or module:attr).
        out: Where results.json, leaderboard.md and leaderboard.png go.
        jobs: Rows measured at once (one process and one torch thread each).
        size: Source transitions per case and seed (None: the suite's).
        seeds: Seeds per case (None: the suite's).
        cases: Only these cases (their names, e.g. hopper/morph-paper; empty: all).
        policies: A folder of policy files to record with instead of the shipped ones.
        envs: Only the cases of these envs (empty: all).
        merge: Other leaderboard folders whose rows are taken in first (measured elsewhere:
            another machine, or a recipe's step per env).
        force: Drop the rows already in `out` and measure afresh.
        table_only: Measure nothing: the table and plot of the rows in `out` and `merge`
            (boards run on several machines, or at several sizes, shown as one; rows are
            grouped by case name, so a case measured at two sizes is averaged over both).
    """

    suite: str
    scorers: tuple[str, ...]
    out: Path
    jobs: int = 1
    size: int | None = None
    seeds: int | None = None
    cases: tuple[str, ...] = field(default_factory=tuple)
    policies: Path | None = None
    envs: tuple[str, ...] = field(default_factory=tuple)
    merge: tuple[Path, ...] = field(default_factory=tuple)
    force: bool = False
    table_only: bool = False

    def __post_init__(self) -> None:
        if self.suite not in SUITES:
            raise DynshiftError(f"unknown suite {self.suite!r}; valid: {', '.join(SUITES)}")
        for name in self.scorers:
            scorer_factory(name)  # an unknown scorer fails here, before any data
        if self.jobs < 1:
            raise DynshiftError(f"--jobs must be >= 1, got {self.jobs}")
        if self.size is not None and self.size < 20:
            raise DynshiftError(f"--size must be >= 20, got {self.size}")
        if self.seeds is not None and self.seeds < 1:
            raise DynshiftError(f"--seeds must be >= 1, got {self.seeds}")
        every = SUITES[self.suite][0]()
        bad_env = sorted(set(self.envs) - {c.env for c in every})
        if bad_env:
            valid = ", ".join(sorted({c.env for c in every}))
            raise DynshiftError(f"no {bad_env[0]} case in suite {self.suite}; valid: {valid}")
        for folder in self.merge:
            if not (Path(folder) / "results.json").is_file():
                raise DynshiftError(f"--merge {folder}: no results.json there")
        names = {c.name for c in every}
        unknown = sorted(set(self.cases) - names)
        if unknown:
            raise DynshiftError(f"unknown case {unknown[0]}; valid: {', '.join(sorted(names))}")

    def settings(self) -> SuiteConfig:
        base = SUITES[self.suite][1]
        return SuiteConfig(
            size=self.size or base.size,
            target_fraction=base.target_fraction,
            seeds=self.seeds or base.seeds,
            xi=base.xi,
            policies=self.policies,
        )

    def suite_cases(self) -> tuple[Case, ...]:
        cases = SUITES[self.suite][0]()
        return tuple(
            c
            for c in cases
            if (not self.cases or c.name in self.cases) and (not self.envs or c.env in self.envs)
        )


Task = tuple[Case, str, int, list[str]]


def run_board(config: BoardConfig, say: Callable[[str], None] = print) -> list[dict[str, Any]]:
    """Records what is missing, measures what is missing; returns every row."""
    settings = config.settings()
    check_writable_dir(config.out)
    results = Results(config.out / "results.json", fresh=config.force)
    results.take_in(row for f in config.merge for row in Results(Path(f) / "results.json").rows)
    if config.table_only:
        write_report(results.rows, config.out)
        return results.rows
    tasks: list[Task] = []
    for case in config.suite_cases():
        for seed in range(settings.seeds):
            ids = case_ids(case, settings, seed)
            wanted = [s for s in config.scorers if seed == 0 or seeded(s)]
            todo = _todo(results, (case, seed, ids), wanted, settings, say)
            tasks += [(case, s, seed, ids) for s in todo]
    say(f"{len(tasks)} rows to measure, {config.jobs} at a time")
    for row in _measure_all(tasks, settings, config.jobs):
        results.add(row)
        say(
            f"{row['case']} {row['scorer']} seed {row['seed']}: precision "
            f"{row['precision']:.3f} (random {row['random_precision']:.3f}), "
            f"{row['seconds']:.0f} s"
        )
    write_report(results.rows, config.out)
    return results.rows


def _todo(
    results: Results,
    draw: tuple[Case, int, list[str]],
    wanted: list[str],
    settings: SuiteConfig,
    say: Callable[[str], None],
) -> list[str]:
    """Of the `wanted` scorers on one draw (case, seed, dataset ids), those without a row and
    those whose row was measured on other bytes than this machine's recording: a board is one
    recording (one case's precision moved by 0.15 between two CPUs' rollouts of one draw)."""
    case, seed, ids = draw
    missing = [s for s in wanted if not results.has(case.name, s, seed, ids)]
    if not missing and not case_recorded(ids):
        return []  # every row is there, and no recording here to hold them to
    if missing:
        say(f"data: {case.name} seed {seed}")
        record_case(case, settings, seed)
    other = results.other_bytes(case.name, seed, ids, case_bytes(ids))
    again = [s for s in wanted if s in other]
    if again:
        say(
            f"{case.name} seed {seed}: {len(again)} rows were measured on other bytes under "
            "these ids (another machine's recording); measuring them again"
        )
    if set(other) - set(wanted):
        say(
            f"{case.name} seed {seed}: the rows of {', '.join(sorted(set(other) - set(wanted)))} "
            "are another recording's; pass them as --scorer to measure them on this one"
        )
    return missing + again


def _measure_all(tasks: list[Task], settings: SuiteConfig, jobs: int) -> Iterator[dict[str, Any]]:
    if jobs == 1:
        for task in tasks:
            yield _row(task, settings)
        return
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(jobs, mp_context=context) as pool:
        futures = [pool.submit(_row, task, settings) for task in tasks]
        for future in concurrent.futures.as_completed(futures):
            yield future.result()


def _row(task: Task, settings: SuiteConfig) -> dict[str, Any]:
    """One measurement (in a worker: one torch thread, whatever the load)."""
    from dynshift.core.threads import GOVERNOR

    GOVERNOR.request(1)
    GOVERNOR.start()
    case, name, seed, ids = task
    target, source = read_case(ids)
    assert source.gaps is not None
    row: dict[str, Any] = {"case": case.name, **asdict(case), "scorer": name, "seed": seed}
    row |= {"xi": settings.xi, "n_target": len(target), "n_source": len(source)}
    row |= {"mean_gap": float(source.gaps.mean())}
    row |= measure(name, target, source, settings.xi, seed)
    policies = {q: settings.policy_sha256(case.env, q) for q in ("medium", case.behaviour)}
    return row | {"made_with": made_with(target, source, ids) | {"policy_sha256": policies}}


# --- the report ---------------------------------------------------------------------------


def table(rows: list[dict[str, Any]]) -> str:
    """Markdown: the standings, then precision per case and scorer (mean over seeds)."""
    ranked = standings(rows)
    lines = [
        "| rank | scorer | worst skill | worst case | mean skill | lowest mixture | cases | "
        "seconds |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for i, s in enumerate(ranked, start=1):
        mixtures = "" if s.mixtures is None else f"{s.mixtures:.3f}"
        lines.append(
            f"| {i} | `{s.scorer}` | {s.worst:+.3f} | {s.worst_case} | {s.mean:+.3f} | "
            f"{mixtures} | {s.cases} | {s.seconds:.0f} |"
        )
    names = [s.scorer for s in ranked]
    groups = by_case(rows)
    cases = sorted({r["case"] for r in rows}, key=lambda c: [r["case"] for r in rows].index(c))
    lines += ["", "| case | mean gap | random | " + " | ".join(f"`{n}`" for n in names) + " |"]
    lines.append("|---|---|---|" + "---|" * len(names))
    for case in cases:
        some = next(r for r in rows if r["case"] == case)
        cells = []
        for name in names:
            group = groups.get((case, name), [])
            if group:
                p = np.array([g["precision"] for g in group])
                cells.append(f"{p.mean():.3f}" + (f" +- {p.std():.3f}" if len(p) > 1 else ""))
            else:
                cells.append("")
        lines.append(
            f"| {case} | {some['mean_gap']:.4f} | {some['random_precision']:.2f} | "
            + " | ".join(cells)
            + " |"
        )
    return "\n".join(lines) + "\n"


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    """Skill per case (columns) and scorer (rows) as a heat map, best scorer on top."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [s.scorer for s in standings(rows)]
    cases = list(dict.fromkeys(r["case"] for r in rows))
    groups = by_case(rows)
    grid = np.full((len(names), len(cases)), np.nan)
    for i, name in enumerate(names):
        for j, case in enumerate(cases):
            if (case, name) in groups:
                grid[i, j] = np.mean([skill(r) for r in groups[(case, name)]])
    fig, ax = plt.subplots(figsize=(1.0 + 0.9 * len(cases), 1.0 + 0.4 * len(names)))
    image = ax.imshow(grid, cmap="RdYlGn", vmin=-0.5, vmax=1.0, aspect="auto")
    ax.set_xticks(range(len(cases)), cases, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(len(names)), names, fontsize=8)
    for i in range(len(names)):
        for j in range(len(cases)):
            if np.isfinite(grid[i, j]):
                ax.text(j, i, f"{grid[i, j]:.2f}", ha="center", va="center", fontsize=7)
    fig.colorbar(image, ax=ax, label="skill: (precision - random) / (1 - random)")
    ax.set_title("scorers against the labels (xi = 0.25), best worst case on top", fontsize=9)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def write_report(rows: list[dict[str, Any]], out: Path) -> None:
    if not rows:
        return
    atomic_write_text(out / "leaderboard.md", table(rows))
    plot(rows, out / "leaderboard.png")
