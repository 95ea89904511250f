"""`dynshift pipeline run|status FILE`: recipes of named, cached, resumable steps."""

from __future__ import annotations

from pathlib import Path

import click

from dynshift.cli.options import int_type
from dynshift.core.errors import DynshiftError
from dynshift.core.ranges import COUNT

RECIPE = click.argument("recipe_file", type=click.Path(dir_okay=False, path_type=Path))
BUDGET = click.option(
    "--budget",
    help="One of the recipe's budgets (e.g. smoke): smaller settings, in its own workdir.",
)


@click.group()
def pipeline() -> None:
    """Run a recipe (pipelines/*.yaml) of dynshift steps, cached and resumable."""


@pipeline.command()
@RECIPE
@click.option("--executor", type=click.Choice(["local", "ray"]), default="local",
              show_default=True,
              help="Where steps run: processes on this machine, or Ray tasks.")  # fmt: skip
@click.option("--address", help="With --executor ray: the cluster (ray start --head's address); "
              "default: a local Ray instance.")  # fmt: skip
@click.option("--max-parallel", type=int_type(COUNT), default=1, show_default=True,
              help="Steps that may run at once (independent ones only).")  # fmt: skip
@click.option("--dry-run", is_flag=True, help="Validate and plan: steps, state, CPU-hours.")
@BUDGET
def run(
    recipe_file: Path,
    executor: str,
    address: str | None,
    max_parallel: int,
    dry_run: bool,
    budget: str | None,
) -> None:
    """Run every step that is not done; a killed run continues where it stopped."""
    from dynshift.recipes import load_recipe, run_recipe, states
    from dynshift.recipes.plan import estimate

    recipe = load_recipe(recipe_file, budget)
    if dry_run:
        status = {s.step.id: s.status for s in states(recipe)}
        total = 0.0
        for e in estimate(recipe):
            todo = status[e.step.id] != "done"
            total += e.cpu_seconds if todo else 0.0
            click.echo(
                f"{'run ' if todo else 'skip'} {e.step.id:<24} dynshift {e.step.run:<9} "
                f"{e.cpu_seconds / 3600:8.2f} CPU-h  {e.note}"
            )
        click.echo(f"{len(recipe.steps)} steps; to run: {total / 3600:.2f} CPU-hours (estimate)")
        return
    if address is not None and executor != "ray":
        raise DynshiftError("--address is for --executor ray")
    run_recipe(recipe, max_parallel, echo=click.echo, executor=executor, address=address)
    click.echo(f"{recipe.name}: every step done (state in {recipe.workdir / '.pipeline'})")


@pipeline.command()
@RECIPE
@BUDGET
def status(recipe_file: Path, budget: str | None) -> None:
    """What is done, running, failed, stale or pending, with each step's output."""
    from dynshift.recipes import load_recipe, states

    recipe = load_recipe(recipe_file, budget)
    for s in states(recipe):
        click.echo(f"{s.status:<8} {s.step.id:<24} {s.output}")
