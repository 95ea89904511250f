"""DARA's dynamics-gap estimate from two domain classifiers (Liu et al., ICLR 2022).

q(target | s, a, s') and q(target | s, a) are trained to tell target from source transitions.
Their logit difference estimates log P_tar(s' | s, a) - log P_src(s' | s, a); the score is that
difference clipped to [-clip, clip], so higher means closer to the target dynamics.
"""

from __future__ import annotations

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


@dataclass(frozen=True)
class DaraConfig:
    """Every setting of the DARA classifiers.

    Attributes:
        hidden: Hidden layers of both classifiers (DARA: 3 x 256).
        updates: Adam updates.
        lr: Adam step size.
        batch: Transitions per domain per update (balanced batches).
        clip: Bound of the reward correction delta.
        seed: Seeds initialisation and batches.
        score_batch: Transitions per forward pass when scoring (4096 keeps activations in
            cache: measured twice as fast as 65536).
        train_threads: Torch threads while training (scoring uses the process default).
    """

    hidden: tuple[int, ...] = (256, 256, 256)
    updates: int = 7000
    lr: float = 3e-4
    batch: int = 128
    clip: float = 10.0
    seed: int = 0
    score_batch: int = 4096
    train_threads: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))


class DaraScorer(TorchScorer):
    """Two classifiers; the score is the clipped logit difference delta."""

    name = "dara"

    def __init__(
        self, config: DaraConfig, obs_dim: int | None = None, act_dim: int | None = None
    ) -> None:
        self.config = config
        self.sas: torch.nn.Module | None = None
        self.sa: torch.nn.Module | None = None
        self.metrics: dict[str, float] = {}
        if obs_dim is not None and act_dim is not None:
            self._build(obs_dim, act_dim)

    def _build(self, obs_dim: int, act_dim: int) -> None:
        torch.manual_seed(self.config.seed)
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.sas = mlp(2 * obs_dim + act_dim, self.config.hidden, 1)
        self.sa = mlp(obs_dim + act_dim, self.config.hidden, 1)

    def _logits(
        self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        s, s_next = (s - self._mean) / self._std, (s_next - self._mean) / self._std
        sa = torch.cat([s, a], dim=1)
        return self.sas(torch.cat([sa, s_next], dim=1))[:, 0], self.sa(sa)[:, 0]

    def _fit(self, target: Transitions, source: Transitions) -> FitReport:
        cfg = self.config
        start = time.perf_counter()
        self._build(target.observations.shape[1], target.actions.shape[1])
        self._set_norm(Normaliser.fit(target.observations, source.observations))
        gen = seeded_generator(cfg.seed)
        domains = [
            tuple(
                as_tensor(getattr(d, f)) for f in ("observations", "actions", "next_observations")
            )
            for d in (target, source)
        ]
        labels = torch.cat([torch.ones(cfg.batch), torch.zeros(cfg.batch)])
        params = [*self.sas.parameters(), *self.sa.parameters()]
        optimiser = torch.optim.Adam(params, lr=cfg.lr)
        losses = []
        for update in range(cfg.updates):
            batch = []
            for s, a, s_next in domains:
                rows = torch.randint(len(s), (cfg.batch,), generator=gen)
                batch.append((s[rows], a[rows], s_next[rows]))
            s, a, s_next = (torch.cat(parts) for parts in zip(*batch, strict=True))
            logit_sas, logit_sa = self._logits(s, a, s_next)
            loss = F.binary_cross_entropy_with_logits(
                logit_sas, labels
            ) + F.binary_cross_entropy_with_logits(logit_sa, labels)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            if update % 100 == 0:
                losses.append(loss.item())
        return FitReport(tuple(losses), time.perf_counter() - start, {})

    @torch.inference_mode()
    def score(self, data: Transitions) -> np.ndarray:
        if self.sas is None:
            raise DynshiftError("the scorer is not trained; fit it or load a saved one")
        out = np.empty(len(data), dtype=np.float64)
        for lo in range(0, len(data), self.config.score_batch):
            hi = min(lo + self.config.score_batch, len(data))
            logit_sas, logit_sa = self._logits(
                as_tensor(data.observations[lo:hi]),
                as_tensor(data.actions[lo:hi]),
                as_tensor(data.next_observations[lo:hi]),
            )
            out[lo:hi] = torch.clamp(
                logit_sas - logit_sa, -self.config.clip, self.config.clip
            ).numpy()
        return out

    def config_dict(self) -> dict[str, Any]:
        return {"scorer": self.name, **asdict(self.config)}

    def save(self, path: Path) -> None:
        tensors = {f"sas.{k}": v for k, v in self.sas.state_dict().items()}
        tensors |= {f"sa.{k}": v for k, v in self.sa.state_dict().items()}
        tensors |= self.norm.tensors()
        write_model(
            Path(path),
            {**self.config_dict(), "obs_dim": self.obs_dim, "act_dim": self.act_dim},
            tensors,
        )

    @classmethod
    def load(cls, path: Path) -> DaraScorer:
        raw = read_config(path)
        fields = {k: raw[k] for k in DaraConfig.__dataclass_fields__ if k in raw}
        scorer = cls(DaraConfig(**fields), raw["obs_dim"], raw["act_dim"])
        tensors = read_tensors(path)
        scorer.sas.load_state_dict(prefixed(tensors, "sas"))
        scorer.sa.load_state_dict(prefixed(tensors, "sa"))
        scorer._set_norm(Normaliser.from_tensors(tensors))
        return scorer
