"""The control: scores that know nothing about dynamics."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dynshift.datasets import Transitions
from dynshift.scoring.base import FitReport, check_data, read_config, write_model


class RandomScorer:
    """Uniform random scores, seeded: any filter must beat it."""

    name = "random"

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
        return cls(seed=read_config(path)["seed"])
