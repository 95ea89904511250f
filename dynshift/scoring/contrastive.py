"""IGDF's contrastive scorer: h(s, a, s') from phi(s, a)^T psi(s') (Wen et al., ICML 2024).

Positives are target transitions (s, a, s'_B); negatives pair the same (s, a) with next states
s'_A drawn from the source data. Two objectives are offered:

* ``infonce`` (the paper, Eq. 9): softmax cross-entropy over {s'_B} and K-1 source next states,
  phi and psi normalised to unit length, score h = exp(phi^T psi) in [1/e, e].
* ``binary`` (the authors' public code): an elementwise sigmoid loss on the B x K logit matrix
  (column 0 the true next state), unnormalised representations, cosine similarity as the score.

I_NCE = log(K-1) - L_NCE on held-out target transitions is a lower bound on the MI gap.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from dynshift.core.errors import DynshiftError
from dynshift.core.nets import as_tensor, mlp, seeded_generator
from dynshift.core.transitions import Transitions
from dynshift.scoring.base import TorchScorer
from dynshift.scoring.registry import SCORERS, ScorerEntry, configured

OBJECTIVES = ("infonce", "binary")


@dataclass(frozen=True)
class ContrastiveConfig:
    """Every setting of the contrastive scorer (defaults: the paper's appendix).

    Attributes:
        objective: "infonce" (the paper's Eq. 9) or "binary" (the authors' code).
        dim: Size of the representations phi(s, a) and psi(s').
        hidden: Hidden layers of both encoders.
        updates: Adam updates.
        lr: Adam step size.
        batch: Target transitions (positives) per update.
        negatives: Source next states per update, shared by all rows (K - 1).
        holdout: Fraction of target transitions kept out of training, for I_NCE and reports.
        seed: Seeds initialisation, batches and the hold-out split.
        score_batch: Transitions per forward pass when scoring (4096 keeps activations in
            cache: measured twice as fast as 65536).
        train_threads: Torch threads while training (scoring uses the process default).
    """

    objective: str = "infonce"
    dim: int = 16
    hidden: tuple[int, ...] = (256, 256)
    updates: int = 7000
    lr: float = 3e-4
    batch: int = 128
    negatives: int = 127
    holdout: float = 0.1
    seed: int = 0
    score_batch: int = 4096
    train_threads: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))
        if self.objective not in OBJECTIVES:
            raise DynshiftError(f"unknown objective {self.objective!r}; valid: infonce, binary")

    @property
    def name(self) -> str:
        return "igdf" if self.objective == "infonce" else "igdf-binary"

    @property
    def unit_norm(self) -> bool:
        return self.objective == "infonce"


class ContrastiveScorer(TorchScorer):
    """phi(s, a) and psi(s') encoders trained contrastively, then frozen."""

    config_class = ContrastiveConfig

    def __init__(
        self, config: ContrastiveConfig, obs_dim: int | None = None, act_dim: int | None = None
    ) -> None:
        self.name = config.name
        super().__init__(config, obs_dim, act_dim)

    def make_networks(self, obs_dim: int, act_dim: int) -> dict[str, torch.nn.Module]:
        hidden, dim = self.config.hidden, self.config.dim
        return {"phi": mlp(obs_dim + act_dim, hidden, dim), "psi": mlp(obs_dim, hidden, dim)}

    # representations ---------------------------------------------------------------------

    def _encode_sa(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        z = self.nets["phi"](torch.cat([self.normalise(s), a], dim=1))
        return F.normalize(z, dim=1) if self.config.unit_norm else z

    def _encode_s(self, s: torch.Tensor) -> torch.Tensor:
        z = self.nets["psi"](self.normalise(s))
        return F.normalize(z, dim=1) if self.config.unit_norm else z

    def _logits(
        self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor, negatives: torch.Tensor
    ) -> torch.Tensor:
        """B x K: column 0 the true next state, then the shared source next states."""
        phi = self._encode_sa(s, a)
        positive = (phi * self._encode_s(s_next)).sum(dim=1, keepdim=True)
        return torch.cat([positive, phi @ self._encode_s(negatives).T], dim=1)

    # training ----------------------------------------------------------------------------

    def training_data(
        self, target: Transitions, source: Transitions, gen: torch.Generator
    ) -> dict[str, Any]:
        """The target rows to train on (a hold-out split kept aside) and the negatives."""
        order = torch.randperm(len(target), generator=gen).numpy()
        n_hold = round(self.config.holdout * len(target)) if len(target) >= 10 else 0
        hold, train = order[:n_hold], order[n_hold:]
        return {
            "s": as_tensor(target.observations[train]),
            "a": as_tensor(target.actions[train]),
            "s_next": as_tensor(target.next_observations[train]),
            "negatives": as_tensor(source.next_observations),
            "held_out": target.take(hold) if n_hold else None,
        }

    def loss(self, data: dict[str, Any], gen: torch.Generator) -> torch.Tensor:
        """One batch of positives against shared source negatives, by the objective."""
        cfg = self.config
        rows = torch.randint(len(data["s"]), (cfg.batch,), generator=gen)
        neg = torch.randint(len(data["negatives"]), (cfg.negatives,), generator=gen)
        logits = self._logits(
            data["s"][rows], data["a"][rows], data["s_next"][rows], data["negatives"][neg]
        )
        if cfg.objective == "infonce":
            return F.cross_entropy(logits, torch.zeros(len(logits), dtype=torch.long))
        labels = torch.zeros_like(logits)
        labels[:, 0] = 1.0
        return F.binary_cross_entropy_with_logits(logits, labels)

    def after_fit(self, data: dict[str, Any], source: Transitions) -> dict[str, float]:
        self.held_out = data["held_out"]
        return {} if self.held_out is None else self.held_out_metrics(self.held_out, source)

    @torch.inference_mode()
    def held_out_metrics(
        self, target: Transitions, source: Transitions, repeats: int = 20
    ) -> dict[str, float]:
        """I_NCE = log(K-1) - L_NCE on transitions the encoders never saw."""
        gen = seeded_generator(self.config.seed + 1)
        s, a = as_tensor(target.observations), as_tensor(target.actions)
        s_next, negatives = as_tensor(target.next_observations), as_tensor(source.next_observations)
        losses = []
        for _ in range(repeats):
            neg = torch.randint(len(negatives), (self.config.negatives,), generator=gen)
            logits = self._logits(s, a, s_next, negatives[neg])
            losses.append(float(F.cross_entropy(logits, torch.zeros(len(s), dtype=torch.long))))
        l_nce = float(np.mean(losses))
        return {
            "L_NCE": l_nce,
            "I_NCE": math.log(self.config.negatives) - l_nce,
            "held_out_transitions": float(len(target)),
        }

    # scoring -----------------------------------------------------------------------------

    def score_rows(self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor) -> torch.Tensor:
        """h = exp(phi^T psi) for the paper's objective, cosine similarity for the binary one."""
        phi, psi = self._encode_sa(s, a), self._encode_s(s_next)
        if self.config.unit_norm:
            return torch.exp((phi * psi).sum(dim=1))
        return F.cosine_similarity(phi, psi, dim=1)


def _maker(objective: str) -> Callable[[int, Mapping[str, str]], ContrastiveScorer]:
    def make(seed: int, settings: Mapping[str, str]) -> ContrastiveScorer:
        config = ContrastiveConfig(objective=objective, seed=seed)
        return ContrastiveScorer(configured(config, settings, fixed=("objective", "seed")))

    return make


SCORERS.add(
    "igdf",
    ScorerEntry(
        "igdf",
        _maker("infonce"),
        ContrastiveScorer.load,
        "similarity",
        "the paper's InfoNCE (Eq. 9): unit-norm phi, psi; h = exp(phi^T psi)",
    ),
)
SCORERS.add(
    "igdf-binary",
    ScorerEntry(
        "igdf-binary",
        _maker("binary"),
        ContrastiveScorer.load,
        "similarity",
        "the authors' code: binary NCE on unnormalised phi, psi; cosine similarity",
        td_weight=lambda cosine, alpha: torch.exp(alpha * cosine),  # the authors' weighting
    ),
)
