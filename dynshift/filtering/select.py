"""Selection by score and the statistics of a selection (pure NumPy, no I/O)."""

from __future__ import annotations

import numpy as np

from dynshift.core.errors import DynshiftError
from dynshift.core.transitions import Transitions


def check_xi(xi: float) -> None:
    """xi is a fraction of the source: (0, 1]."""
    if not (np.isfinite(xi) and 0 < xi <= 1):
        raise DynshiftError(f"xi must be in (0, 1], got {xi}")


def select_top(scores: np.ndarray, xi: float) -> tuple[np.ndarray, float]:
    """The keep mask of the top `xi` of `scores` and the lowest kept score.

    Exactly max(1, round(xi * n)) transitions are kept; ties are broken by position (the
    earlier transition first), so the selection is deterministic.
    """
    check_xi(xi)
    n_keep = max(1, round(xi * len(scores)))
    order = np.lexsort((np.arange(len(scores)), -scores))
    keep = np.zeros(len(scores), dtype=bool)
    keep[order[:n_keep]] = True
    return keep, float(scores[order[n_keep - 1]])


def segments(data: Transitions, keep: np.ndarray) -> tuple[Transitions, np.ndarray]:
    """The kept transitions, each maximal consecutive run an episode; returns their indices."""
    index = np.flatnonzero(keep)
    part = data.take(index)
    contiguous = np.append(index[1:] == index[:-1] + 1, False)
    episode_end = (data.terminals | data.timeouts)[index]
    part.timeouts[:] = (~contiguous | episode_end) & ~part.terminals
    return part, index


def score_summary(scores: np.ndarray) -> dict[str, float]:
    """Mean, spread and quantiles of scores, for metadata and the report."""
    q = np.quantile(scores, [0.05, 0.25, 0.5, 0.75, 0.95])
    return {
        "mean": float(scores.mean()),
        "std": float(scores.std()),
        "min": float(scores.min()),
        "max": float(scores.max()),
        "q05": float(q[0]),
        "q25": float(q[1]),
        "median": float(q[2]),
        "q75": float(q[3]),
        "q95": float(q[4]),
    }


def roc_auc(positive: np.ndarray, negative: np.ndarray) -> float:
    """P(a random positive scores above a random negative), ties counting half."""
    _, inverse, counts = np.unique(
        np.concatenate([positive, negative]), return_inverse=True, return_counts=True
    )
    ends = np.cumsum(counts)
    ranks = ((ends - counts + 1 + ends) / 2)[inverse]  # average rank of tied values
    n_pos, n_neg = len(positive), len(negative)
    return float((ranks[:n_pos].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))
