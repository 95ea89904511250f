"""`key=value` settings of configuration dataclasses, from the CLI or a JSON config file.

Every command that takes settings (`--sac`, `--set`, `--iql` and their `--*-config` files) goes
through `read_settings`, so a file and the command line mean the same thing everywhere and a
bad key or value is one error naming the valid fields.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection, Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from dynshift.core.documents import load_json
from dynshift.core.errors import DynshiftError, choices

T = TypeVar("T")


def _convert(current: Any, text: str) -> Any:
    if isinstance(current, bool):
        if text.lower() not in ("true", "false", "1", "0"):
            raise ValueError(text)
        return text.lower() in ("true", "1")
    if isinstance(current, tuple):
        return tuple(int(v) for v in str(text).strip("()[] ").split(","))
    return type(current)(text)


def with_settings(
    config: T, settings: Mapping[str, str], what: str, fixed: Collection[str] = ()
) -> T:
    """A copy of `config` with string settings applied (from the CLI or a config file).

    Args:
        config: A dataclass instance.
        settings: Field name -> value as text; tuples are comma lists ("256,256").
        what: What the settings are of, for error messages ("SAC", "scorer").
        fixed: Fields that may not be overridden this way (set by other options).
    """
    names = [f.name for f in dataclasses.fields(config) if f.name not in fixed]  # type: ignore[arg-type]
    values = {}
    for key, text in settings.items():
        if key not in names:
            raise DynshiftError(f"unknown {what} setting {key!r}; valid: {choices(names)}")
        try:
            values[key] = _convert(getattr(config, key), text)
        except ValueError:
            raise DynshiftError(f"{what} setting {key}: {text!r} is not a valid value") from None
    return dataclasses.replace(config, **values)  # type: ignore[type-var]


def key_values(items: Iterable[str], option: str) -> dict[str, str]:
    """Parses repeated ``key=value`` option values; `option` names the flag in errors."""
    values = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise DynshiftError(f"{option} expects key=value, got {item!r}")
        values[key.strip()] = value.strip()
    return values


MAX_CONFIG_BYTES = 2**20


def read_settings(
    items: Iterable[str], option: str, config_file: Path | None = None
) -> dict[str, str]:
    """Settings from a JSON object file (if given), then ``key=value`` items on top.

    Values are kept as text so that a file and the command line are converted by the same
    `with_settings`, field by field.
    """
    values: dict[str, str] = {}
    if config_file is not None:
        data = load_json(Path(config_file), "config file", MAX_CONFIG_BYTES)
        if not isinstance(data, dict):
            raise DynshiftError(f"config file {config_file} must hold a JSON object")
        values.update({k: _text(v) for k, v in data.items()})
    values.update(key_values(items, option))
    return values


def _text(value: Any) -> str:
    if isinstance(value, list | tuple):
        return ",".join(str(v) for v in value)
    return str(value)
