"""A recipe's values checked before any step runs, as each step's command will check them.

`load_recipe` checks a recipe's shape (steps, options, outputs); this module checks what the
steps will be given, so that `pipeline run --dry-run` refuses what the run would refuse hours
later: every option's value through its click type (ranges, choices, numbers), dataset ids by
Minari's rules, each output folder a step's --force replaces (a foreign one never is), the
settings files and key=value settings of SAC and IQL through their configs, and the recipe's
workdir. Values that name another step's output (``@ID``) are checked when that step's own
output is, and an input path of a step that needs other steps may not exist yet (they may
make it). What only a command's body can judge (a dataset's contents, a pair of options that
exclude each other) is still checked when the step starts, before its work.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from dynshift.core.errors import DynshiftError
from dynshift.core.files import check_path_fits, check_replaceable, clipped, read_marker
from dynshift.core.overrides import read_settings, with_settings
from dynshift.recipes.recipe import OUTPUTS, Recipe, Step, option_names

DATASET_OPTIONS = ("dataset-id", "output", "target", "source")
SETTINGS = {  # command -> (key=value option, settings file option, what they configure)
    "collect": ("sac", "sac-config", "sac"),
    "train": ("iql", "iql-config", "iql"),
}


def check_workdir(raw: Any, where: str) -> Path | None:
    """The recipe's workdir as an absolute folder path (None when it gives none), or a
    one-line error: it must name a folder of its own ('/', '.' and '..' name none) that is not
    a file."""
    if raw is None:
        return None
    if not isinstance(raw, str) or not raw.strip():
        raise DynshiftError(f"{where}: workdir must be a folder path, got {raw!r}")
    path = Path(raw).absolute()
    if path.name in ("", ".", ".."):
        raise DynshiftError(
            f"{where}: workdir {raw!r} names no folder of its own; give e.g. workdir/NAME"
        )
    if path.exists() and not path.is_dir():
        raise DynshiftError(f"{where}: workdir {raw!r} is not a folder")
    check_path_fits(path, f"{where}: workdir {clipped(raw)}", "/.pipeline")
    return path


def check_values(recipe: Recipe) -> None:
    """Every step's option values, outputs and settings (the module doc says which)."""
    for step in recipe.steps:
        where = f"step {step.id}"
        options = option_names(step.run)
        for key, value in step.options.items():
            for item in value if isinstance(value, list) else [value]:
                if not (isinstance(item, str) and item.startswith("@")):
                    _check_value(recipe, step, key, options[key], item, where)
        _check_output(recipe, step, where)
        if step.run in SETTINGS:
            _check_settings(recipe, step, where)


def _check_value(
    recipe: Recipe, step: Step, key: str, option: click.Option, value: Any, where: str
) -> None:
    if option.is_flag:
        if not isinstance(value, bool):
            raise DynshiftError(f"{where}: option {key} is a flag: true or false, got {value!r}")
        return
    if isinstance(option.type, click.Path):
        path = Path(str(value))
        path = path if path.is_absolute() else recipe.workdir / path
        check_path_fits(path, f"{where}: option {key} {clipped(str(value))}")
        # a step that needs others may read what they make: its inputs need not exist yet
        if option.type.exists and not step.needs and not path.exists():
            raise DynshiftError(f"{where}: option {key}: {clipped(str(value))} does not exist")
        return
    try:
        option.type.convert(value, option, None)
    except click.BadParameter as exc:
        raise DynshiftError(f"{where}: option {key}: {exc.format_message()}") from None
    if key in DATASET_OPTIONS and isinstance(value, str):
        from dynshift.data.minari_io import validate_dataset_id

        try:
            validate_dataset_id(value)
        except DynshiftError as exc:
            raise DynshiftError(f"{where}: option {key}: {exc}") from None


REPLACED = ("make-env", "publish")  # their --force replaces the output folder itself


def _check_output(recipe: Recipe, step: Step, where: str) -> None:
    """An output folder the step's --force would replace is absent, empty or dynshift's own
    (train writes one folder per run inside its output, a leaderboard resumes into its own;
    both check their folders themselves)."""
    value = step.options.get(str(OUTPUTS[step.run][0]))
    if step.run in REPLACED and isinstance(value, str) and not value.startswith("@"):
        path = Path(value) if Path(value).is_absolute() else recipe.workdir / value
        if read_marker(path) is None:  # a marked one is the step's own: it checks its files
            try:
                check_replaceable(path, force=True)  # the runner passes --force
            except DynshiftError as exc:
                raise DynshiftError(f"{where}: {exc}") from None


def _check_settings(recipe: Recipe, step: Step, where: str) -> None:
    items_key, file_key, kind = SETTINGS[step.run]
    items = step.options.get(items_key) or []
    items = items if isinstance(items, list) else [items]
    file = step.options.get(file_key)
    if file is not None and str(file).startswith("@"):
        return
    path = None if file is None else Path(str(file))
    if path is not None and not path.is_absolute():
        path = recipe.workdir / path
    if path is not None and step.needs and not path.exists():
        path = None  # another step may write it: its settings are checked when the step runs
    try:
        settings = read_settings([str(i) for i in items], f"--{items_key}", path)
        if kind == "sac":
            from dynshift.data.sac import SACConfig

            SACConfig().with_overrides(settings)
        else:
            from dynshift.offline.iql import IQLConfig

            with_settings(IQLConfig(), settings, "IQL", fixed=("steps", "seed"))
    except DynshiftError as exc:
        raise DynshiftError(f"{where}: {exc}") from None
