"""What every torch model of dynshift shares: MLPs, the state normaliser, thread settings."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch

from dynshift.core.threads import GOVERNOR

# the nonlinearities an MLP may use between its layers; ReLU unless a config says otherwise
ACTIVATIONS: dict[str, type[torch.nn.Module]] = {"relu": torch.nn.ReLU, "silu": torch.nn.SiLU}


def mlp(
    inputs: int, hidden: tuple[int, ...], outputs: int, activation: str = "relu"
) -> torch.nn.Sequential:
    """Linear layers with `activation` between them (none after the last)."""
    layers: list[torch.nn.Module] = []
    for width in hidden:
        layers += [torch.nn.Linear(inputs, width), ACTIVATIONS[activation]()]
        inputs = width
    layers.append(torch.nn.Linear(inputs, outputs))
    return torch.nn.Sequential(*layers)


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
        mean = np.asarray(total / n)
        square = sum(
            ((x[i : i + block] - mean) ** 2).sum(axis=0)
            for x in states
            for i in range(0, len(x), block)
        )
        return cls(mean.astype(np.float32), np.sqrt(square / n).astype(np.float32) + 1e-6)

    @classmethod
    def identity(cls, states: np.ndarray) -> Normaliser:
        """The normaliser that leaves states of this width as they are."""
        width = states.shape[1]
        return cls(np.zeros(width, dtype=np.float32), np.ones(width, dtype=np.float32))

    def tensors(self) -> dict[str, torch.Tensor]:
        return {"state_mean": torch.from_numpy(self.mean), "state_std": torch.from_numpy(self.std)}

    @classmethod
    def from_tensors(cls, tensors: dict[str, torch.Tensor]) -> Normaliser:
        return cls(tensors["state_mean"].numpy(), tensors["state_std"].numpy())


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
        # the count the thread governor chose, if it started meanwhile (its first choice
        # can fall inside the block), else the one before
        torch.set_num_threads(GOVERNOR.current or old)


def seeded_generator(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def as_tensor(x: np.ndarray) -> torch.Tensor:
    """A float32 tensor sharing memory with `x` where its layout allows."""
    return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))
