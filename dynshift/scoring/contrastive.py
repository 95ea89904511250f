"""IGDF's contrastive scorer: h(s, a, s') from phi(s, a)^T psi(s') (Wen et al., ICML 2024).

Positives are target transitions (s, a, s'_B); negatives pair the same (s, a) with next states
s'_A drawn from the source data. Two objectives are offered:

* ``infonce`` (the paper, Eq. 9): softmax cross-entropy over {s'_B} and K-1 source next states,
  phi and psi normalised to unit length, score h = exp(phi^T psi) in [1/e, e].
* ``binary`` (the authors' public code): an elementwise sigmoid loss on the B x K logit matrix
  (column 0 the true next state), unnormalised representations, cosine similarity as the score.

Two changes to the InfoNCE objective address its saturation when target and source next states
are separable on their own (different behaviour policies): a learned temperature (logits
phi^T psi / tau, tau in [0.01, 1]; the score stays exp(phi^T psi)), and the other target rows'
next states of the batch as extra negatives (``negative_from = "source+target"``: psi(s') alone
can then no longer solve the loss, phi(s, a) has to predict which s' follows). Each
combination is a registered scorer (`VARIANTS`).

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
from dynshift.core.ranges import (
    AT_LEAST_ONE,
    OPEN_UNIT,
    check_ranges,
)
from dynshift.core.transitions import Transitions
from dynshift.scoring.base import SCORER_RANGES, TorchScorer, target_rows
from dynshift.scoring.registry import SCORERS, ScorerEntry, configured

OBJECTIVES = ("infonce", "binary")
TEMPERATURES = ("fixed", "learned")
NEGATIVE_POOLS = ("source", "source+target")
TAU_RANGE = (0.01, 1.0)
TAU_START = 0.1

# registered name -> the settings that make it (every other setting as in ContrastiveConfig)
VARIANTS: dict[str, dict[str, str]] = {
    "igdf": {"objective": "infonce"},
    "igdf-binary": {"objective": "binary"},
    "igdf-tau": {"objective": "infonce", "temperature": "learned"},
    "igdf-both": {"objective": "infonce", "negative_from": "source+target"},
    "igdf-tau-both": {
        "objective": "infonce",
        "temperature": "learned",
        "negative_from": "source+target",
    },
}


@dataclass(frozen=True)
class ContrastiveConfig:
    """Every setting of the contrastive scorer (defaults: the paper's appendix).

    Attributes:
        objective: "infonce" (the paper's Eq. 9) or "binary" (the authors' code).
        temperature: "fixed" (tau = 1, the paper) or "learned" (tau in [0.01, 1], InfoNCE).
        negative_from: "source" (the paper's Eq. 9) or "source+target" (also the batch's
            other target next states, InfoNCE).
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
    temperature: str = "fixed"
    negative_from: str = "source"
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
        extra = {"dim": AT_LEAST_ONE, "negatives": AT_LEAST_ONE, "holdout": OPEN_UNIT}
        check_ranges(self, "scorer", {**SCORER_RANGES, **extra})
        for name, valid in (
            ("objective", OBJECTIVES),
            ("temperature", TEMPERATURES),
            ("negative_from", NEGATIVE_POOLS),
        ):
            if getattr(self, name) not in valid:
                raise DynshiftError(
                    f"unknown {name} {getattr(self, name)!r}; valid: {', '.join(valid)}"
                )
        if self.objective == "binary" and self.name == "":
            raise DynshiftError("the binary objective takes no temperature or target negatives")

    @property
    def name(self) -> str:
        """The registered variant these settings make ("" if none)."""
        settings = {
            "objective": self.objective,
            "temperature": self.temperature,
            "negative_from": self.negative_from,
        }
        defaults = {"temperature": "fixed", "negative_from": "source"}
        for name, variant in VARIANTS.items():
            if {**defaults, **variant} == settings:
                return name
        return ""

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
        nets: dict[str, torch.nn.Module] = {
            "phi": mlp(obs_dim + act_dim, hidden, dim),
            "psi": mlp(obs_dim, hidden, dim),
        }
        if self.config.temperature == "learned":
            nets["temperature"] = Temperature()
        return nets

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
        rows = target_rows(target, self.config.holdout, gen)
        return {**rows, "negatives": as_tensor(source.next_observations)}

    def loss(self, data: dict[str, Any], gen: torch.Generator) -> torch.Tensor:
        """One batch of positives against shared source negatives, by the objective."""
        cfg = self.config
        rows = torch.randint(len(data["s"]), (cfg.batch,), generator=gen)
        neg = torch.randint(len(data["negatives"]), (cfg.negatives,), generator=gen)
        s, a, s_next = data["s"][rows], data["a"][rows], data["s_next"][rows]
        logits = self._logits(s, a, s_next, data["negatives"][neg])
        if cfg.objective == "infonce":
            if cfg.negative_from == "source+target":
                # B x B: row i against every batch row's true next state, its own on the diagonal
                in_batch = self._encode_sa(s, a) @ self._encode_s(s_next).T
                logits = torch.cat([in_batch, logits[:, 1:]], dim=1)
                labels = torch.arange(len(logits))
            else:
                labels = torch.zeros(len(logits), dtype=torch.long)
            if cfg.temperature == "learned":
                logits = logits / self.nets["temperature"]()
            return F.cross_entropy(logits, labels)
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


class Temperature(torch.nn.Module):
    """A learned softmax temperature in `TAU_RANGE`, starting at `TAU_START`.

    A sigmoid maps the parameter into the range, so the bound never stops its gradient (a
    clamp at the start value would: the loss first asks for a softer softmax).
    """

    def __init__(self) -> None:
        super().__init__()
        low, high = TAU_RANGE
        start = (TAU_START - low) / (high - low)
        self.raw = torch.nn.Parameter(torch.tensor(math.log(start / (1 - start))))

    def forward(self) -> torch.Tensor:
        low, high = TAU_RANGE
        return low + (high - low) * torch.sigmoid(self.raw)


def _maker(variant: str) -> Callable[[int, Mapping[str, str]], ContrastiveScorer]:
    fixed = ("objective", "temperature", "negative_from", "seed")

    def make(seed: int, settings: Mapping[str, str]) -> ContrastiveScorer:
        config = configured(ContrastiveConfig(seed=seed), VARIANTS[variant], fixed=("seed",))
        return ContrastiveScorer(configured(config, settings, fixed=fixed))

    return make


SCORERS.add(
    "igdf",
    ScorerEntry(
        "igdf",
        _maker("igdf"),
        ContrastiveScorer.load,
        "similarity",
        "the paper's InfoNCE (Eq. 9): unit-norm phi, psi; h = exp(phi^T psi)",
    ),
)
SCORERS.add(
    "igdf-tau",
    ScorerEntry(
        "igdf-tau",
        _maker("igdf-tau"),
        ContrastiveScorer.load,
        "similarity",
        "igdf with a learned temperature tau in [0.01, 1]; h = exp(phi^T psi)",
    ),
)
SCORERS.add(
    "igdf-both",
    ScorerEntry(
        "igdf-both",
        _maker("igdf-both"),
        ContrastiveScorer.load,
        "similarity",
        "igdf with the batch's target next states as extra negatives; h = exp(phi^T psi)",
    ),
)
SCORERS.add(
    "igdf-tau-both",
    ScorerEntry(
        "igdf-tau-both",
        _maker("igdf-tau-both"),
        ContrastiveScorer.load,
        "similarity",
        "igdf with a learned temperature and target negatives; h = exp(phi^T psi)",
    ),
)
SCORERS.add(
    "igdf-binary",
    ScorerEntry(
        "igdf-binary",
        _maker("igdf-binary"),
        ContrastiveScorer.load,
        "similarity",
        "the authors' code: binary NCE on unnormalised phi, psi; cosine similarity",
        td_weight=lambda cosine, alpha: torch.exp(alpha * cosine),  # the authors' weighting
    ),
)
