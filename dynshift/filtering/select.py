"""Selection by score and the statistics of a selection (pure NumPy, no I/O)."""

from __future__ import annotations

from typing import Any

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


def saturation(source_scores: np.ndarray, target_scores: np.ndarray) -> float:
    """The spread of the middle 90% of source scores over the target-source median gap.

    Near 0 the top-xi cut inside the source is decided by differences far smaller than what
    tells the domains apart: the scorer is saturated (`dynshift.filtering.report`). Infinite
    when the medians coincide.
    """
    q05, q95 = np.quantile(source_scores, [0.05, 0.95])
    gap = abs(float(np.median(target_scores)) - float(np.median(source_scores)))
    return float((q95 - q05) / gap) if gap else float("inf")


def roc_auc(positive: np.ndarray, negative: np.ndarray) -> float:
    """P(a random positive scores above a random negative), ties counting half."""
    ranks = average_ranks(np.concatenate([positive, negative]))
    n_pos, n_neg = len(positive), len(negative)
    return float((ranks[:n_pos].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def average_ranks(values: np.ndarray) -> np.ndarray:
    """1-based ranks, tied values sharing their average rank."""
    _, inverse, counts = np.unique(values, return_inverse=True, return_counts=True)
    ends = np.cumsum(counts)
    return ((ends - counts + 1 + ends) / 2)[inverse]


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation (Pearson's on average ranks); NaN if either is constant."""
    ra, rb = average_ranks(a), average_ranks(b)
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def best_rows(gaps: np.ndarray, k: int) -> np.ndarray:
    """The best possible selection of `k` rows by the labels: every row whose gap is at most
    the k-th smallest (ties there all count)."""
    return gaps <= np.partition(gaps, k - 1)[k - 1]


def label_agreement(scores: np.ndarray, gaps: np.ndarray, keep: np.ndarray) -> dict[str, float]:
    """How well a selection follows the ground-truth dynamics gap (`dynshift.data.labels`).

    Precision is the share of kept rows that belong to the best possible selection of the same
    size: rows whose gap is at most the k-th smallest gap (ties there all count, so a source
    half of which has gap 0 is judged against that half). A uniform random selection scores
    about k/n on it, the `oracle` scorer 1.
    """
    best = best_rows(gaps, int(keep.sum()))
    return {
        "spearman_score_vs_negative_gap": spearman(scores, -gaps),
        "precision": float(np.mean(best[keep])),
        "random_precision": float(best.mean()),
        "kept_mean_gap": float(gaps[keep].mean()),
        "source_mean_gap": float(gaps.mean()),
        "kept_over_source_gap": float(gaps[keep].mean() / gaps.mean()) if gaps.mean() else 1.0,
    }


def composition(source: Transitions, keep: np.ndarray, target: Transitions) -> dict[str, Any]:
    """Mean reward and terminal share of the kept rows, the whole source and the target.

    A selection meant to follow the dynamics also changes what offline RL learns from most
    directly: the rewards, and how often a transition ends its episode. A filter that shifts
    them (on the behaviour-matched Hopper foot-mass source the paper's scorer keeps rows with
    less reward and more terminals than the source's, docs/results.md) changes a policy by
    more than the dynamics it keeps.
    """

    def of(rows: Transitions, where: np.ndarray | slice) -> dict[str, float]:
        return {
            "reward": float(rows.rewards[where].mean()),
            "terminal": float(rows.terminals[where].mean()),
        }

    return {
        "kept": of(source, keep),
        "source": of(source, slice(None)),
        "target": of(target, slice(None)),
    }
