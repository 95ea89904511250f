"""How a curated dataset lays out the kept transitions, as a registry.

* ``segments`` (default): every maximal run of consecutive kept transitions becomes an episode.
  Its last step is a truncation unless the original step terminated, so Minari and loaders that
  read next states get ordinary transitions (d3rlpy through `d3rlpy_io`).
* ``annotate``: every source episode is kept whole, with ``keep`` and ``igdf_score`` per step.

Both carry the per-step score in the infos (``igdf_score``), which training uses for the TD
weighting, and whatever per-step infos the source had that belong to its transitions (its
ground-truth gap labels, the target's next observations, the simulator states), so a curated
set can still be judged against its labels, labelled again or ranked by `oracle`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from dynshift.core.registry import Registry
from dynshift.core.transitions import Transitions
from dynshift.data.fast_writer import StepInfos
from dynshift.filtering.select import segments

SCORE_KEY, KEEP_KEY = "igdf_score", "keep"


@dataclass(frozen=True)
class Curated:
    """The transitions a layout writes and their per-step infos."""

    data: Transitions
    infos: StepInfos
    description: str


@dataclass(frozen=True)
class Layout:
    """One layout of a curated dataset.

    Attributes:
        name: The `--mode` spelling.
        build: (source, scores, keep, xi, carried) -> what to write; `carried` holds the
            source's own per-step infos (per transition, or (before, after) per observation).
    """

    name: str
    build: Callable[[Transitions, np.ndarray, np.ndarray, float, StepInfos], Curated]


LAYOUTS: Registry[Layout] = Registry("mode")


def _rows(value: np.ndarray | tuple[np.ndarray, np.ndarray], index: np.ndarray) -> Any:
    """A carried info at the kept rows (a (before, after) pair: both halves)."""
    if isinstance(value, tuple):
        return value[0][index], value[1][index]
    return value[index]


def _segments(
    source: Transitions, scores: np.ndarray, keep: np.ndarray, xi: float, carried: StepInfos
) -> Curated:
    data, index = segments(source, keep)
    infos = {k: _rows(v, index) for k, v in carried.items()}
    infos |= {SCORE_KEY: scores[index], KEEP_KEY: np.ones(len(index), dtype=bool)}
    return Curated(
        data, infos, f"the top {xi:g} of its transitions as episodes of consecutive runs"
    )


def _annotate(
    source: Transitions, scores: np.ndarray, keep: np.ndarray, xi: float, carried: StepInfos
) -> Curated:
    infos = {**carried, SCORE_KEY: scores, KEEP_KEY: keep}
    return Curated(
        source, infos, "every episode whole, with per-step 'keep' and 'igdf_score' infos"
    )


LAYOUTS.add("segments", Layout("segments", _segments))
LAYOUTS.add("annotate", Layout("annotate", _annotate))
