"""The scorer protocol and what every scorer shares: normalisation, MLPs, saving as tensors."""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from dynshift.datasets import Transitions
from dynshift.errors import DynshiftError


@dataclass(frozen=True)
class FitReport:
    """What training a scorer measured.

    Attributes:
        losses: Training loss every 100 updates.
        seconds: Wall time of the fit.
        metrics: Scorer-specific held-out figures (I_NCE for IGDF, accuracies for DARA).
    """

    losses: tuple[float, ...] = ()
    seconds: float = 0.0
    metrics: dict[str, float] = field(default_factory=dict)


class Scorer(Protocol):
    """Scores transitions by how well they follow the target dynamics (higher is closer)."""

    name: str

    def fit(self, target: Transitions, source: Transitions) -> FitReport:
        """Trains on target transitions (positives) against source transitions."""
        ...

    def score(self, data: Transitions) -> np.ndarray:
        """One float per transition."""
        ...

    def save(self, path: Path) -> None:
        """Writes config.json and the weights as tensors (never pickled code)."""
        ...

    def config_dict(self) -> dict[str, Any]:
        """Every setting, for provenance."""
        ...


@dataclass(frozen=True)
class Normaliser:
    """Per-dimension state mean and std over target and source states."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, *states: np.ndarray, block: int = 65536) -> Normaliser:
        """Mean and std over all rows, in blocks: no temporary the size of the data."""
        n = sum(len(x) for x in states)
        total = sum(
            x[i : i + block].sum(axis=0, dtype=np.float64)
            for x in states
            for i in range(0, len(x), block)
        )
        mean = total / n
        square = sum(
            ((x[i : i + block] - mean) ** 2).sum(axis=0)
            for x in states
            for i in range(0, len(x), block)
        )
        return cls(mean.astype(np.float32), np.sqrt(square / n).astype(np.float32) + 1e-6)

    def tensors(self) -> dict[str, torch.Tensor]:
        return {"state_mean": torch.from_numpy(self.mean), "state_std": torch.from_numpy(self.std)}

    @classmethod
    def from_tensors(cls, tensors: dict[str, torch.Tensor]) -> Normaliser:
        return cls(tensors["state_mean"].numpy(), tensors["state_std"].numpy())


def mlp(inputs: int, hidden: tuple[int, ...], outputs: int) -> torch.nn.Sequential:
    layers: list[torch.nn.Module] = []
    for width in hidden:
        layers += [torch.nn.Linear(inputs, width), torch.nn.ReLU()]
        inputs = width
    layers.append(torch.nn.Linear(inputs, outputs))
    return torch.nn.Sequential(*layers)


def check_data(target: Transitions, source: Transitions) -> None:
    """Clear errors for the inputs a scorer cannot learn from."""
    for name, data in (("target", target), ("source", source)):
        if len(data) == 0:
            raise DynshiftError(f"the {name} dataset is empty")
        for field_name in ("observations", "actions", "next_observations", "rewards"):
            if not np.isfinite(getattr(data, field_name)).all():
                raise DynshiftError(f"the {name} dataset has NaN or inf in {field_name}")
    if target.observations.shape[1] != source.observations.shape[1]:
        raise DynshiftError(
            f"observation sizes differ: target {target.observations.shape[1]}, "
            f"source {source.observations.shape[1]}"
        )
    if target.actions.shape[1] != source.actions.shape[1]:
        raise DynshiftError(
            f"action sizes differ: target {target.actions.shape[1]}, "
            f"source {source.actions.shape[1]}"
        )


def write_model(path: Path, config: dict[str, Any], tensors: dict[str, torch.Tensor]) -> None:
    path.mkdir(parents=True, exist_ok=True)
    (path / "config.json").write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
    torch.save({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, path / "weights.pt")


def read_config(path: Path) -> dict[str, Any]:
    try:
        return json.loads((path / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise DynshiftError(f"cannot read a scorer from {path}: {exc}") from None


def prefixed(tensors: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    """The entries of one network in a flat state dict saved as ``<prefix>.<name>``."""
    start = len(prefix) + 1
    return {k[start:]: v for k, v in tensors.items() if k.startswith(prefix + ".")}


def read_tensors(path: Path) -> dict[str, torch.Tensor]:
    """Loads tensors only: `weights_only` refuses anything that is not plain data."""
    return torch.load(path / "weights.pt", map_location="cpu", weights_only=True)


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Runs a training block with `n` torch threads and denormal floats flushed to zero.

    Small-batch updates are fastest on one thread (hand-offs cost more than a 128-row matmul
    saves), and tiny gradients late in training produce denormals that make CPU float math
    several times slower (measured: 6.6 against 2.6 ms per IGDF update on Hopper data).
    """
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)
        torch.set_num_threads(old)


def seeded_generator(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def as_tensor(x: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))


class TorchScorer:
    """What the trained scorers share: the state normaliser and training under
    `torch_threads`. Subclasses define `config` (with `train_threads`) and `_fit`."""

    config: Any

    def _set_norm(self, norm: Normaliser) -> None:
        self.norm = norm
        self._mean, self._std = as_tensor(norm.mean), as_tensor(norm.std)

    def fit(self, target: Transitions, source: Transitions) -> FitReport:
        check_data(target, source)
        with torch_threads(self.config.train_threads):
            return self._fit(target, source)
