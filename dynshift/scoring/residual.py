"""Residual scorers: how far a source s' lies from what a model of the target dynamics predicts.

A deterministic MLP learns the target's state change s' - s from (s, a); a source transition
scores minus its residual in the units of the ground-truth labels (`dynshift.data.labels`):

    r = sqrt(mean_d ((s'_d - s'_pred,d) / sigma_d)^2),   sigma = std of the target's s'

so a scorer's score and `oracle`'s -gap are on one scale, and a residual is the gap plus the
model's own error. Under a behaviour-matched source the source visits states the target data
covers thinly, and there the model's error grows: an ensemble (``members`` > 1, each member
its own initialisation and batches) measures that error by its disagreement u (the RMS over
dimensions of the members' spread, in the same units) and, with ``discount = "subtract"``,
scores -sqrt(max(r^2 - u^2, 0)): the part of the residual the model cannot explain by its own
uncertainty. ``discount = "penalise"`` scores -(r + u) instead (trust only what the target
covers).

A kept row's Q-loss weight is alpha * exp(-r), the weight `oracle` gives a true gap of the
same size: in (0, alpha], alpha where the model predicts s' exactly.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import torch

from dynshift.core.errors import DynshiftError
from dynshift.core.nets import as_tensor
from dynshift.core.ranges import AT_LEAST_ONE, OPEN_UNIT, check_ranges
from dynshift.core.transitions import Transitions
from dynshift.scoring.base import (
    LR_SCHEDULES,
    SCORER_RANGES,
    TorchScorer,
    check_lr_schedule,
    target_rows,
)
from dynshift.scoring.registry import SCORERS, ScorerEntry, configured

DISCOUNTS = ("none", "subtract", "penalise")


class EnsembleMLP(torch.nn.Module):
    """`members` MLPs of one shape evaluated as batched matmuls (one call for all of them).

    Input (M, B, in) or (B, in) (broadcast to every member), output (M, B, out). Each layer is
    initialised like `torch.nn.Linear`, independently per member.
    """

    def __init__(self, members: int, inputs: int, hidden: tuple[int, ...], outputs: int) -> None:
        super().__init__()
        sizes = (inputs, *hidden, outputs)
        self.weights = torch.nn.ParameterList()
        self.biases = torch.nn.ParameterList()
        for fan_in, fan_out in itertools.pairwise(sizes):
            bound = 1.0 / math.sqrt(fan_in)
            self.weights.append(torch.nn.Parameter(_uniform((members, fan_in, fan_out), bound)))
            self.biases.append(torch.nn.Parameter(_uniform((members, 1, fan_out), bound)))
        self.members = members

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 2:
            x = x.expand(self.members, *x.shape)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b, x, w)
            if i < last:
                x = torch.relu(x)
        return x


def _uniform(shape: tuple[int, ...], bound: float) -> torch.Tensor:
    return torch.empty(shape).uniform_(-bound, bound)


@dataclass(frozen=True)
class ResidualConfig:
    """Settings of the residual scorers.

    Attributes:
        members: Models in the ensemble (1: a single model, no disagreement).
        discount: How the ensemble's disagreement u enters the score: "none" (-r of the mean
            prediction), "subtract" (-sqrt(max(r^2 - u^2, 0))), "penalise" (-(r + u)).
        hidden: Hidden layers of each model.
        updates: Adam updates (every member each update).
        lr: Adam step size.
        lr_schedule: "constant", or "cosine" (the step size decays to 0 over the updates).
        batch: Target transitions per member per update.
        holdout: Fraction of target transitions kept out of training (target scores, reports).
        seed: Seeds initialisation, batches and the hold-out split.
        score_batch: Transitions per forward pass when scoring.
        train_threads: Torch threads while training.
    """

    members: int = 1
    discount: str = "none"
    hidden: tuple[int, ...] = (256, 256)
    updates: int = 7000
    lr: float = 1e-3
    lr_schedule: str = field(default="constant", metadata={"choices": LR_SCHEDULES})
    batch: int = 256
    holdout: float = 0.1
    seed: int = 0
    score_batch: int = 4096
    train_threads: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))
        extra = {"members": AT_LEAST_ONE, "holdout": OPEN_UNIT}
        check_lr_schedule(self.lr_schedule)
        check_ranges(self, "scorer", {**SCORER_RANGES, **extra})
        if self.discount not in DISCOUNTS:
            raise DynshiftError(
                f"unknown discount {self.discount!r}; valid: {', '.join(DISCOUNTS)}"
            )
        if self.discount != "none" and self.members < 2:
            raise DynshiftError(f"discount {self.discount} needs members >= 2, got {self.members}")


class LabelScale:
    """The state change's standardisation and the labels' sigma, fitted on the target.

    The model predicts (s' - s - mean) / std per dimension, so every dimension weighs alike in
    its loss; residuals are read in sigma (the std of the target's s'), the label's unit.
    """

    def __init__(self, delta_mean: torch.Tensor, delta_std: torch.Tensor, sigma: torch.Tensor):
        self.delta_mean, self.delta_std, self.sigma = delta_mean, delta_std, sigma

    @classmethod
    def fit(cls, target: Transitions) -> LabelScale:
        delta = as_tensor(target.next_observations - target.observations)
        sigma = as_tensor(target.next_observations).std(dim=0)
        sigma = torch.where(sigma < 1e-8, torch.ones_like(sigma), sigma)
        return cls(delta.mean(dim=0), delta.std(dim=0) + 1e-6, sigma)

    def tensors(self) -> dict[str, torch.Tensor]:
        return {"delta_mean": self.delta_mean, "delta_std": self.delta_std, "sigma": self.sigma}

    @classmethod
    def from_tensors(cls, tensors: Mapping[str, torch.Tensor]) -> LabelScale:
        return cls(tensors["delta_mean"], tensors["delta_std"], tensors["sigma"])

    def standard_delta(self, s: torch.Tensor, s_next: torch.Tensor) -> torch.Tensor:
        return (s_next - s - self.delta_mean) / self.delta_std

    def next_state(self, s: torch.Tensor, standard_delta: torch.Tensor) -> torch.Tensor:
        return s + self.delta_mean + self.delta_std * standard_delta


def rms(x: torch.Tensor) -> torch.Tensor:
    """Root mean square over the last dimension."""
    return x.pow(2).mean(dim=-1).sqrt()


class LabelUnitScorer(TorchScorer):
    """A scorer of minus a residual in the label's units: its `LabelScale` (fitted in
    `training_data`, saved beside the networks) and the held-out target's mean residual."""

    scale: LabelScale | None = None

    def after_fit(self, data: dict[str, Any], source: Transitions) -> dict[str, float]:
        self.held_out = data["held_out"]
        if self.held_out is None:
            return {}
        return {"held_out_residual_mean": float(-self.score(self.held_out).mean())}

    def extra_tensors(self) -> dict[str, torch.Tensor]:
        assert self.scale is not None
        return self.scale.tensors()

    def load_extra(self, tensors: dict[str, torch.Tensor]) -> None:
        self.scale = LabelScale.from_tensors(tensors)

    def both_domains(
        self,
        target: Transitions,
        source: Transitions,
        gen: torch.Generator,
        inputs: Callable[[torch.Tensor, torch.Tensor, float], torch.Tensor],
    ) -> dict[str, Any]:
        """A two-domain model's training tensors: the target's rows less its hold-out and
        every source row, as `inputs(s, a, domain)` (1.0 the target, 0.0 the source), their
        state changes standardised by the target's `LabelScale` (fitted here)."""
        rows = target_rows(target, self.config.holdout, gen)
        self.scale = LabelScale.fit(target)
        s_src, s_next_src = as_tensor(source.observations), as_tensor(source.next_observations)
        return {
            "held_out": rows["held_out"],
            "target_x": inputs(rows["s"], rows["a"], 1.0),
            "target_y": self.scale.standard_delta(rows["s"], rows["s_next"]),
            "source_x": inputs(s_src, as_tensor(source.actions), 0.0),
            "source_y": self.scale.standard_delta(s_src, s_next_src),
        }


def register_score_by(
    scorer: type[LabelUnitScorer],
    names: Mapping[str, str],
    summaries: Mapping[str, str],
    presets: Mapping[str, tuple[str, Mapping[str, str]]] | None = None,
) -> None:
    """Registers one model's scores (its config's ``score_by`` -> name), each weighing a kept
    row alpha * exp(score); a preset (name -> (score_by, settings), its summary under its
    name in `summaries`) is a score with settings of its own defaults, which the user's
    settings override. A scorer is named for the entry it was made from, so that
    ``model-shared-change:activation=relu`` records the preset it overrode, not the score
    whose defaults its settings happen to match."""
    entries: dict[str, tuple[str, Mapping[str, str]]] = {n: (by, {}) for by, n in names.items()}
    for name, (by, defaults) in (entries | dict(presets or {})).items():

        def make(
            seed: int,
            settings: Mapping[str, str],
            name: str = name,
            by: str = by,
            defaults: Mapping[str, str] = defaults,
        ) -> LabelUnitScorer:
            config = scorer.config_class(seed=seed, score_by=by)
            made = scorer(configured(config, {**defaults, **settings}, fixed=("seed", "score_by")))
            made.name = name  # the entry asked for: its config holds the settings
            return made

        summary = summaries[name if name in (presets or {}) else by]
        SCORERS.add(
            name,
            ScorerEntry(name, make, scorer.load, "similarity", summary, td_weight=residual_weight),
        )


class ResidualScorer(LabelUnitScorer):
    """Minus the residual of s' under a (possibly ensembled) model of the target's state change."""

    config_class = ResidualConfig

    def __init__(
        self, config: ResidualConfig, obs_dim: int | None = None, act_dim: int | None = None
    ) -> None:
        self.name = "model-ensemble" if config.members > 1 else "model-delta"
        super().__init__(config, obs_dim, act_dim)

    def make_networks(self, obs_dim: int, act_dim: int) -> dict[str, torch.nn.Module]:
        cfg = self.config
        return {"model": EnsembleMLP(cfg.members, obs_dim + act_dim, cfg.hidden, obs_dim)}

    def training_data(
        self, target: Transitions, source: Transitions, gen: torch.Generator
    ) -> dict[str, Any]:
        rows = target_rows(target, self.config.holdout, gen)
        self.scale = LabelScale.fit(target)
        rows["delta"] = self.scale.standard_delta(rows["s"], rows["s_next"])
        rows["x"] = torch.cat([self.normalise(rows["s"]), rows["a"]], dim=1)
        return rows

    def loss(self, data: dict[str, Any], gen: torch.Generator) -> torch.Tensor:
        cfg = self.config
        rows = torch.randint(len(data["x"]), (cfg.members, cfg.batch), generator=gen)
        return (self.nets["model"](data["x"][rows]) - data["delta"][rows]).pow(2).mean()

    def predictions(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """(members, rows, obs_dim) predicted next states."""
        assert self.scale is not None
        out = self.nets["model"](torch.cat([self.normalise(s), a], dim=1))
        return self.scale.next_state(s, out)

    def score_rows(self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor) -> torch.Tensor:
        assert self.scale is not None
        pred = self.predictions(s, a) / self.scale.sigma
        r = rms(s_next / self.scale.sigma - pred.mean(dim=0))
        if self.config.discount == "none":
            return -r
        u = rms(pred.std(dim=0, unbiased=False))
        if self.config.discount == "subtract":
            return -(r.pow(2) - u.pow(2)).clamp(min=0).sqrt()
        return -(r + u)


def residual_weight(score: torch.Tensor, alpha: float) -> torch.Tensor:
    """alpha * exp(-r): the weight `oracle` gives a true gap r, in (0, alpha]."""
    return alpha * torch.exp(score.clamp(max=0.0))


def _maker(defaults: Mapping[str, str]) -> Any:
    def make(seed: int, settings: Mapping[str, str]) -> ResidualScorer:
        config = configured(ResidualConfig(seed=seed), defaults)
        return ResidualScorer(configured(config, settings, fixed=("seed", "members")))

    return make


SCORERS.add(
    "model-delta",
    ScorerEntry(
        "model-delta",
        _maker({}),
        ResidualScorer.load,
        "similarity",
        "minus the residual of s' under an MLP of the target's state change, in label units",
        td_weight=residual_weight,
    ),
)
SCORERS.add(
    "model-ensemble",
    ScorerEntry(
        "model-ensemble",
        _maker({"members": "5", "discount": "subtract"}),
        ResidualScorer.load,
        "similarity",
        "model-delta as an ensemble of 5, the residual discounted by the members' disagreement",
        td_weight=residual_weight,
    ),
)
