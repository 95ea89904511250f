"""The ceiling: scores from the ground-truth dynamics-gap labels themselves.

A source collected with `--label-target` (or labelled by `dynshift label`) carries, for every
transition, its gap to the target's dynamics. Ranking by that label is the best any scorer can
do; it is the bound every learned scorer is judged against, usable wherever a scorer is.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dynshift.core.errors import DynshiftError
from dynshift.core.transitions import Transitions
from dynshift.scoring.base import FitReport, check_data, read_config, write_model
from dynshift.scoring.registry import SCORERS, ScorerEntry

NEEDS_LABELS = (
    "the oracle scorer needs a source with dynamics-gap labels: collect it with --label-target "
    "or run `dynshift label SOURCE_ID --target-env ENV`"
)


class OracleScorer:
    """Score = -gap: transitions the target's dynamics make exactly score 0, the highest."""

    name = "oracle"
    held_out: Transitions | None = None

    def fit(self, target: Transitions, source: Transitions) -> FitReport:
        check_data(target, source)
        if source.gaps is None:
            raise DynshiftError(NEEDS_LABELS)
        return FitReport()

    def score(self, data: Transitions) -> np.ndarray:
        """-gap; data without labels (the target's own) is made by the target: gap 0."""
        if data.gaps is None:
            return np.zeros(len(data))
        return -np.asarray(data.gaps, dtype=np.float64)

    def config_dict(self) -> dict[str, Any]:
        return {"scorer": self.name}

    def save(self, path: Path) -> None:
        write_model(Path(path), self.config_dict(), {})

    @classmethod
    def load(cls, path: Path) -> OracleScorer:
        read_config(path)
        return cls()


def _make(seed: int, settings: Mapping[str, str]) -> OracleScorer:
    if settings:
        raise DynshiftError("the oracle scorer has no settings to override")
    return OracleScorer()


SCORERS.add(
    "oracle",
    ScorerEntry(
        "oracle",
        _make,
        OracleScorer.load,
        "similarity",
        "minus the ground-truth dynamics gap of labelled source data (the ceiling)",
        td_weight=lambda h, alpha: alpha * torch.exp(h),  # exp(-gap) in (0, 1]
        trains=False,
    ),
)
