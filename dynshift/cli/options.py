"""Click options made from configuration dataclasses: one home for every default and help text.

A command's options are its config's fields: the type and default come from the field, the help
text from the class docstring's ``Attributes:`` entry, the choices from a registry named in the
field's metadata (read when the command runs, so entries registered later are valid too). A
config's `__post_init__` validates, so the CLI and the library reject the same inputs.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import click

from dynshift.core.ranges import COUNT, Range

F = TypeVar("F", bound=Callable[..., Any])
C = TypeVar("C")


class NamesChoice(click.Choice):
    """A choice whose valid names are read from a live collection (a registry) when used."""

    def __init__(self, names: Iterable[str]) -> None:
        self._names = names
        super().__init__([], case_sensitive=True)

    @property
    def choices(self) -> tuple[str, ...]:
        return tuple(self._names)

    @choices.setter
    def choices(self, value: Any) -> None:  # click sets it in __init__; the registry decides
        pass


def field_docs(cls: type) -> dict[str, str]:
    """Field name -> its description in the class docstring's ``Attributes:`` section."""
    doc = inspect.cleandoc(cls.__doc__ or "")
    section = doc.split("Attributes:", 1)[1] if "Attributes:" in doc else ""
    docs: dict[str, str] = {}
    current = None
    for line in section.splitlines():
        match = re.match(r"^    (\w+): (.*)$", line)
        if match:
            current = match.group(1)
            docs[current] = match.group(2).strip()
        elif current and line.startswith("        "):
            docs[current] += " " + line.strip()
        elif line.strip() and not line.startswith(" "):
            break  # the next section
    return {k: v.replace("``", "").replace("`", "") for k, v in docs.items()}


def _base_type(hint: Any) -> Any:
    """The type without None (``Path | None`` -> ``Path``)."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        return next(a for a in typing.get_args(hint) if a is not type(None))
    return hint


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def config_options(
    cls: type,
    only: Iterable[str] | None = None,
    exclude: Iterable[str] = (),
    required: Iterable[str] = (),
    flags: Mapping[str, str] | None = None,
) -> Callable[[F], F]:
    """Adds one click option per field of the dataclass `cls`, in field order.

    Args:
        cls: A configuration dataclass.
        only: Fields to turn into options (default: every field not excluded).
        exclude: Fields set otherwise (nested configs, key=value settings).
        required: Fields that must be given although they have a default.
        flags: Field -> option name where it is not ``--field-name``.
    """
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    chosen = [
        f
        for f in dataclasses.fields(cls)
        if (only is None or f.name in only) and f.name not in set(exclude)
    ]
    decorators = [
        _option(f, hints[f.name], docs.get(f.name, ""), f.name in set(required), flags or {})
        for f in chosen
    ]

    def decorate(command: F) -> F:
        for decorator in reversed(decorators):  # click lists options in decoration order
            command = decorator(command)
        return command

    return decorate


def int_type(valid: Range) -> click.IntRange:
    """An integer option checked by click against `valid` (a count unless the field's metadata
    says otherwise), so an out-of-range value is one line before any work or import."""
    low = None if valid.low is None else int(valid.low) + int(valid.low_open)
    high = None if valid.high is None else int(valid.high) - int(valid.high_open)
    return click.IntRange(low, high)


def _option(
    f: dataclasses.Field[Any], hint: Any, doc: str, required: bool, flags: Mapping[str, str]
) -> Callable[[F], F]:
    base = _base_type(hint)
    default = _default(f)
    name = flags.get(f.name, "--" + f.name.replace("_", "-"))
    kwargs: dict[str, Any] = {"help": doc}
    if base is bool:
        kwargs["is_flag"] = True
        kwargs["default"] = bool(default) if default is not dataclasses.MISSING else False
        return click.option(name, f.name, **kwargs)
    if "choices" in f.metadata:
        kwargs["type"] = NamesChoice(f.metadata["choices"])
    elif base is Path:
        kwargs["type"] = click.Path(path_type=Path)
    elif base is int:
        kwargs["type"] = int_type(f.metadata.get("range", COUNT))
    elif base in (float, str):
        kwargs["type"] = base
    if default is dataclasses.MISSING or required:
        kwargs["required"] = True
    else:
        kwargs["default"] = default
        kwargs["show_default"] = _shown(default)
    return click.option(name, f.name, **kwargs)


def settings_options(flag: str, file_flag: str, what: str, example: str) -> Callable[[F], F]:
    """A repeatable ``flag key=value`` option and ``file_flag FILE`` (a JSON object of them).

    The command receives them as `settings` (a tuple of strings) and `settings_file` (a path or
    None); `dynshift.core.overrides.read_settings` merges them, the flag winning.
    """

    def decorate(command: F) -> F:
        command = click.option(
            file_flag,
            "settings_file",
            type=click.Path(exists=True, dir_okay=False, path_type=Path),
            help=f"JSON file of {what} settings ({flag} wins).",
        )(command)
        return click.option(
            flag,
            "settings",
            multiple=True,
            help=f"{what} setting key=value, e.g. {example} (repeatable).",
        )(command)

    return decorate


def _shown(default: Any) -> bool | str:
    """How --help shows a default: floats short, nothing for None or an empty string."""
    if default is None or default == "":
        return False
    if isinstance(default, float) and len(repr(default)) > 8:
        return f"about {default:.4g}"
    return True


def config_from(cls: type[C], params: Mapping[str, Any], **extra: Any) -> C:
    """An instance of `cls` from the command's parameters of the same names, plus `extra`."""
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    values = {k: v for k, v in params.items() if k in names}
    return cls(**values, **extra)


def given(param: str) -> bool:
    """Whether the user typed the option, rather than click filling in its default."""
    source = click.get_current_context().get_parameter_source(param)
    return source is click.core.ParameterSource.COMMANDLINE
