"""`Transitions`: the flat arrays every stage after collection reads and writes."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from dynshift.core.errors import DynshiftError

FIELDS = ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts")


@dataclass(frozen=True)
class Transitions:
    """Flat transition arrays in episode order, the layout offline RL code trains on.

    Attributes:
        observations: (N, obs_dim) states s.
        actions: (N, act_dim) actions as the agent chose them (clean, before any action noise).
        rewards: (N,) rewards.
        next_observations: (N, obs_dim) states s'.
        terminals: (N,) True where the MDP ended (never set by a time limit).
        timeouts: (N,) True where the episode was cut without ending: a time limit or the end
            of the recorded data.
        gaps: (N,) ground-truth dynamics gap of each transition to a target env, when the data
            carries labels (`dynshift.data.labels`); not part of `content_hash`.
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    terminals: np.ndarray
    timeouts: np.ndarray
    gaps: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.observations)
        for name in (*FIELDS[1:], "gaps"):
            if getattr(self, name) is not None and len(getattr(self, name)) != n:
                raise DynshiftError(
                    f"{name} has {len(getattr(self, name))} rows, observations has {n}"
                )

    def __len__(self) -> int:
        return len(self.observations)

    def episode_bounds(self) -> list[tuple[int, int]]:
        """[start, end) of each episode; the data's last step always ends one."""
        ends = np.flatnonzero(self.terminals | self.timeouts) + 1
        if len(self) and (len(ends) == 0 or ends[-1] != len(self)):
            ends = np.append(ends, len(self))
        starts = np.concatenate([[0], ends[:-1]])
        return list(zip(starts.tolist(), ends.tolist(), strict=True))

    def episode_returns(self) -> np.ndarray:
        """The return of each episode of `episode_bounds` (a cut last one included)."""
        starts = [start for start, _ in self.episode_bounds()]
        return np.add.reduceat(np.asarray(self.rewards, dtype=np.float64), starts)

    def take(self, index: np.ndarray | slice) -> Transitions:
        gaps = None if self.gaps is None else self.gaps[index].copy()
        return _build([np.asarray(getattr(self, f))[index].copy() for f in FIELDS], gaps)

    def with_gaps(self, gaps: np.ndarray | None) -> Transitions:
        return _build([getattr(self, f) for f in FIELDS], gaps)

    def non_finite(self) -> list[str]:
        """The arrays that hold a NaN or an infinity (what no dataset may be written with)."""
        names = [*FIELDS[:4], "gaps"]
        return [
            name
            for name in names
            if getattr(self, name) is not None and not np.isfinite(getattr(self, name)).all()
        ]

    def content_hash(self) -> str:
        """sha256 of the arrays, so a dataset's use elsewhere can name exactly what it read."""
        digest = hashlib.sha256()
        for name in FIELDS:
            digest.update(np.ascontiguousarray(getattr(self, name)).tobytes())
        return digest.hexdigest()


def concatenate(parts: list[Transitions]) -> Transitions:
    """The parts one after another; gap labels survive only if every part has them."""
    gaps = [p.gaps for p in parts if p.gaps is not None]
    joined = np.concatenate(gaps) if len(gaps) == len(parts) else None
    return _build([np.concatenate([getattr(p, f) for p in parts]) for f in FIELDS], joined)


def _build(arrays: list[np.ndarray], gaps: np.ndarray | None) -> Transitions:
    return Transitions(**dict(zip(FIELDS, arrays, strict=True)), gaps=gaps)
