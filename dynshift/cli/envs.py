"""`dynshift envs` and `dynshift make-env`: the preset catalogue and shifted models on disk."""

from __future__ import annotations

import difflib
import json
from pathlib import Path
from typing import Any

import click

from dynshift.cli.options import config_from, config_options
from dynshift.core.errors import DynshiftError
from dynshift.envs.catalogue import Entry
from dynshift.envs.variants import Variant, VariantConfig


@click.command()
@click.option("--json", "as_json", is_flag=True, help="Machine-readable catalogue.")
@click.option("--markdown", is_flag=True, help="The catalogue page of the docs.")
@click.option("--env", "env_filter", default=None, help="Only presets of this env.")
def envs(as_json: bool, markdown: bool, env_filter: str | None) -> None:
    """The shift presets: id, env, family and what changes (element, attribute, old -> new)."""
    from dynshift.envs.base import get_base_env
    from dynshift.envs.catalogue import catalogue
    from dynshift.envs.catalogue import markdown as render_markdown

    entries: list[Entry] = catalogue()
    if env_filter:
        base = get_base_env(env_filter)
        entries = [e for e in entries if e.preset.env == base.name]
    if as_json:
        click.echo(json.dumps([e.to_dict() for e in entries], indent=2))
    elif markdown:
        click.echo(render_markdown(entries))
    else:
        _print_table(entries)


def _print_table(entries: list[Entry]) -> None:
    from rich.console import Console
    from rich.table import Table

    from dynshift.envs.kinds import KINDS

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
    console.print("shift kinds for --shift: " + ", ".join(KINDS.names()))


@click.command("make-env")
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
@config_options(VariantConfig)
@click.option("--force", is_flag=True, help="Replace an existing output folder.")
def make_env(
    env: str | None,
    preset: str | None,
    shift_text: str | None,
    base_xml: Path | None,
    out: Path | None,
    all_presets: bool,
    force: bool,
    **params: Any,
) -> None:
    """Write a shifted model (model.xml + shift.json), show the diff and prove the effect."""
    from dynshift.envs import variants
    from dynshift.envs.base import get_base_env
    from dynshift.envs.presets import resolve_preset
    from dynshift.envs.spec import ShiftSpec

    config = config_from(VariantConfig, params)
    if all_presets:
        if env or preset or shift_text or base_xml:
            raise DynshiftError("--all takes only --out (and --n-states/--seed)")
        target = out or Path("xml_variants")
        variants.check_writable(target, force, all_presets=True)
        built = variants.build_all(config)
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
    variant = variants.build_variant(base, spec, preset=chosen, base_xml=base_xml, config=config)
    variants.write_variant(variant, target, force=True)
    _report(variant, base_xml or base.xml_path, target)


def _report(variant: Variant, base_path: Path, out: Path) -> None:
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
