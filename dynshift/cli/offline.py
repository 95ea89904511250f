"""`dynshift train` and `dynshift compare`: IQL runs scored in the target env, and their table."""

from __future__ import annotations

import itertools
import re
from pathlib import Path
from typing import Any

import click

from dynshift.cli.options import (
    NamesChoice,
    config_from,
    config_options,
    given,
    int_type,
    settings_options,
)
from dynshift.cli.progress import ProgressBar
from dynshift.core.errors import DynshiftError
from dynshift.core.overrides import read_settings, with_settings
from dynshift.core.ranges import COUNT
from dynshift.offline.compare import REFERENCES
from dynshift.offline.iql import IQLConfig
from dynshift.offline.methods import METHODS
from dynshift.offline.train import TrainConfig, trained_scorer
from dynshift.offline.units import CANDIDATES, UnitConfig
from dynshift.scoring.registry import SCORERS


@click.command()
@config_options(TrainConfig, exclude=("iql", "method", "scorer_settings"))
@click.option(
    "--scorer-set",
    "scorer_items",
    multiple=True,
    help="Setting key=value of the scorer each run trains, e.g. updates=2000 (repeatable); "
    "runs whose scorer learns nothing (oracle, random) take none.",
)
@click.option(
    "--method",
    "methods",
    multiple=True,
    required=True,
    type=NamesChoice(METHODS),
    help="How each step's batch is drawn; repeat it to train several methods as one stack.",
)
@config_options(IQLConfig, only=("steps", "seed"), required=("steps",))
@click.option(
    "--seeds", default=None, help="Several seeds as one stack, e.g. 0,1,2 (not with --seed)."
)
@settings_options("--iql", "--iql-config", "IQL", "batch=512")
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="The run folder; with several runs, the folder of their METHOD-sSEED folders.",
)
@click.option("--force", is_flag=True, help="Replace existing run folders (and stale checkpoints).")
def train(
    methods: tuple[str, ...],
    steps: int,
    seed: int,
    seeds: str | None,
    settings: tuple[str, ...],
    settings_file: Path | None,
    out: Path,
    force: bool,
    scorer_items: tuple[str, ...],
    **params: Any,
) -> None:
    """IQL on target (+ source) data, scored in the target dataset's eval env.

    Several --method and --seeds train together in one process (stacked networks, one batched
    update per step); every run writes its own folder. A killed run resumes from its last
    evaluation when the same command is given again.
    """
    from dynshift.offline.runner import train_runs

    seed_list = _seeds(seeds, seed)
    scorer, scorer_model = params.pop("scorer"), params.pop("scorer_model")
    kind = SCORERS.get(scorer).estimates if scorer else None
    settings_map = read_settings(settings, "--iql", settings_file)
    scorer_settings = read_settings(scorer_items, "--scorer-set")
    configs = []
    for method, s in itertools.product(methods, seed_list):
        iql = with_settings(
            IQLConfig(steps=steps, seed=s), settings_map, "IQL", fixed=("steps", "seed")
        )
        mine = scorer if scorer and _takes_scorer(method, kind) else None
        model = scorer_model if _takes_scorer(method) else None
        learns = trained_scorer(method, mine, model) is not None
        configs.append(
            config_from(
                TrainConfig, params, method=method, scorer=mine, scorer_model=model, iql=iql,
                scorer_settings=scorer_settings if learns else {},
            )
        )  # fmt: skip
    if scorer and not any(c.scorer for c in configs):
        raise DynshiftError(
            f"--scorer {scorer}: no method of {list(methods)} takes it; valid: "
            + ", ".join(m for m in METHODS if _takes_scorer(m, kind))
        )
    if scorer_model and not any(c.scorer_model for c in configs):
        raise DynshiftError(
            f"--scorer-model: no method of {list(methods)} takes a saved scorer; valid: "
            + ", ".join(m for m in METHODS if _takes_scorer(m))
        )
    if scorer_settings and not any(c.scorer_settings for c in configs):
        raise DynshiftError(f"--scorer-set: no method of {list(methods)} trains a scorer")
    single = len(configs) == 1
    outs = [out if single else out / f"{c.method}-s{c.iql.seed}" for c in configs]
    progress = ProgressBar(label="IQL" if single else f"IQL x{len(configs)}", score_name="score")
    try:
        records = train_runs(configs, outs, force=force, progress=progress)
    finally:
        progress.stop()
    for record, folder in zip(records, outs, strict=True):
        click.echo(
            f"{record['method']} seed {record['seed']}: normalised score "
            f"{record['final_normalised_score']:.1f} in {record['eval_env']} after {steps} steps; "
            f"run in {folder}"
        )
    rate = records[0]["steps_per_second"]
    if rate:
        click.echo(f"{rate:.0f} steps/s per run, {rate * len(records):.0f} in all")


def _takes_scorer(method: str, kind: str | None = None) -> bool:
    """Whether --scorer (of estimate `kind`) or --scorer-model applies to `method` in a stack:
    it ranks or relabels with scores of that kind and is not defined by its own scorer (oracle
    ranks by the labels whatever the stack's igdf uses)."""
    entry = METHODS.get(method)
    if entry.scores is None or entry.fixed_scorer:
        return False
    return kind is None or entry.scores == kind


def _seeds(text: str | None, seed: int) -> list[int]:
    """--seeds as a list (commas or spaces), or the one --seed."""
    if text is None:
        return [seed]
    if given("seed"):
        raise DynshiftError("give --seed or --seeds, not both")
    try:
        values = [int(v) for v in re.split(r"\s*,\s*|\s+", text.strip())]
    except ValueError:  # an empty item too (0,,1)
        raise DynshiftError(f"--seeds takes integers like 0,1,2; got {text!r}") from None
    if not values or len(set(values)) != len(values):
        raise DynshiftError(f"--seeds needs distinct integers, got {text!r}")
    return values


@click.command()
@click.argument(
    "run_dirs",
    nargs=-1,
    required=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
)
@click.option("--baseline", default=None, help="Method to report changes against, e.g. mix.")
@click.option(
    "--last",
    default=1,
    show_default=True,
    type=int_type(COUNT),
    help="Score a run by the mean of its last N evaluations (1: the final one).",
)
@click.option(
    "--reference",
    default="target",
    show_default=True,
    type=click.Choice(list(REFERENCES)),
    help="Normalise against the target dataset's references (a measured expert) or D4RL's.",
)
def compare(run_dirs: tuple[Path, ...], baseline: str | None, last: int, reference: str) -> None:
    """The paper-style table of runs: task x method over seeds, bootstrap intervals (markdown).

    A cell is mean +- std [95% bootstrap interval of the mean] (n=seeds).

    RUN_DIRS are run folders or folders of them (a stacked train's --out). Runs of them
    still training (or killed while training) are not in the table; a note names them, with
    their step and last evaluation.
    """
    from dynshift.offline.compare import compare as table
    from dynshift.offline.runner import in_progress

    click.echo(table(list(run_dirs), baseline, last, reference), nl=False)
    training = [run for folder in run_dirs for run in in_progress(folder)]
    if training:
        runs = "; ".join(map(str, training))
        click.echo(f"note: still training, so not in the table: {runs}", err=True)


@click.command()
@config_options(UnitConfig, exclude=("iql_settings", "scorer_settings", "candidates", "runs"))
@click.option(
    "--candidate",
    "candidates",
    multiple=True,
    type=NamesChoice(SCORERS),
    help="A scorer the scorers part trains igdf with (repeatable; default: "
    + ", ".join(CANDIDATES)
    + ").",
)
@click.option(
    "--run",
    "runs",
    multiple=True,
    help="Train only this run of --part (repeatable; its folder name, e.g. igdf): it stays "
    "checkpointed and nothing lands until a call without --run finds every run of the part.",
)
@click.option(
    "--iql-set",
    "iql_items",
    multiple=True,
    help="IQL setting key=value of every run, e.g. batch=256 (repeatable).",
)
@click.option(
    "--scorer-set",
    "scorer_items",
    multiple=True,
    help="Setting key=value of every scorer a run trains, e.g. updates=2000 (repeatable).",
)
@click.option(
    "--work",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("workdir/grid"),
    show_default=True,
    help="Where the runs train and checkpoint (kept for the next budget's unit).",
)
@click.option(
    "--results",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("docs/results/grid-v3"),
    show_default=True,
    help="Where a finished unit lands: RESULTS/s<seed>/b<budget>/.",
)
@click.option("--commit", is_flag=True, help="git-commit the landed unit's folder when it lands.")
def unit(
    candidates: tuple[str, ...],
    runs: tuple[str, ...],
    iql_items: tuple[str, ...],
    scorer_items: tuple[str, ...],
    work: Path,
    results: Path,
    commit: bool,
    **params: Any,
) -> None:
    """One unit of the reproduction grid: a seed's data, every method, trained to --budget.

    The data is recorded from the shipped medium policy (the target at 100% and its first
    10%, a labelled behaviour-matched source); every method of the grid trains as one stack
    on the small target and the source (the stack part), then target-only on 100% (the full
    part; --part runs one; --part scorers trains igdf with each --candidate scorer on the
    stack's data). Each finished part lands its run records, metrics and curves in
    RESULTS/s<seed>/b<budget>/; a killed one lands nothing and the same command resumes it.
    With the work folder kept, the next --budget continues the same runs from their
    checkpoints. --run trains some of a part's runs, so that they share out over cores: the
    part lands when a call without --run finds every one of them checkpointed at the budget.
    """
    from dynshift.offline.units import commit_landed, run_unit

    cfg = config_from(
        UnitConfig,
        params,
        iql_settings=read_settings(iql_items, "--iql-set"),
        scorer_settings=read_settings(scorer_items, "--scorer-set"),
        candidates=candidates or CANDIDATES,
        runs=runs,
    )
    folder = run_unit(cfg, work, results, log=lambda line: click.echo(line, err=True))
    if commit and not runs:  # runs trained on their own land nothing to commit
        click.echo(commit_landed(folder))
    click.echo(f"seed {cfg.seed} at {cfg.budget} steps: {folder}")
