"""How a curated dataset lays out the kept transitions, as a registry.

* ``segments`` (default): every maximal run of consecutive kept transitions becomes an episode.
  Its last step is a truncation unless the original step terminated, so Minari and loaders that
  read next states get ordinary transitions (d3rlpy through `d3rlpy_io`).
* ``annotate``: every source episode is kept whole, with ``keep`` and ``igdf_score`` per step.

Both carry the per-step score in the infos (``igdf_score``), which training uses for the TD
weighting.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dynshift.core.registry import Registry
from dynshift.core.transitions import Transitions
from dynshift.filtering.select import segments

SCORE_KEY, KEEP_KEY = "igdf_score", "keep"


@dataclass(frozen=True)
class Curated:
    """The transitions a layout writes and their per-step infos."""

    data: Transitions
    infos: dict[str, np.ndarray]
    description: str


@dataclass(frozen=True)
class Layout:
    """One layout of a curated dataset.

    Attributes:
        name: The `--mode` spelling.
        build: (source, scores, keep, xi) -> what to write.
    """

    name: str
    build: Callable[[Transitions, np.ndarray, np.ndarray, float], Curated]


LAYOUTS: Registry[Layout] = Registry("mode")


def _segments(source: Transitions, scores: np.ndarray, keep: np.ndarray, xi: float) -> Curated:
    data, index = segments(source, keep)
    infos = {SCORE_KEY: scores[index], KEEP_KEY: np.ones(len(index), dtype=bool)}
    return Curated(
        data, infos, f"the top {xi:g} of its transitions as episodes of consecutive runs"
    )


def _annotate(source: Transitions, scores: np.ndarray, keep: np.ndarray, xi: float) -> Curated:
    infos = {SCORE_KEY: scores, KEEP_KEY: keep}
    return Curated(
        source, infos, "every episode whole, with per-step 'keep' and 'igdf_score' infos"
    )


LAYOUTS.add("segments", Layout("segments", _segments))
LAYOUTS.add("annotate", Layout("annotate", _annotate))
