"""Scorers: how well a source transition follows the target dynamics (higher = closer).

Every scorer implements the small `Scorer` protocol, so `dynshift filter` and offline training
treat them alike. One module per scorer.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dynshift.errors import DynshiftError
from dynshift.scoring.base import FitReport, Scorer
from dynshift.scoring.contrastive import ContrastiveConfig, ContrastiveScorer
from dynshift.scoring.dara import DaraConfig, DaraScorer
from dynshift.scoring.random import RandomScorer
from dynshift.settings import with_settings

SCORERS = ("igdf", "igdf-binary", "dara", "random")
DEFAULT_SCORER = "igdf"


def make_scorer(name: str, seed: int = 0, overrides: dict[str, str] | None = None) -> Scorer:
    """A fresh, untrained scorer: its default config with `key=value` overrides applied."""
    overrides = overrides or {}
    if name in ("igdf", "igdf-binary"):
        objective = "infonce" if name == "igdf" else "binary"
        config = ContrastiveConfig(objective=objective, seed=seed)
        return ContrastiveScorer(_override(config, overrides))
    if name == "dara":
        return DaraScorer(_override(DaraConfig(seed=seed), overrides))
    if name == "random":
        if overrides:
            raise DynshiftError("the random scorer has no settings to override")
        return RandomScorer(seed=seed)
    raise DynshiftError(f"unknown scorer {name!r}; valid scorers: {', '.join(SCORERS)}")


def _override(config: Any, overrides: dict[str, str]) -> Any:
    return with_settings(config, overrides, "scorer", fixed=("objective", "seed"))


def load_scorer(path: str | Path) -> Scorer:
    """A trained scorer saved by `Scorer.save` (a folder with config.json and tensors)."""
    from dynshift.scoring.base import read_config

    config = read_config(Path(path))
    kind = config.get("scorer")
    if kind in ("igdf", "igdf-binary"):
        return ContrastiveScorer.load(Path(path))
    if kind == "dara":
        return DaraScorer.load(Path(path))
    if kind == "random":
        return RandomScorer.load(Path(path))
    raise DynshiftError(f"{path}: unknown scorer {kind!r} in config.json")


__all__ = [
    "DEFAULT_SCORER",
    "SCORERS",
    "ContrastiveConfig",
    "ContrastiveScorer",
    "DaraConfig",
    "DaraScorer",
    "FitReport",
    "RandomScorer",
    "Scorer",
    "load_scorer",
    "make_scorer",
]
