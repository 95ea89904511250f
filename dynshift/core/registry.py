"""Name -> implementation tables: one place where each kind of pluggable part is listed.

Shift kinds, dataset qualities, scorers and training methods each live in one `Registry`. The
CLI's choices, `dynshift envs`, the docs tables and error messages read their names from it, so
adding an entry is one `register` call beside the implementation, never an edit of if-chains.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Generic, TypeVar

from dynshift.core.errors import DynshiftError, choices

T = TypeVar("T")


class Registry(Generic[T]):
    """An ordered table of named entries of one kind (insertion order is the display order).

    Attributes:
        what: What an entry is, for error messages ("scorer", "shift kind").
    """

    def __init__(self, what: str) -> None:
        self.what = what
        self._entries: dict[str, T] = {}

    def add(self, name: str, entry: T) -> T:
        """Registers `entry` under `name`; a taken name is an error, never a silent override."""
        if name in self._entries:
            raise DynshiftError(f"{self.what} {name!r} is already registered")
        self._entries[name] = entry
        return entry

    def remove(self, name: str) -> None:
        """Unregisters `name` (for tests that register a temporary entry)."""
        self._entries.pop(name, None)

    def get(self, name: str) -> T:
        """The entry called `name`, or an error listing the valid names."""
        try:
            return self._entries[name]
        except KeyError:
            raise DynshiftError(
                f"unknown {self.what} {name!r}; valid: {choices(self._entries)}"
            ) from None

    def names(self) -> tuple[str, ...]:
        return tuple(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def items(self) -> list[tuple[str, T]]:
        return list(self._entries.items())

    def __len__(self) -> int:
        return len(self._entries)
