"""`dynshift filter` and `dynshift demo`: curation and the whole workflow on a small default."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from dynshift.cli.options import config_from, config_options, settings_options
from dynshift.cli.progress import ProgressBar
from dynshift.core.files import check_replaceable, check_writable_dir
from dynshift.core.overrides import read_settings
from dynshift.demo import DemoConfig
from dynshift.filtering.filter import FilterConfig, FilterOutcome


@click.command("filter")
@config_options(FilterConfig, exclude=("settings",))
@click.option(
    "--report",
    "report_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="Write plots and a markdown summary here.",
)
@settings_options("--set", "--scorer-config", "Scorer", "updates=2000")
@click.option("--force", is_flag=True, help="Replace an existing output (dataset or model).")
def filter_(
    report_dir: Path | None,
    settings: tuple[str, ...],
    settings_file: Path | None,
    force: bool,
    **params: Any,
) -> None:
    """Score source transitions against the target dynamics and keep the top xi."""
    from dynshift.filtering.filter import filter_datasets
    from dynshift.filtering.report import write_report

    config = config_from(
        FilterConfig, params, settings=read_settings(settings, "--set", settings_file)
    )
    if report_dir is not None:
        check_replaceable(report_dir, force)
        check_writable_dir(report_dir)
    outcome = filter_datasets(config, force=force)
    _print_filter(outcome)
    if report_dir is not None:
        write_report(outcome, report_dir)
        click.echo(f"report: {report_dir / 'summary.md'}")


def _print_filter(outcome: FilterOutcome) -> None:
    from dynshift.filtering.report import notes

    m = outcome.metadata
    click.echo(
        f"{m['scorer']['scorer']}: kept {m['kept']} of {m['source_transitions']} source "
        f"transitions (xi={m['xi']:g}, score >= {m['threshold']:.6g}), "
        f"separation AUC {m['separation_auc']:.3f}"
        + (f", I_NCE {m['fit']['I_NCE']:.4f}" if "I_NCE" in m["fit"] else "")
    )
    for note in notes(m):
        click.echo(note.removeprefix("- ").replace("**", ""))
    click.echo(
        f"wrote {outcome.dataset.spec.dataset_id}: {outcome.dataset.total_steps} "
        f"transitions in {outcome.dataset.total_episodes} episodes"
    )


@click.command()
@config_options(DemoConfig)
def demo(**params: Any) -> None:
    """The whole workflow on a small default: shifted env, datasets, IGDF filter, report."""
    from minari.storage import get_dataset_path

    from dynshift.demo import CURATED_ID, SOURCE_ID, TARGET_ID, run_demo

    config = config_from(DemoConfig, params)
    progress = ProgressBar()
    try:
        outcome = run_demo(config, click.echo, progress=progress)
    finally:
        progress.stop()
    _print_filter(outcome)
    root = get_dataset_path()
    workdir = Path(config.workdir)
    click.echo("where everything is:")
    click.echo(f"  shifted model   {workdir / 'hopper-morph'} (model.xml, shift.json)")
    click.echo(f"  SAC runs        {workdir / 'sac'}")
    for label, dataset_id in (
        ("target", TARGET_ID),
        ("source", SOURCE_ID),
        ("curated", CURATED_ID),
    ):
        click.echo(f"  {label:15s} {dataset_id} ({root / dataset_id})")
    click.echo(f"  scorer          {workdir / 'scorer'}")
    click.echo(f"  report          {workdir / 'report' / 'summary.md'}")
    for line in demo_summary(outcome.metadata, workdir):
        click.echo(line)


def demo_summary(metadata: dict[str, Any], workdir: Path) -> list[str]:
    """The demo's last lines: what the user now has, how good it is against the ground truth
    (beside what a random subset and the labels themselves would keep) and what to run next."""
    from dynshift.demo import CURATED_ID, SOURCE_ID, TARGET_ID

    labels = metadata.get("labels") or {}
    lines = [f"you now have {CURATED_ID}: {metadata['kept']} source transitions kept"]
    if "precision" in labels:
        lines.append(
            f"  precision against the true gap labels {labels['precision']:.3f} "
            f"(a random subset {labels['random_precision']:.3f}, the oracle 1.000); "
            f"kept/source mean gap {labels['kept_over_source_gap']:.2f}"
        )
    lines.append(f"  see {workdir / 'report' / 'summary.md'} (score against true gap plotted)")
    lines.append(
        f"next: dynshift train --target {TARGET_ID} --source {SOURCE_ID} --method balanced "
        f"--method igdf --method oracle --steps 20000 --out {workdir / 'runs'}"
    )
    return lines
