"""OTDF: the entropic optimal-transport cost of each source transition against the target set.

Optimal Transport Data Filtering (Lyu et al., ICLR 2025; reference code dmksjfl/OTDF) needs no
training: source rows (s, a, s') are cut into batches of ``batch_fraction`` times the target's
rows (the reference: 1e4 source rows against 1e5 target rows), each batch is
transported onto all target rows by Sinkhorn's algorithm (uniform marginals, cosine cost
1 - cos(x, y) scaled by its maximum, entropic regularisation epsilon = ``epsilon`` times the
scaled cost's standard deviation, ott-jax's default, ``iterations`` log-domain iterations), and
a source row scores minus the cost its mass pays: sum_j P_ij C_ij. The reference reads the
plan's row sums (1 / batch), so the last, smaller batch of a dataset pays more per row; here the
cost is per unit of mass (times the batch's rows), so a row's score does not depend on the size
of the batch it fell in. ``inputs = "raw"`` is the reference's (unnormalised) concatenation;
``"normalised"`` standardises each dimension over target and source first.

A kept row's Q-loss weight is alpha (the reference constrains the policy instead of weighting
the TD loss; a cost is no weight). Cost: batch x target cost entries per Sinkhorn iteration.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dynshift.core.errors import DynshiftError
from dynshift.core.nets import Normaliser, as_tensor, torch_threads
from dynshift.core.ranges import AT_LEAST_ONE, NON_NEGATIVE, POSITIVE, check_ranges
from dynshift.core.transitions import Transitions
from dynshift.scoring.base import FitReport, check_data, read_config, read_tensors, write_model
from dynshift.scoring.registry import SCORERS, ScorerEntry, configured

INPUTS = ("raw", "normalised")


@dataclass(frozen=True)
class OTDFConfig:
    """Settings of the OTDF scorer (defaults: the reference code).

    Attributes:
        inputs: "raw" (the reference) or "normalised" (per-dimension mean and std over target
            and source).
        epsilon: Entropic regularisation, relative to the std of the max-scaled cost matrix.
        iterations: Sinkhorn iterations per batch (the reference: at most 100).
        batch_fraction: Source rows per transport problem, as a fraction of the target's rows
            (the reference: 1e4 of 1e5). The share matters more than the count: all of a
            batch's mass must land on the target, so a batch as large as the target forces its
            rows onto every target row alike (measured on Hopper: precision 0.51 with one
            batch of 2000 rows against 1500 target rows, 0.65 with batches of 150).
        threads: Torch threads while scoring.
        seed: Unused by the method (it is deterministic); kept for provenance like the others.
    """

    inputs: str = "raw"
    epsilon: float = 0.05
    iterations: int = 100
    batch_fraction: float = 0.1
    threads: int = 2
    seed: int = 0

    def __post_init__(self) -> None:
        check_ranges(
            self,
            "scorer",
            {
                "epsilon": POSITIVE,
                **dict.fromkeys(("iterations", "threads"), AT_LEAST_ONE),
                "batch_fraction": POSITIVE,
                "seed": NON_NEGATIVE,
            },
        )
        if self.inputs not in INPUTS:
            raise DynshiftError(f"unknown inputs {self.inputs!r}; valid: {', '.join(INPUTS)}")


def unit_rows(x: torch.Tensor) -> torch.Tensor:
    return x / x.norm(dim=1, keepdim=True).clamp(min=1e-12)


def transported_cost(source: torch.Tensor, target: torch.Tensor, cfg: OTDFConfig) -> torch.Tensor:
    """Each source row's cost per unit of mass under the entropic plan onto `target`.

    Both inputs are unit-length rows; the cosine cost is 1 - source @ target.T. Sinkhorn runs
    on the kernel exp(-C / eps) in float64, each row shifted by its smallest cost (the shift
    cancels in the plan): every row keeps an entry of 1, and no entry falls below
    exp(-1 / eps), which float64 holds for eps down to 1.4e-3 (entries are floored there).
    A matrix-vector product per half-iteration instead of a log-sum-exp: measured about 30x
    faster on 1e4 x 1e4 rows.
    """
    cost = (1.0 - source.double() @ target.double().T).clamp(min=0.0)
    scaled = cost / cost.max().clamp(min=1e-12)
    eps = cfg.epsilon * float(scaled.std().clamp(min=1e-6))
    kernel = torch.exp(-(scaled - scaled.min(dim=1, keepdim=True).values) / eps)
    kernel.clamp_(min=1e-300)
    a = torch.full((len(source),), 1.0 / len(source), dtype=torch.float64)
    b = torch.full((len(target),), 1.0 / len(target), dtype=torch.float64)
    v = torch.ones(len(target), dtype=torch.float64)
    for _ in range(cfg.iterations):
        u = a / (kernel @ v)
        v = b / (kernel.T @ u)
    u = a / (kernel @ v)
    return (len(source) * u * ((kernel * cost) @ v)).float()


class OTDFScorer:
    """Score = minus the transported cosine cost of a row against the whole target set."""

    name = "otdf"
    held_out: Transitions | None = None

    def __init__(self, config: OTDFConfig) -> None:
        self.config = config
        self.target: torch.Tensor | None = None
        self.norm: Normaliser | None = None

    def _rows(self, data: Transitions) -> torch.Tensor:
        s, s_next = data.observations, data.next_observations
        if self.norm is not None:
            s, s_next = (
                (s - self.norm.mean) / self.norm.std,
                (s_next - self.norm.mean) / self.norm.std,
            )
        return unit_rows(as_tensor(np.concatenate([s, data.actions, s_next], axis=1)))

    def fit(self, target: Transitions, source: Transitions) -> FitReport:
        """Keeps the target rows (the method has nothing to learn)."""
        check_data(target, source)
        if self.config.inputs == "normalised":
            self.norm = Normaliser.fit(target.observations, source.observations)
        self.target = self._rows(target)
        return FitReport()

    @torch.inference_mode()
    def score(self, data: Transitions) -> np.ndarray:
        if self.target is None:
            raise DynshiftError("the scorer is not fitted; fit it or load a saved one")
        out = np.empty(len(data), dtype=np.float64)
        step = max(1, round(self.config.batch_fraction * len(self.target)))
        with torch_threads(self.config.threads):
            for lo in range(0, len(data), step):
                rows = self._rows(data.take(slice(lo, lo + step)))
                out[lo : lo + len(rows)] = -transported_cost(rows, self.target, self.config).numpy()
        return out

    def config_dict(self) -> dict[str, Any]:
        return {"scorer": self.name, **asdict(self.config)}

    def save(self, path: Path) -> None:
        if self.target is None:
            raise DynshiftError("the scorer is not fitted; nothing to save")
        tensors = {"target_rows": self.target}
        if self.norm is not None:
            tensors |= self.norm.tensors()
        write_model(Path(path), self.config_dict(), tensors)

    @classmethod
    def load(cls, path: Path) -> OTDFScorer:
        raw = read_config(path)
        names = set(OTDFConfig.__dataclass_fields__)
        scorer = cls(OTDFConfig(**{k: v for k, v in raw.items() if k in names}))
        tensors = read_tensors(Path(path))
        scorer.target = tensors["target_rows"]
        if "state_mean" in tensors:
            scorer.norm = Normaliser.from_tensors(tensors)
        return scorer


def _make(seed: int, settings: Mapping[str, str]) -> OTDFScorer:
    return OTDFScorer(configured(OTDFConfig(seed=seed), settings))


SCORERS.add(
    "otdf",
    ScorerEntry(
        "otdf",
        _make,
        OTDFScorer.load,
        "similarity",
        "OTDF (ICLR 2025): minus each row's entropic optimal-transport cosine cost to the target",
        td_weight=lambda h, alpha: alpha * torch.ones_like(h),
    ),
)
