"""`dynshift leaderboard`: every scorer judged against ground-truth labels on a cached suite."""

from __future__ import annotations

from pathlib import Path

import click

from dynshift.cli.options import int_type
from dynshift.core.ranges import COUNT


@click.command()
@click.option(
    "--suite",
    type=click.Choice(["quick", "full"]),
    default="quick",
    show_default=True,
    help="quick: Hopper, under 40 minutes on 2 cores; full: Hopper, Walker2d and HalfCheetah.",
)
@click.option(
    "--scorer",
    "scorers",
    multiple=True,
    help="A scorer to judge (repeatable): a registered name, one with settings "
    "(NAME:key=value;key=value, judged as a scorer of its own), an entry point of group "
    "dynshift.scorers, or module:attr (a callable seed -> scorer). Default: every one.",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default="leaderboard",
    show_default=True,
    help="results.json (resumable), leaderboard.md and leaderboard.png go here.",
)
@click.option(
    "--jobs", type=int_type(COUNT), default=1, show_default=True, help="Rows measured at once."
)
@click.option(
    "--size", type=int_type(COUNT), help="Source transitions per case and seed (default: suite's)."
)
@click.option("--seeds", type=int_type(COUNT), help="Seeds per case (default: the suite's, 2).")
@click.option("--case", "cases", multiple=True, help="Only this case (repeatable).")
@click.option("--env", "envs", multiple=True, help="Only this env's cases (repeatable).")
@click.option(
    "--merge",
    multiple=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Take in the rows of another leaderboard folder first (repeatable).",
)
@click.option("--force", is_flag=True, help="Drop the rows already in --out; measure afresh.")
@click.option(
    "--table-only",
    is_flag=True,
    help="Measure nothing: write the table of the rows in --out and --merge (boards run "
    "elsewhere or at other sizes, shown as one).",
)
@click.option(
    "--policies",
    type=click.Path(file_okay=False, exists=True, path_type=Path),
    help="Record with the policy files <env>-<quality>.safetensors here, not the shipped ones.",
)
def leaderboard(
    suite: str,
    scorers: tuple[str, ...],
    out: Path,
    jobs: int,
    size: int | None,
    seeds: int | None,
    cases: tuple[str, ...],
    policies: Path | None,
    envs: tuple[str, ...],
    merge: tuple[Path, ...],
    force: bool,
    table_only: bool,
) -> None:
    """Judge scorers against the true dynamics gap on a labelled, behaviour-matched suite.

    The suite's data is recorded with the shipped behaviour policies (minutes, no SAC) under
    MINARI_DATASETS_PATH and reused; rows resume where a killed run stopped.
    """
    from dynshift.leaderboard.board import BoardConfig, run_board
    from dynshift.leaderboard.judge import best_filter, eligible, every_scorer

    chosen = scorers or tuple(every_scorer())
    config = BoardConfig(
        suite, chosen, out, jobs, size, seeds, cases, policies, envs, merge, force, table_only
    )
    rows = run_board(config, say=click.echo)
    click.echo(f"wrote {out / 'leaderboard.md'} and {out / 'leaderboard.png'}")
    first = best_filter(rows)
    if first is not None:
        why = "" if eligible(first) else ": none is above random everywhere and keeps the mixtures"
        click.echo(f"the default's rule picks {first.scorer} on this board{why}")
