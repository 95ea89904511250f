"""The `dynshift` command line: a thin layer over the library.

Every command calls one library function; this module only parses options, prints and maps
`DynshiftError` to a one-line message with exit code 2.
"""

from __future__ import annotations

import difflib
import json
import sys
from pathlib import Path
from typing import Any

import click

from dynshift.errors import DynshiftError


class _Group(click.Group):
    """Turns bad input into ``error: <one line>`` and exit code 2, never a traceback."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except DynshiftError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(2)


def _quiet_settotalmass_warning() -> None:
    """Drops MuJoCo 4's deprecation warning for settotalmass, passing every other warning on.

    Gymnasium's stock HalfCheetah XML uses the attribute, so every load of the target env
    prints it; the models dynshift writes have it baked into densities and never trigger it.
    """
    import mujoco

    def warn(message: str) -> None:
        if "settotalmass" not in message:
            click.echo(f"MuJoCo warning: {message}", err=True)

    mujoco.set_mju_user_warning(warn)


@click.group(cls=_Group)
@click.version_option(package_name="dynshift")
def main() -> None:
    """Cross-domain offline RL data: shifted MuJoCo envs, datasets, IGDF filtering."""
    _quiet_settotalmass_warning()


@main.command()
@click.option("--json", "as_json", is_flag=True, help="Machine-readable catalogue.")
@click.option("--markdown", is_flag=True, help="The catalogue page of the docs.")
@click.option("--env", "env_filter", default=None, help="Only presets of this env.")
def envs(as_json: bool, markdown: bool, env_filter: str | None) -> None:
    """The shift presets: id, env, family and what changes (element, attribute, old -> new)."""
    from dynshift.catalogue import catalogue
    from dynshift.catalogue import markdown as render_markdown
    from dynshift.envs import get_base_env

    entries = catalogue()
    if env_filter:
        base = get_base_env(env_filter)
        entries = [e for e in entries if e.preset.env == base.name]
    if as_json:
        click.echo(json.dumps([e.to_dict() for e in entries], indent=2))
    elif markdown:
        click.echo(render_markdown(entries))
    else:
        _print_table(entries)


def _print_table(entries: list) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="dynshift presets (target = stock v5 env)")
    for column in ("preset", "Gymnasium id", "env", "family", "what changes"):
        table.add_column(column, overflow="fold")
    for e in entries:
        p = e.preset
        edits = [str(c) for c in e.changes] or [p.description]
        if len(edits) > 4:
            edits = [*edits[:3], f"... and {len(edits) - 3} more ({p.description})"]
        table.add_row(
            p.name, p.gym_id, p.env, p.family + (" *" if p.paper else ""), "\n".join(edits)
        )
    console = Console(width=max(Console().width, 140))
    console.print(table)
    console.print("* the IGDF paper's exact shift")


@main.command("make-env")
@click.argument("env", required=False)
@click.option("--preset", help="A preset name, full (hopper-morph) or relative to ENV (morph).")
@click.option("--shift", "shift_text", help="A shift spec, e.g. 'mass:foot=0.5x;gravity=0.5x'.")
@click.option(
    "--base-xml",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Your own MuJoCo model to patch instead of the stock one.",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    help="Output folder (default: ./<preset> or ./<env>-custom).",
)
@click.option("--all", "all_presets", is_flag=True, help="Write every preset into --out.")
@click.option("--allow-noop", is_flag=True, help="Write a shift even if it changes nothing.")
@click.option("--n-states", default=500, show_default=True, help="States for the verification.")
@click.option("--seed", default=0, show_default=True, help="Seed of the verification states.")
@click.option("--force", is_flag=True, help="Replace an existing output folder.")
def make_env(
    env: str | None,
    preset: str | None,
    shift_text: str | None,
    base_xml: Path | None,
    out: Path | None,
    all_presets: bool,
    allow_noop: bool,
    n_states: int,
    seed: int,
    force: bool,
) -> None:
    """Write a shifted model (model.xml + shift.json), show the diff and prove the effect."""
    from dynshift import variants
    from dynshift.envs import get_base_env
    from dynshift.presets import resolve_preset
    from dynshift.shifts import ShiftSpec

    if n_states < 2:
        raise DynshiftError(f"--n-states must be >= 2, got {n_states}")
    if all_presets:
        if env or preset or shift_text or base_xml:
            raise DynshiftError("--all takes only --out (and --n-states/--seed)")
        target = out or Path("xml_variants")
        variants.check_writable(target, force, all_presets=True)
        built = variants.build_all(n_states=n_states, seed=seed)
        variants.write_all(built, target)
        for v in built:
            click.echo(f"{v.name:32s} {v.verification.mean_diff:9.4g} std  {v.spec}")
        click.echo(f"wrote {len(built)} variants to {target}")
        return
    if not env:
        raise DynshiftError("give ENV (halfcheetah, hopper, walker2d), or --all")
    if bool(preset) == bool(shift_text):
        raise DynshiftError("give exactly one of --preset NAME or --shift SPEC")
    base = get_base_env(env)
    chosen = resolve_preset(base.name, preset) if preset else None
    spec = chosen.shift if chosen else ShiftSpec.parse(shift_text or "")
    if not spec:
        raise DynshiftError("the shift is empty; give at least one operation")
    target = out or Path(chosen.name if chosen else f"{base.name}-custom")
    variants.check_writable(target, force)
    variant = variants.build_variant(
        base,
        spec,
        preset=chosen,
        base_xml=base_xml,
        n_states=n_states,
        seed=seed,
        allow_noop=allow_noop,
    )
    variants.write_variant(variant, target, force=True)
    _report(variant, base_xml or base.xml_path, target)


def _report(variant: Any, base_path: Path, out: Path) -> None:
    old = Path(base_path).read_text().splitlines(keepends=True)
    new = variant.xml.text.splitlines(keepends=True)
    click.echo(f"shift: {variant.spec}")
    click.echo("".join(difflib.unified_diff(old, new, str(base_path.name), "model.xml", n=0)))
    if variant.compiled:
        click.echo("compiled model:")
        for line in variant.compiled:
            click.echo(f"  {line}")
    if variant.spec.action_noise:
        click.echo(
            "executed action: "
            + ", ".join(
                f"dim {op.target} + U(-{op.values[0]:g}, {op.values[0]:g})"
                for op in variant.spec.action_noise
            )
        )
    click.echo("verification: " + variant.verification.summary())
    click.echo(f"wrote {out / 'model.xml'} and {out / 'shift.json'}")


# --- datasets -----------------------------------------------------------------------------


@main.command("import")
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

    from dynshift import datasets
    from dynshift.envs import make_env, resolve

    datasets.check_new_dataset(dataset_id, force)
    base, _ = resolve(env, shift_text)
    dataset, dropped = datasets.import_dataset(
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


@main.command("export")
@click.argument("dataset_id")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
def export(dataset_id: str, file: Path) -> None:
    """Export a dataset to D4RL-layout HDF5 (with next_observations)."""
    from dynshift import datasets

    data = datasets.read_transitions(datasets.load(dataset_id))
    datasets.export_d4rl(data, file)
    click.echo(f"wrote {file}: {len(data)} transitions")


@main.command()
@click.argument("dataset_id")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def info(dataset_id: str, as_json: bool) -> None:
    """Size, episodes, return statistics (raw and normalised), shift and provenance."""
    from dynshift import datasets

    result = datasets.summary(dataset_id)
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
    if "normalised_return" in result:
        n = result["normalised_return"]
        click.echo(
            f"  normalised {n['mean']:.2f} +- {n['std']:.2f} (refs "
            f"{result['ref_min_score']:.6g} / {result['ref_max_score']:.6g})"
        )
    click.echo("  provenance: " + json.dumps(result["provenance"], sort_keys=True))


@main.command()
@click.argument("dataset_id")
@click.option(
    "--fraction", type=float, help="Keep this fraction of the transitions, from the start."
)
@click.option("--transitions", type=int, help="Keep this many transitions from the start.")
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
    from dynshift import datasets

    dataset = datasets.subset_dataset(
        dataset_id,
        new_id,
        transitions=transitions,
        fraction=fraction,
        head_tail=head_tail,
        force=force,
    )
    click.echo(f"wrote {new_id}: {dataset.total_steps} transitions of {dataset_id}")


# --- collection ---------------------------------------------------------------------------


def _key_values(items: tuple[str, ...], option: str) -> dict[str, str]:
    values = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise DynshiftError(f"{option} expects key=value, got {item!r}")
        values[key.strip()] = value.strip()
    return values


def _sac_config(steps: int | None, overrides: tuple[str, ...], config_file: Path | None) -> Any:
    from dynshift.collect import SACConfig

    values: dict[str, str] = {}
    if config_file is not None:
        try:
            values.update({k: str(v) for k, v in json.loads(config_file.read_text()).items()})
        except (OSError, json.JSONDecodeError, AttributeError) as exc:
            raise DynshiftError(f"cannot read SAC config {config_file}: {exc}") from None
    values.update(_key_values(overrides, "--sac"))
    if steps is not None:
        values["total_steps"] = str(steps)
    return SACConfig().with_overrides(values)


class _Progress:
    """A rich progress bar: steps, steps/s, the last evaluation and the ETA."""

    def __init__(
        self, label: str = "SAC", rate_unit: str = "steps/s", score_name: str = "eval"
    ) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeRemainingColumn,
        )

        self.bar = Progress(
            TextColumn(label),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn(f"{{task.fields[rate]}} {rate_unit}  {score_name} {{task.fields[eval]}}"),
            TimeRemainingColumn(),
            transient=False,
        )
        self.task = None
        self.last = 0
        self.start: tuple[float, int] | None = None

    def __call__(self, steps: int, total: int, last_eval: float | None) -> None:
        import time

        now = time.perf_counter()
        if self.task is not None and steps < self.last:  # a new run: a new bar below
            self.task = None
        self.last = steps
        if self.task is None:
            self.bar.start()
            self.task = self.bar.add_task("sac", total=total, completed=steps, rate="-", eval="-")
            self.start = (now, steps)
        t0, s0 = self.start
        rate = f"{(steps - s0) / (now - t0):.0f}" if now > t0 and steps > s0 else "-"
        shown = "-" if last_eval is None else f"{last_eval:.1f}"
        self.bar.update(self.task, completed=steps, rate=rate, eval=shown)

    def stop(self) -> None:
        if self.task is not None:
            self.bar.stop()


@main.command()
@click.option("--env", "env", required=True, help="Preset (hopper-mass), stock env (hopper).")
@click.option("--shift", "shift_text", default=None, help="Shift spec with a stock env.")
@click.option(
    "--quality",
    required=True,
    type=click.Choice(["random", "medium", "medium-replay", "expert", "medium-expert", "replay"]),
)
@click.option("--dataset-id", required=True, help="Minari id, namespace/name-vN.")
@click.option("--sac-steps", type=int, default=None, help="SAC budget (default 1e6).")
@click.option(
    "--size",
    type=int,
    default=1_000_000,
    show_default=True,
    help="Transitions for random/medium/expert (medium-expert: half each).",
)
@click.option(
    "--medium-fraction",
    type=float,
    default=1 / 3,
    show_default=True,
    help="Medium = first checkpoint reaching this fraction of the expert return.",
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--workdir",
    type=click.Path(file_okay=False, path_type=Path),
    default="workdir",
    show_default=True,
    help="Where SAC runs (checkpoints, buffers, logs) live.",
)
@click.option(
    "--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True
)
@click.option("--sac", "sac_overrides", multiple=True, help="SAC setting key=value (repeatable).")
@click.option(
    "--sac-config",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="JSON file of SAC settings.",
)
@click.option("--force", is_flag=True, help="Replace an existing dataset.")
def collect(
    env: str,
    shift_text: str | None,
    quality: str,
    dataset_id: str,
    sac_steps: int | None,
    size: int,
    medium_fraction: float,
    seed: int,
    workdir: Path,
    device: str,
    sac_overrides: tuple[str, ...],
    sac_config: Path | None,
    force: bool,
) -> None:
    """Train SAC (once per env and seed) and record a dataset of the given quality."""
    from dynshift import collect as collect_lib
    from dynshift import datasets

    config = collect_lib.CollectConfig(
        env=env,
        shift=shift_text or "",
        quality=quality,
        size=size,
        medium_fraction=medium_fraction,
        seed=seed,
        device=device,
        sac=_sac_config(sac_steps, sac_overrides, sac_config),
    )
    datasets.check_new_dataset(dataset_id, force)
    progress = _Progress()
    try:
        dataset = collect_lib.collect(config, dataset_id, workdir, force=force, progress=progress)
    finally:
        progress.stop()
    click.echo(
        f"wrote {dataset_id}: {dataset.total_steps} transitions, "
        f"{dataset.total_episodes} episodes (SAC run in {workdir})"
    )


# --- filtering ----------------------------------------------------------------------------


@main.command("filter")
@click.option("--source", "source_id", required=True, help="Source dataset id.")
@click.option("--target", "target_id", required=True, help="Target dataset id.")
@click.option(
    "--xi",
    type=float,
    default=0.25,
    show_default=True,
    help="Fraction of source transitions to keep, in (0, 1].",
)
@click.option("--output", "output_id", required=True, help="Id of the curated dataset.")
@click.option(
    "--scorer",
    type=click.Choice(["igdf", "igdf-binary", "dara", "random"]),
    default="igdf",
    show_default=True,
)
@click.option(
    "--mode", type=click.Choice(["segments", "annotate"]), default="segments", show_default=True
)
@click.option("--save-model", type=click.Path(path_type=Path), help="Save the trained scorer.")
@click.option(
    "--load-model",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Use a saved scorer instead of training one.",
)
@click.option(
    "--report",
    "report_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="Write plots and a markdown summary here.",
)
@click.option(
    "--set",
    "settings",
    multiple=True,
    help="Scorer setting key=value, e.g. updates=2000 (repeatable).",
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--force", is_flag=True, help="Replace an existing output (dataset or model).")
def filter_(
    source_id: str,
    target_id: str,
    xi: float,
    output_id: str,
    scorer: str,
    mode: str,
    save_model: Path | None,
    load_model: Path | None,
    report_dir: Path | None,
    settings: tuple[str, ...],
    seed: int,
    force: bool,
) -> None:
    """Score source transitions against the target dynamics and keep the top xi."""
    from dynshift.filter import filter_datasets
    from dynshift.report import write_report

    if report_dir is not None and report_dir.exists() and not force:
        raise DynshiftError(f"{report_dir} exists; pass --force to replace it")
    outcome = filter_datasets(
        source_id,
        target_id,
        xi,
        output_id,
        scorer=scorer,
        mode=mode,
        save_model=save_model,
        load_model=load_model,
        seed=seed,
        force=force,
        overrides=_key_values(settings, "--set"),
    )
    _print_filter(outcome)
    if report_dir is not None:
        write_report(outcome, report_dir)
        click.echo(f"report: {report_dir / 'summary.md'}")


def _print_filter(outcome: Any) -> None:
    m = outcome.metadata
    click.echo(
        f"{m['scorer']['scorer']}: kept {m['kept']} of {m['source_transitions']} source "
        f"transitions (xi={m['xi']:g}, score >= {m['threshold']:.6g}), "
        f"separation AUC {m['separation_auc']:.3f}"
        + (f", I_NCE {m['fit']['I_NCE']:.4f}" if "I_NCE" in m["fit"] else "")
    )
    click.echo(
        f"wrote {outcome.dataset.spec.dataset_id}: {outcome.dataset.total_steps} "
        f"transitions in {outcome.dataset.total_episodes} episodes"
    )


@main.command()
@click.option(
    "--workdir",
    type=click.Path(file_okay=False, path_type=Path),
    default="dynshift-demo",
    show_default=True,
)
@click.option(
    "--sac-steps",
    type=int,
    default=8000,
    show_default=True,
    help="SAC steps of each of the two runs.",
)
@click.option(
    "--filter-updates",
    type=int,
    default=7000,
    show_default=True,
    help="Adam updates of the IGDF encoders.",
)
@click.option("--seed", type=int, default=0, show_default=True)
def demo(workdir: Path, sac_steps: int, filter_updates: int, seed: int) -> None:
    """The whole workflow on a small default: shifted env, datasets, IGDF filter, report."""
    from minari.storage import get_dataset_path

    from dynshift.demo import CURATED_ID, SOURCE_ID, TARGET_ID, DemoConfig, run_demo

    if sac_steps < 400:
        raise DynshiftError(f"--sac-steps must be >= 400, got {sac_steps}")
    config = DemoConfig(
        workdir=workdir, sac_steps=sac_steps, filter_updates=filter_updates, seed=seed
    )
    progress = _Progress()
    try:
        outcome = run_demo(config, click.echo, progress=progress)
    finally:
        progress.stop()
    _print_filter(outcome)
    root = get_dataset_path()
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


# --- offline RL ---------------------------------------------------------------------------


@main.command()
@click.option("--target", "target_id", required=True, help="Target dataset id.")
@click.option("--source", "source_id", default=None, help="Source dataset id.")
@click.option(
    "--method",
    required=True,
    type=click.Choice(["target-only", "mix", "igdf", "igdf-static", "dara"]),
)
@click.option(
    "--scorer-model",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Scorer saved by `dynshift filter --save-model` (igdf, dara).",
)
@click.option("--xi", type=float, default=0.25, show_default=True)
@click.option("--alpha", type=float, default=1.0, show_default=True)
@click.option("--eta", type=float, default=0.1, show_default=True, help="DARA's coefficient.")
@click.option("--steps", type=int, required=True, help="Gradient steps.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--eval-every", type=int, default=5000, show_default=True)
@click.option("--eval-episodes", type=int, default=10, show_default=True)
@click.option("--iql", "iql_settings", multiple=True, help="IQL setting key=value (repeatable).")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option("--force", is_flag=True, help="Replace an existing run folder.")
def train(
    target_id: str,
    source_id: str | None,
    method: str,
    scorer_model: Path | None,
    xi: float,
    alpha: float,
    eta: float,
    steps: int,
    seed: int,
    eval_every: int,
    eval_episodes: int,
    iql_settings: tuple[str, ...],
    out: Path,
    force: bool,
) -> None:
    """IQL on target (+ source) data, scored in the target dataset's eval env."""
    from dynshift.offline.iql import IQLConfig
    from dynshift.offline.train import TrainConfig
    from dynshift.offline.train import train as run_training
    from dynshift.settings import with_settings

    if steps < 1:
        raise DynshiftError(f"--steps must be >= 1, got {steps}")
    iql = with_settings(
        IQLConfig(steps=steps, seed=seed),
        _key_values(iql_settings, "--iql"),
        "IQL",
        fixed=("steps", "seed"),
    )
    config = TrainConfig(
        target=target_id,
        source=source_id,
        method=method,
        scorer_model=scorer_model,
        xi=xi,
        alpha=alpha,
        eta=eta,
        eval_every=eval_every,
        eval_episodes=eval_episodes,
        iql=iql,
    )
    if out.exists() and not force:
        raise DynshiftError(f"{out} exists; pass --force to replace it")
    progress = _Progress(label="IQL", score_name="score")
    try:
        record = run_training(config, out, force=force, progress=progress)
    finally:
        progress.stop()
    click.echo(
        f"{method}: normalised score {record['final_normalised_score']:.1f} in "
        f"{record['eval_env']} after {steps} steps "
        f"({record['steps_per_second']:.0f} steps/s); run in {out}"
    )


@main.command()
@click.argument(
    "run_dirs",
    nargs=-1,
    required=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
)
@click.option("--baseline", default=None, help="Method to report changes against, e.g. mix.")
def compare(run_dirs: tuple[Path, ...], baseline: str | None) -> None:
    """The paper-style table of runs: task x method, mean +- std over seeds (markdown)."""
    from dynshift.offline.train import compare as table

    click.echo(table(list(run_dirs), baseline), nl=False)


if __name__ == "__main__":
    main()
