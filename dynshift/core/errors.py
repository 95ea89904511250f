"""The one exception type that means "the user asked for something invalid"."""

from __future__ import annotations

from collections.abc import Iterable


class DynshiftError(ValueError):
    """Bad input: an unknown name, a malformed spec, an out-of-range value.

    The CLI turns it into a one-line message and exit code 2, so its message must name the
    problem and, where there is a finite set, the valid choices.
    """


def choices(names: Iterable[object]) -> str:
    """Formats a collection of valid names for an error message, sorted so messages are stable."""
    return ", ".join(sorted(str(n) for n in names))
