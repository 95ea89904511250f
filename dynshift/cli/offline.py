"""`dynshift train` and `dynshift compare`: IQL runs scored in the target env, and their table."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from dynshift.cli.options import config_from, config_options, settings_options
from dynshift.cli.progress import ProgressBar
from dynshift.core.overrides import read_settings, with_settings
from dynshift.offline.iql import IQLConfig
from dynshift.offline.train import TrainConfig


@click.command()
@config_options(TrainConfig, exclude=("iql",))
@config_options(IQLConfig, only=("steps", "seed"), required=("steps",))
@settings_options("--iql", "--iql-config", "IQL", "batch=512")
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="The run folder to write (built aside, renamed into place at the end).",
)
@click.option("--force", is_flag=True, help="Replace an existing run folder.")
def train(
    steps: int,
    seed: int,
    settings: tuple[str, ...],
    settings_file: Path | None,
    out: Path,
    force: bool,
    **params: Any,
) -> None:
    """IQL on target (+ source) data, scored in the target dataset's eval env."""
    from dynshift.offline.train import train as run_training

    iql = with_settings(
        IQLConfig(steps=steps, seed=seed),
        read_settings(settings, "--iql", settings_file),
        "IQL",
        fixed=("steps", "seed"),
    )
    config = config_from(TrainConfig, params, iql=iql)
    progress = ProgressBar(label="IQL", score_name="score")
    try:
        record = run_training(config, out, force=force, progress=progress)
    finally:
        progress.stop()
    click.echo(
        f"{config.method}: normalised score {record['final_normalised_score']:.1f} in "
        f"{record['eval_env']} after {steps} steps "
        f"({record['steps_per_second']:.0f} steps/s); run in {out}"
    )


@click.command()
@click.argument(
    "run_dirs",
    nargs=-1,
    required=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
)
@click.option("--baseline", default=None, help="Method to report changes against, e.g. mix.")
def compare(run_dirs: tuple[Path, ...], baseline: str | None) -> None:
    """The paper-style table of runs: task x method, mean +- std over seeds (markdown)."""
    from dynshift.offline.compare import compare as table

    click.echo(table(list(run_dirs), baseline), nl=False)
