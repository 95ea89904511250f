"""The control: scores that know nothing about dynamics."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from dynshift.core.errors import DynshiftError
from dynshift.core.transitions import Transitions
from dynshift.scoring.base import FitReport, check_data, read_config, write_model
from dynshift.scoring.registry import SCORERS, ScorerEntry


class RandomScorer:
    """Uniform random scores, seeded: any filter must beat it."""

    name = "random"
    held_out: Transitions | None = None

    def __init__(self, seed: int = 0) -> None:
        self.seed = seed

    def fit(self, target: Transitions, source: Transitions) -> FitReport:
        check_data(target, source)
        return FitReport()

    def score(self, data: Transitions) -> np.ndarray:
        return np.random.default_rng(self.seed).random(len(data))

    def config_dict(self) -> dict[str, Any]:
        return {"scorer": self.name, "seed": self.seed}

    def save(self, path: Path) -> None:
        write_model(Path(path), self.config_dict(), {})

    @classmethod
    def load(cls, path: Path) -> RandomScorer:
        """The scorer saved by `save` (only its seed)."""
        return cls(seed=read_config(path)["seed"])


def _make(seed: int, settings: Mapping[str, str]) -> RandomScorer:
    if settings:
        raise DynshiftError("the random scorer has no settings to override")
    return RandomScorer(seed=seed)


SCORERS.add(
    "random",
    ScorerEntry(
        "random",
        _make,
        RandomScorer.load,
        "similarity",
        "uniform random scores (the control)",
        trains=False,
    ),
)
