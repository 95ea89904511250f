"""`key=value` overrides of configuration dataclasses, typed like the fields they replace."""

from __future__ import annotations

import dataclasses
from collections.abc import Collection, Mapping
from typing import Any, TypeVar

from dynshift.errors import DynshiftError, choices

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
    names = [f.name for f in dataclasses.fields(config) if f.name not in fixed]
    values = {}
    for key, text in settings.items():
        if key not in names:
            raise DynshiftError(f"unknown {what} setting {key!r}; valid: {choices(names)}")
        try:
            values[key] = _convert(getattr(config, key), text)
        except ValueError:
            raise DynshiftError(f"{what} setting {key}: {text!r} is not a valid value") from None
    return dataclasses.replace(config, **values)
