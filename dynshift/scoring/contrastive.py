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
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from dynshift.datasets import Transitions
from dynshift.errors import DynshiftError
from dynshift.scoring.base import (
    FitReport,
    Normaliser,
    TorchScorer,
    as_tensor,
    mlp,
    prefixed,
    read_config,
    read_tensors,
    seeded_generator,
    write_model,
)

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

    def __init__(
        self, config: ContrastiveConfig, obs_dim: int | None = None, act_dim: int | None = None
    ) -> None:
        self.config = config
        self.name = config.name
        self.phi: torch.nn.Module | None = None
        self.psi: torch.nn.Module | None = None
        self.norm: Normaliser | None = None
        self.metrics: dict[str, float] = {}
        self.held_out: Transitions | None = None  # target rows kept out of training
        if obs_dim is not None and act_dim is not None:
            self._build(obs_dim, act_dim)

    def _build(self, obs_dim: int, act_dim: int) -> None:
        torch.manual_seed(self.config.seed)
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.phi = mlp(obs_dim + act_dim, self.config.hidden, self.config.dim)
        self.psi = mlp(obs_dim, self.config.hidden, self.config.dim)

    # representations ---------------------------------------------------------------------

    def _encode_sa(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        z = self.phi(torch.cat([(s - self._mean) / self._std, a], dim=1))
        return F.normalize(z, dim=1) if self.config.unit_norm else z

    def _encode_s(self, s: torch.Tensor) -> torch.Tensor:
        z = self.psi((s - self._mean) / self._std)
        return F.normalize(z, dim=1) if self.config.unit_norm else z

    def _logits(
        self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor, negatives: torch.Tensor
    ) -> torch.Tensor:
        """B x K: column 0 the true next state, then the shared source next states."""
        phi = self._encode_sa(s, a)
        positive = (phi * self._encode_s(s_next)).sum(dim=1, keepdim=True)
        return torch.cat([positive, phi @ self._encode_s(negatives).T], dim=1)

    def _loss(self, logits: torch.Tensor) -> torch.Tensor:
        if self.config.objective == "infonce":
            return F.cross_entropy(logits, torch.zeros(len(logits), dtype=torch.long))
        labels = torch.zeros_like(logits)
        labels[:, 0] = 1.0
        return F.binary_cross_entropy_with_logits(logits, labels)

    # protocol ----------------------------------------------------------------------------

    def _fit(self, target: Transitions, source: Transitions) -> FitReport:
        cfg = self.config
        start = time.perf_counter()
        self._build(target.observations.shape[1], target.actions.shape[1])
        self._set_norm(Normaliser.fit(target.observations, source.observations))
        gen = seeded_generator(cfg.seed)
        order = torch.randperm(len(target), generator=gen).numpy()
        n_hold = round(cfg.holdout * len(target)) if len(target) >= 10 else 0
        hold, train = order[:n_hold], order[n_hold:]
        s, a = as_tensor(target.observations[train]), as_tensor(target.actions[train])
        s_next = as_tensor(target.next_observations[train])
        negatives = as_tensor(source.next_observations)
        params = [*self.phi.parameters(), *self.psi.parameters()]
        optimiser = torch.optim.Adam(params, lr=cfg.lr)
        losses = []
        for update in range(cfg.updates):
            rows = torch.randint(len(s), (cfg.batch,), generator=gen)
            neg = torch.randint(len(negatives), (cfg.negatives,), generator=gen)
            loss = self._loss(self._logits(s[rows], a[rows], s_next[rows], negatives[neg]))
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            if update % 100 == 0:
                losses.append(loss.item())
        self.held_out = target.take(hold) if n_hold else None
        if self.held_out is not None:
            self.metrics = self.held_out_metrics(self.held_out, source)
        return FitReport(tuple(losses), time.perf_counter() - start, dict(self.metrics))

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

    @torch.inference_mode()
    def score(self, data: Transitions) -> np.ndarray:
        if self.phi is None:
            raise DynshiftError("the scorer is not trained; fit it or load a saved one")
        out = np.empty(len(data), dtype=np.float64)
        step = self.config.score_batch
        for lo in range(0, len(data), step):
            hi = min(lo + step, len(data))
            phi = self._encode_sa(
                as_tensor(data.observations[lo:hi]), as_tensor(data.actions[lo:hi])
            )
            psi = self._encode_s(as_tensor(data.next_observations[lo:hi]))
            if self.config.unit_norm:
                out[lo:hi] = torch.exp((phi * psi).sum(dim=1)).numpy()
            else:
                out[lo:hi] = F.cosine_similarity(phi, psi, dim=1).numpy()
        return out

    def config_dict(self) -> dict[str, Any]:
        return {"scorer": self.name, **asdict(self.config)}

    def save(self, path: Path) -> None:
        tensors = {f"phi.{k}": v for k, v in self.phi.state_dict().items()}
        tensors |= {f"psi.{k}": v for k, v in self.psi.state_dict().items()}
        tensors |= self.norm.tensors()
        config = {
            **self.config_dict(),
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "metrics": self.metrics,
        }
        write_model(Path(path), config, tensors)

    @classmethod
    def load(cls, path: Path) -> ContrastiveScorer:
        raw = read_config(path)
        fields = {k: raw[k] for k in ContrastiveConfig.__dataclass_fields__ if k in raw}
        scorer = cls(ContrastiveConfig(**fields), raw["obs_dim"], raw["act_dim"])
        tensors = read_tensors(path)
        scorer.phi.load_state_dict(prefixed(tensors, "phi"))
        scorer.psi.load_state_dict(prefixed(tensors, "psi"))
        scorer._set_norm(Normaliser.from_tensors(tensors))
        scorer.metrics = raw.get("metrics", {})
        return scorer
