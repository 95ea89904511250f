"""Phase timing of a stage: one context manager instead of hand-written clocks."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator


class Phases:
    """Wall seconds per named phase, in the order the phases ran.

    Example:
        >>> phases = Phases()
        >>> with phases("read"):
        ...     pass
        >>> list(phases.seconds)
        ['read']
    """

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    @contextlib.contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - start
