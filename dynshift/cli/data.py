"""Dataset commands: `collect`, `label`, `subset`, `import`, `export`, `info`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click

from dynshift.cli.options import config_from, config_options, given, int_type, settings_options
from dynshift.cli.progress import ProgressBar
from dynshift.core.overrides import read_settings
from dynshift.core.ranges import COUNT
from dynshift.data.collect import CollectConfig
from dynshift.data.experts import ExpertUnit
from dynshift.data.sac import SACConfig


@click.command("import")
@click.argument("file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--env", "env", required=True, help="Preset, stock env, or env with --shift.")
@click.option("--shift", "shift_text", default=None, help="Shift spec of the env that made it.")
@click.option("--dataset-id", required=True, help="Minari id, namespace/name-vN.")
@click.option("--force", is_flag=True, help="Replace an existing dataset.")
def import_(file: Path, env: str, shift_text: str | None, dataset_id: str, force: bool) -> None:
    """Import D4RL-layout HDF5 (observations, actions, rewards, terminals, timeouts).

    Reference scores are D4RL's constants for the env (the provenance says so).
    """
    import gymnasium

    from dynshift.data.d4rl import import_dataset
    from dynshift.envs.build import make_env, resolve

    base, _ = resolve(env, shift_text)
    dataset, dropped = import_dataset(
        file,
        dataset_id,
        make_env(env, shift=shift_text).spec,
        gymnasium.make(base.gym_id).spec,
        (base.d4rl_random, base.d4rl_expert),
        "D4RL constants (gym v2)",
        force=force,
    )
    click.echo(
        f"wrote {dataset_id}: {dataset.total_steps} transitions, "
        f"{dataset.total_episodes} episodes ({dropped} steps without s' dropped)"
    )


@click.command("export")
@click.argument("dataset_id")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--force", is_flag=True, help="Replace an existing regular file.")
def export(dataset_id: str, file: Path, force: bool) -> None:
    """Export a dataset to D4RL-layout HDF5 (with next_observations)."""
    from dynshift.data.d4rl import check_export_path, export_d4rl
    from dynshift.data.minari_io import load, read_transitions

    check_export_path(file, force)  # before reading the dataset
    data = read_transitions(load(dataset_id))
    export_d4rl(data, file, force=force)
    click.echo(f"wrote {file}: {len(data)} transitions")


@click.command()
@click.argument("dataset_id")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def info(dataset_id: str, as_json: bool) -> None:
    """Size, episodes, return statistics (raw and normalised), shift and provenance."""
    from dynshift.data.minari_io import summary

    result = summary(dataset_id)
    if as_json:
        click.echo(json.dumps(result, indent=2))
        return
    r = result["return"]
    click.echo(f"{dataset_id}: {result['total_steps']} steps, {result['total_episodes']} episodes")
    click.echo(
        f"  env {result['env']} shift {result['shift'] or '(none)'}; eval env {result['eval_env']}"
    )
    click.echo(
        f"  return mean {r['mean']:.2f} std {r['std']:.2f} min {r['min']:.2f} max {r['max']:.2f}"
    )
    if "d4rl_score" in result:
        d = result["d4rl_score"]
        click.echo(
            f"  D4RL score {d['mean']:.1f} +- {d['std']:.1f} ({d['reference']}: "
            f"{d['ref_min_score']:.6g} / {d['ref_max_score']:.6g})"
        )
    if "normalised_return" in result:
        n = result["normalised_return"]
        click.echo(
            f"  normalised {n['mean']:.1f} +- {n['std']:.1f} ({n['reference']}: "
            f"{result['ref_min_score']:.6g} / {result['ref_max_score']:.6g})"
        )
    click.echo("  provenance: " + json.dumps(result["provenance"], sort_keys=True))


@click.command()
@click.argument("dataset_id")
@click.option(
    "--fraction", type=float, help="Keep this fraction of the transitions, from the start."
)
@click.option(
    "--transitions", type=int_type(COUNT), help="Keep this many transitions from the start."
)
@click.option("--head-tail", is_flag=True, help="Keep the first and the last N (medium-expert).")
@click.option("--dataset-id", "new_id", required=True, help="Id of the subset.")
@click.option("--force", is_flag=True, help="Replace an existing dataset.")
def subset(
    dataset_id: str,
    fraction: float | None,
    transitions: int | None,
    head_tail: bool,
    new_id: str,
    force: bool,
) -> None:
    """The paper's reduced target data: the first N transitions (or first and last N)."""
    from dynshift.data.subsets import subset_dataset

    dataset = subset_dataset(
        dataset_id,
        new_id,
        transitions=transitions,
        fraction=fraction,
        head_tail=head_tail,
        force=force,
    )
    click.echo(f"wrote {new_id}: {dataset.total_steps} transitions of {dataset_id}")


@click.command()
@config_options(CollectConfig, exclude=("sac",))
@click.option("--dataset-id", required=True, help="Minari id, namespace/name-vN.")
@config_options(SACConfig, only=("total_steps",), flags={"total_steps": "--sac-steps"})
@click.option(
    "--workdir",
    type=click.Path(file_okay=False, path_type=Path),
    default="workdir",
    show_default=True,
    help="Where SAC runs (checkpoints, buffers, logs) live. Loaded without unpickling "
    "anything; a run folder dynshift did not make is refused.",
)
@settings_options("--sac", "--sac-config", "SAC", "learning_starts=1000")
@click.option("--force", is_flag=True, help="Replace an existing dataset.")
def collect(
    dataset_id: str,
    total_steps: int,
    workdir: Path,
    settings: tuple[str, ...],
    settings_file: Path | None,
    force: bool,
    **params: Any,
) -> None:
    """Train SAC (once per env and seed) and record a dataset of the given quality."""
    from dynshift.data.collect import collect as collect_dataset

    sac = read_settings(settings, "--sac", settings_file)
    if "total_steps" not in sac or given("total_steps"):  # an explicit flag wins
        sac["total_steps"] = str(total_steps)
    config = config_from(CollectConfig, params, sac=SACConfig().with_overrides(sac))
    progress = ProgressBar()
    try:
        dataset = collect_dataset(config, dataset_id, workdir, force=force, progress=progress)
    finally:
        progress.stop()
    made_by = f"policy file {config.policy_file}" if config.policy_file else f"SAC run in {workdir}"
    click.echo(
        f"wrote {dataset_id}: {dataset.total_steps} transitions, "
        f"{dataset.total_episodes} episodes ({made_by})"
    )


@click.command("export-policy")
@click.argument("dataset_id")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--workdir",
    type=click.Path(file_okay=False, path_type=Path),
    default="workdir",
    show_default=True,
    help="Where the SAC run that recorded DATASET_ID lives.",
)
@click.option(
    "--quality",
    type=click.Choice(["medium", "expert"]),
    default="medium",
    show_default=True,
    help="Which checkpoint: the dataset's medium one or the run's final (expert) one.",
)
def export_policy(dataset_id: str, file: Path, workdir: Path, quality: str) -> None:
    """Write a policy of the SAC run that recorded DATASET_ID as a policy file (safetensors).

    `dynshift collect --policy-file FILE` then records any env with it, without its SAC run.
    """
    from dynshift.data.policy_file import export_policy as export

    digest = export(dataset_id, workdir, file, quality)
    click.echo(f"wrote {file}: the {quality} policy of {dataset_id} (sha256 {digest[:16]})")


@click.command()
@click.argument("dataset_id")
@click.option("--target-env", required=True, help="Label target: a preset or a stock env.")
@click.option("--target-shift", default=None, help="Shift spec of a stock --target-env.")
@click.option("--output", default=None, help="Write a labelled copy under this id instead.")
@click.option("--force", is_flag=True, help="With --output: replace an existing dataset.")
def label(
    dataset_id: str, target_env: str, target_shift: str | None, output: str | None, force: bool
) -> None:
    """Add ground-truth dynamics-gap labels against a target env to a collected dataset.

    Every transition is replayed in the target from its recorded simulator state; the infos
    get the target's next observation and the gap (docs/collect.md).
    """
    from dynshift.data.labels import label_dataset

    dataset = label_dataset(dataset_id, target_env, target_shift, output=output, force=force)
    meta = json.loads(dataset.storage.metadata["dynshift"])["labels"]
    click.echo(
        f"labelled {dataset.spec.dataset_id} against {meta['target_id']}: mean gap "
        f"{meta['mean_gap']:.4g}, {meta['zero_gap_fraction']:.1%} of transitions exact"
    )


@click.command("expert-unit")
@config_options(ExpertUnit, exclude=("sac_settings",))
@click.option(
    "--sac",
    "sac_items",
    multiple=True,
    help="SAC setting key=value over RL Zoo's, e.g. eval_every=5000 (repeatable; every unit "
    "of a run must give the same).",
)
@click.option(
    "--workdir",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("workdir/experts"),
    show_default=True,
    help="Where the SAC run trains (its replay buffer and checkpoints, kept for the next unit).",
)
@click.option(
    "--results",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("docs/results/experts"),
    show_default=True,
    help="Where a unit lands: RESULTS/ENV/run.json and the policy at the milestone.",
)
@click.option(
    "--policies",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Where the unit that ends the run writes ENV-expert and ENV-medium (dynshift/policies "
    "to ship them).",
)
def expert_unit(
    sac_items: tuple[str, ...],
    workdir: Path,
    results: Path,
    policies: Path | None,
    **params: Any,
) -> None:
    """One unit of an expert's SAC run: train the stock env's run to --milestone and land it.

    The run (RL Zoo's settings, 1e6 steps, 10-episode evaluations) resumes from the work
    folder; every evaluation so far and the policy at the milestone land in RESULTS/ENV/. The
    unit that reaches the run's end also writes the expert (--expert-rule: the best of the best
    few checkpoints by fresh episodes, or the final one) and its D4RL medium (the first
    checkpoint at a third of the expert's return) to --policies. A longer run
    (--sac total_steps=N) goes on from the end of the finished shorter one in the work folder.
    """
    from dynshift.data.experts import run_expert_unit

    unit = config_from(ExpertUnit, params, sac_settings=read_settings(sac_items, "--sac"))
    progress = ProgressBar(f"SAC {unit.env}")
    try:
        record = run_expert_unit(
            unit, workdir, results, policies, progress, log=lambda line: click.echo(line, err=True)
        )
    finally:
        progress.stop()
    last = record["evals"][-1]
    click.echo(
        f"{unit.env} at step {record['steps']}: return {last['return']:.0f} "
        f"(D4RL {last['d4rl_score']:.1f}); landed in {results / unit.env}"
    )
