"""What each method trains on: the batch of every step and the Q-loss weight of each row.

* ``target-only``: B target transitions.
* ``mix`` (the paper's "w/o Aug"): B transitions uniformly from target and all source data.
* ``igdf-static``: ``mix`` with a source curated beforehand by `dynshift filter`.
* ``dara``: ``mix`` with source rewards relabelled r + eta * clip(delta, -10, 10).
* ``igdf`` (Algorithm 1): B/2 target transitions and B/(2 xi) source transitions, of which the
  top xi by the frozen scorer's h are kept and weighted alpha * h in the Q loss.

The scorer is frozen, so h of every source transition is computed once up front; a step's
selection is then a top-k over the sampled rows' precomputed scores, identical to scoring them
on the fly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from dynshift.datasets import Transitions
from dynshift.errors import DynshiftError

METHODS = ("target-only", "mix", "igdf", "igdf-static", "dara")


@dataclass(frozen=True)
class Arrays:
    """Transitions as float32 tensors with IQL's names (states already normalised)."""

    s: torch.Tensor
    a: torch.Tensor
    r: torch.Tensor
    s_next: torch.Tensor
    done: torch.Tensor

    @classmethod
    def of(
        cls, data: Transitions, mean: np.ndarray, std: np.ndarray, rewards: np.ndarray | None = None
    ) -> Arrays:
        def f32(x: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))

        return cls(
            f32((data.observations - mean) / std),
            f32(data.actions),
            f32(data.rewards if rewards is None else rewards),
            f32((data.next_observations - mean) / std),
            f32(data.terminals),
        )

    def __len__(self) -> int:
        return len(self.s)

    def rows(self, index: torch.Tensor) -> dict[str, torch.Tensor]:
        return {
            "s": self.s[index],
            "a": self.a[index],
            "r": self.r[index],
            "s_next": self.s_next[index],
            "done": self.done[index],
        }


def cat(parts: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    return {k: torch.cat([p[k] for p in parts]) for k in parts[0]}


def dara_rewards(
    rewards: np.ndarray, delta: np.ndarray, eta: float = 0.1, clip: float = 10.0
) -> np.ndarray:
    """DARA's relabelled source rewards: r + eta * clip(delta, -clip, clip)."""
    return rewards + eta * np.clip(delta, -clip, clip)


class Sampler:
    """Draws each step's batch for one method (see the module doc)."""

    def __init__(
        self,
        method: str,
        target: Arrays,
        source: Arrays | None,
        batch: int,
        seed: int,
        scores: np.ndarray | None = None,
        xi: float = 0.25,
        alpha: float = 1.0,
    ) -> None:
        if method not in METHODS:
            raise DynshiftError(f"unknown method {method!r}; valid: {', '.join(METHODS)}")
        if method != "target-only" and source is None:
            raise DynshiftError(f"method {method} needs a source dataset")
        if method == "igdf" and scores is None:
            raise DynshiftError("method igdf needs the source scores h")
        if not 0 < xi <= 1:
            raise DynshiftError(f"xi must be in (0, 1], got {xi}")
        self.method, self.target, self.source, self.batch = method, target, source, batch
        self.xi, self.alpha = xi, alpha
        self.scores = None if scores is None else torch.as_tensor(scores, dtype=torch.float32)
        self.gen = torch.Generator().manual_seed(seed)
        self.n_source = round(batch / (2 * xi))
        self.n_keep = round(xi * self.n_source)

    def _draw(self, data: Arrays, n: int) -> torch.Tensor:
        return torch.randint(len(data), (n,), generator=self.gen)

    def sample(self) -> dict[str, torch.Tensor]:
        if self.method == "target-only":
            rows = self.target.rows(self._draw(self.target, self.batch))
            return {**rows, "weight": torch.ones(self.batch)}
        if self.method != "igdf":  # mix, igdf-static, dara: uniform over the union
            n_target, n_all = len(self.target), len(self.target) + len(self.source)
            index = torch.randint(n_all, (self.batch,), generator=self.gen)
            is_target = index < n_target
            parts = [
                self.target.rows(index[is_target]),
                self.source.rows(index[~is_target] - n_target),
            ]
            return {**cat(parts), "weight": torch.ones(self.batch)}
        target = self.target.rows(self._draw(self.target, self.batch // 2))
        candidates = self._draw(self.source, self.n_source)
        h = self.scores[candidates]
        # The top xi by h; stable order, so ties keep the earlier draw.
        top = torch.argsort(h, descending=True, stable=True)[: self.n_keep]
        source = self.source.rows(candidates[top])
        weight = torch.cat([torch.ones(self.batch // 2), self.alpha * h[top]])
        return {**cat([target, source]), "weight": weight, "source_index": candidates[top]}
