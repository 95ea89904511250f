"""A dynamics model of both domains: f(s, a, domain), scored under the target's condition.

One MLP learns the state change of target and source at once, the domain an extra input (1 for
the target, 0 for the source), from balanced batches (half target rows, half source rows). Its
shared trunk learns the source's states, which a target-only model sees rarely under a
behaviour-matched state shift; the domain input learns where the two dynamics differ. A source
transition scores, in the units of the ground-truth labels (`dynshift.scoring.residual`):

* ``score_by = "residual"``: minus the residual of its own s' under the target-conditioned
  prediction f(s, a, target);
* ``"predicted-gap"``: minus the distance between the two predictions f(s, a, source) and
  f(s, a, target), the gap the model believes there is (blind to the row's own s');
* ``"contrast"``: minus sqrt(max(r_T^2 - r_S^2, 0)), the residual under the target condition
  less the one under the source's, which is the model's own error where it knows the row.

A kept row's Q-loss weight is alpha * exp(score), as for the other residual scorers.

`model-domain` (the residual) was the default scorer on the old pairs' three-env boards; on the
shipped Hopper pair it falls below random on the broken joint's 0.2x range (docs/leaderboard.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch

from dynshift.core.errors import DynshiftError
from dynshift.core.nets import mlp
from dynshift.core.ranges import OPEN_UNIT, check_ranges
from dynshift.core.transitions import Transitions
from dynshift.scoring.base import LR_SCHEDULES, SCORER_RANGES, check_lr_schedule
from dynshift.scoring.residual import LabelUnitScorer, register_score_by, rms

SCORE_BY = ("residual", "predicted-gap", "contrast")


@dataclass(frozen=True)
class DomainModelConfig:
    """Settings of the domain-conditioned model.

    Attributes:
        score_by: What a source row scores: "residual", "predicted-gap" or "contrast" (module
            doc).
        hidden: Hidden layers of the model.
        updates: Adam updates.
        lr: Adam step size.
        lr_schedule: "constant", or "cosine" (the step size decays to 0 over the updates).
        batch: Rows per update, half from each domain.
        holdout: Fraction of target transitions kept out of training (target scores, reports).
        seed: Seeds initialisation, batches and the hold-out split.
        score_batch: Transitions per forward pass when scoring.
        train_threads: Torch threads while training.
    """

    score_by: str = "residual"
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
        check_ranges(self, "scorer", {**SCORER_RANGES, "holdout": OPEN_UNIT})
        check_lr_schedule(self.lr_schedule)
        if self.score_by not in SCORE_BY:
            raise DynshiftError(f"unknown score_by {self.score_by!r}; valid: {', '.join(SCORE_BY)}")
        if self.batch < 2:
            raise DynshiftError(
                f"scorer setting batch must be >= 2 (half per domain), got {self.batch}"
            )


NAMES = {
    "residual": "model-domain",
    "predicted-gap": "model-domain-gap",
    "contrast": "model-domain-contrast",
}


class DomainModelScorer(LabelUnitScorer):
    """f(s, a, domain) of the state change, trained on both datasets."""

    config_class = DomainModelConfig

    def __init__(
        self, config: DomainModelConfig, obs_dim: int | None = None, act_dim: int | None = None
    ) -> None:
        self.name = NAMES[config.score_by]
        super().__init__(config, obs_dim, act_dim)

    def make_networks(self, obs_dim: int, act_dim: int) -> dict[str, torch.nn.Module]:
        return {"model": mlp(obs_dim + act_dim + 1, self.config.hidden, obs_dim)}

    def _inputs(self, s: torch.Tensor, a: torch.Tensor, domain: float) -> torch.Tensor:
        return torch.cat([self.normalise(s), a, torch.full((len(s), 1), domain)], dim=1)

    def training_data(
        self, target: Transitions, source: Transitions, gen: torch.Generator
    ) -> dict[str, Any]:
        return self.both_domains(target, source, gen, self._inputs)

    def loss(self, data: dict[str, Any], gen: torch.Generator) -> torch.Tensor:
        half = self.config.batch // 2
        t = torch.randint(len(data["target_x"]), (half,), generator=gen)
        s = torch.randint(len(data["source_x"]), (half,), generator=gen)
        x = torch.cat([data["target_x"][t], data["source_x"][s]])
        y = torch.cat([data["target_y"][t], data["source_y"][s]])
        return (self.nets["model"](x) - y).pow(2).mean()

    def _predict(self, s: torch.Tensor, a: torch.Tensor, domain: float) -> torch.Tensor:
        """The predicted next state in label units."""
        assert self.scale is not None
        out = self.nets["model"](self._inputs(s, a, domain))
        return self.scale.next_state(s, out) / self.scale.sigma

    def score_rows(self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor) -> torch.Tensor:
        assert self.scale is not None
        on_target = self._predict(s, a, 1.0)
        if self.config.score_by == "predicted-gap":
            return -rms(self._predict(s, a, 0.0) - on_target)
        observed = s_next / self.scale.sigma
        r_target = rms(observed - on_target)
        if self.config.score_by == "residual":
            return -r_target
        r_source = rms(observed - self._predict(s, a, 0.0))
        return -(r_target.pow(2) - r_source.pow(2)).clamp(min=0).sqrt()


SUMMARIES = {
    "residual": "minus the residual of s' under f(s, a, target) of a model trained on both domains",
    "predicted-gap": "minus the distance between f(s, a, source) and f(s, a, target) of that model",
    "contrast": "that model's residual under the target condition less the one under the source's",
}
register_score_by(DomainModelScorer, NAMES, SUMMARIES)
