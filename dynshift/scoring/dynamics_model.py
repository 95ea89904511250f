"""The likelihood of s' under a dynamics model of the target.

A Gaussian MLP p(s' | s, a) is fitted to the target transitions (maximum likelihood, the mean
a residual on s, per-dimension log-std bounded by a tanh); a source transition scores the log
likelihood of its s'. It estimates the dynamics gap directly, but only where the target data
covers (s, a): under a behaviour gap the source's states lie off that support and the model
extrapolates. Kept rows weigh alpha in the TD loss (a log likelihood is no weight).

It led the quick (Hopper) leaderboard and was the default until the three-env board: there it
is below random on Walker2d's broken joints, because the likelihood divides each dimension's
residual by the model's own predicted spread, and the dimensions a broken joint moves are the
ones it is least sure of (docs/leaderboard.md). The residual scorers measure in the label's
units instead (`dynshift.scoring.residual`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch

from dynshift.core.nets import mlp
from dynshift.core.ranges import (
    OPEN_UNIT,
    check_ranges,
)
from dynshift.core.transitions import Transitions
from dynshift.scoring.base import SCORER_RANGES, TorchScorer, target_rows
from dynshift.scoring.registry import SCORERS, ScorerEntry, configured

LOG_STD_RANGE = (-5.0, 1.0)


@dataclass(frozen=True)
class ModelConfig:
    """Settings of the dynamics-model scorer.

    Attributes:
        hidden: Hidden layers of the model.
        updates: Adam updates.
        lr: Adam step size.
        batch: Target transitions per update.
        holdout: Fraction of target transitions kept out of training (target scores, reports).
        seed: Seeds initialisation, batches and the hold-out split.
        score_batch: Transitions per forward pass when scoring.
        train_threads: Torch threads while training.
    """

    hidden: tuple[int, ...] = (256, 256)
    updates: int = 7000
    lr: float = 3e-4
    batch: int = 256
    holdout: float = 0.1
    seed: int = 0
    score_batch: int = 4096
    train_threads: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))
        check_ranges(self, "scorer", {**SCORER_RANGES, "holdout": OPEN_UNIT})


class DynamicsModelScorer(TorchScorer):
    """log p(s' | s, a) under a Gaussian model of the target dynamics, in normalised units."""

    name = "model"
    config_class = ModelConfig

    def make_networks(self, obs_dim: int, act_dim: int) -> dict[str, torch.nn.Module]:
        return {"model": mlp(obs_dim + act_dim, self.config.hidden, 2 * obs_dim)}

    def _gaussian(self, s: torch.Tensor, a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log-std of the normalised s'."""
        x = self.normalise(s)
        mean, raw = self.nets["model"](torch.cat([x, a], dim=1)).chunk(2, dim=1)
        low, high = LOG_STD_RANGE
        log_std = low + 0.5 * (high - low) * (torch.tanh(raw) + 1.0)
        return x + mean, log_std

    def _log_likelihood(
        self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor
    ) -> torch.Tensor:
        mean, log_std = self._gaussian(s, a)
        z = (self.normalise(s_next) - mean) * torch.exp(-log_std)
        return (-0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi)).sum(dim=1)

    def training_data(
        self, target: Transitions, source: Transitions, gen: torch.Generator
    ) -> dict[str, Any]:
        return target_rows(target, self.config.holdout, gen)

    def loss(self, data: dict[str, Any], gen: torch.Generator) -> torch.Tensor:
        rows = torch.randint(len(data["s"]), (self.config.batch,), generator=gen)
        return -self._log_likelihood(data["s"][rows], data["a"][rows], data["s_next"][rows]).mean()

    def after_fit(self, data: dict[str, Any], source: Transitions) -> dict[str, float]:
        self.held_out = data["held_out"]
        return {}

    def score_rows(self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor) -> torch.Tensor:
        return self._log_likelihood(s, a, s_next)


def _make(seed: int, settings: Mapping[str, str]) -> DynamicsModelScorer:
    return DynamicsModelScorer(configured(ModelConfig(seed=seed), settings))


SCORERS.add(
    "model",
    ScorerEntry(
        "model",
        _make,
        DynamicsModelScorer.load,
        "similarity",
        "log p(s' | s, a) under a Gaussian MLP of the target dynamics (the default until the "
        "three-env board)",
        td_weight=lambda h, alpha: alpha * torch.ones_like(h),
    ),
)
