"""DARA's dynamics-gap estimate from two domain classifiers (Liu et al., ICLR 2022).

q(target | s, a, s') and q(target | s, a) are trained to tell target from source transitions.
Their logit difference estimates log P_tar(s' | s, a) - log P_src(s' | s, a); the score is that
difference clipped to [-clip, clip], so higher means closer to the target dynamics.

As published (the appendix and the reference code): RMSprop, 5000 updates, classifier outputs
bounded by a tanh, and the (s, a, s') classifier built on top of the (s, a) one: its logit is
its own head plus the (s, a) logit with the gradient stopped, so the (s, a, s') head learns
only what s' adds. delta is then that head alone. A binary logit of `logit_bound * tanh(x)`
with the default bound 2 is the two-class softmax over two tanh outputs of the reference code.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from dynshift.core.nets import as_tensor, mlp
from dynshift.core.ranges import (
    POSITIVE,
    check_ranges,
)
from dynshift.core.transitions import Transitions
from dynshift.scoring.base import SCORER_RANGES, TorchScorer
from dynshift.scoring.registry import SCORERS, ScorerEntry, configured


@dataclass(frozen=True)
class DaraConfig:
    """Every setting of the DARA classifiers.

    Attributes:
        hidden: Hidden layers of both classifiers (DARA: 3 x 256).
        updates: RMSprop updates (DARA: 5000).
        lr: RMSprop step size.
        logit_bound: Each head's logit is logit_bound * tanh(output).
        batch: Transitions per domain per update (balanced batches).
        clip: Bound of the reward correction delta.
        seed: Seeds initialisation and batches.
        score_batch: Transitions per forward pass when scoring (4096 keeps activations in
            cache: measured twice as fast as 65536).
        train_threads: Torch threads while training (scoring uses the process default).
    """

    hidden: tuple[int, ...] = (256, 256, 256)
    updates: int = 5000
    lr: float = 3e-4
    logit_bound: float = 2.0
    batch: int = 128
    clip: float = 10.0
    seed: int = 0
    score_batch: int = 4096
    train_threads: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))
        extra = {"logit_bound": POSITIVE, "clip": POSITIVE}
        check_ranges(self, "scorer", {**SCORER_RANGES, **extra})


class DaraScorer(TorchScorer):
    """Two classifiers, (s, a, s') on top of (s, a); the score is the clipped delta."""

    name = "dara"
    config_class = DaraConfig

    def make_networks(self, obs_dim: int, act_dim: int) -> dict[str, torch.nn.Module]:
        hidden = self.config.hidden
        return {
            "sas": mlp(2 * obs_dim + act_dim, hidden, 1),
            "sa": mlp(obs_dim + act_dim, hidden, 1),
        }

    def _logits(
        self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(logit of q(target | s, a, s'), logit of q(target | s, a))."""
        bound = self.config.logit_bound
        s, s_next = self.normalise(s), self.normalise(s_next)
        sa = torch.cat([s, a], dim=1)
        logit_sa = bound * torch.tanh(self.nets["sa"](sa)[:, 0])
        head = bound * torch.tanh(self.nets["sas"](torch.cat([sa, s_next], dim=1))[:, 0])
        return head + logit_sa.detach(), logit_sa

    def optimiser(self, params: list[torch.nn.Parameter]) -> torch.optim.Optimizer:
        return torch.optim.RMSprop(params, lr=self.config.lr)

    def training_data(
        self, target: Transitions, source: Transitions, gen: torch.Generator
    ) -> list[tuple[torch.Tensor, ...]]:
        """(s, a, s') tensors of each domain, target first."""
        names = ("observations", "actions", "next_observations")
        return [tuple(as_tensor(getattr(d, f)) for f in names) for d in (target, source)]

    def loss(self, data: list[tuple[torch.Tensor, ...]], gen: torch.Generator) -> torch.Tensor:
        """Both classifiers' cross-entropy on a balanced batch (target label 1)."""
        batch = []
        for s, a, s_next in data:
            rows = torch.randint(len(s), (self.config.batch,), generator=gen)
            batch.append((s[rows], a[rows], s_next[rows]))
        s, a, s_next = (torch.cat(parts) for parts in zip(*batch, strict=True))
        labels = torch.cat([torch.ones(self.config.batch), torch.zeros(self.config.batch)])
        logit_sas, logit_sa = self._logits(s, a, s_next)
        return F.binary_cross_entropy_with_logits(
            logit_sas, labels
        ) + F.binary_cross_entropy_with_logits(logit_sa, labels)

    def score_rows(self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor) -> torch.Tensor:
        logit_sas, logit_sa = self._logits(s, a, s_next)
        return torch.clamp(logit_sas - logit_sa, -self.config.clip, self.config.clip)


SCORERS.add(
    "dara",
    ScorerEntry(
        "dara",
        lambda seed, settings: DaraScorer(configured(DaraConfig(seed=seed), settings)),
        DaraScorer.load,
        "delta",
        "DARA's domain classifiers: delta = logit q(s,a,s') - logit q(s,a), clipped",
    ),
)
