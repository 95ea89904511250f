"""`dynshift filter`: keep the top xi of source transitions by score, as a curated dataset.

Two layouts of the result:

* ``segments`` (default): every maximal run of consecutive kept transitions becomes an episode.
  Its last step is a truncation unless the original step terminated, so any Minari or
  D4RL-style loader reads the result as ordinary transitions.
* ``annotate``: every source episode is kept whole, with ``keep`` and ``igdf_score`` per step.

Both carry the per-step score in the infos (``igdf_score``), which training uses for the TD
weighting.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dynshift import datasets
from dynshift.datasets import DatasetInfo, Transitions
from dynshift.errors import DynshiftError
from dynshift.scoring import DEFAULT_SCORER, Scorer, load_scorer, make_scorer
from dynshift.scoring.base import check_data

MODES = ("segments", "annotate")
SCORE_KEY, KEEP_KEY = "igdf_score", "keep"


def check_xi(xi: float) -> None:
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


@dataclass(frozen=True)
class FilterOutcome:
    """Everything a filter run produced, for the CLI, the report and tests."""

    dataset: Any
    scorer: Scorer
    scores: np.ndarray
    keep: np.ndarray
    threshold: float
    target_scores: np.ndarray
    source: Transitions
    metadata: dict[str, Any]


def _fit_or_load(
    name: str,
    load_model: Path | None,
    seed: int,
    target: Transitions,
    source: Transitions,
    overrides: dict[str, str],
) -> tuple[Scorer, dict[str, Any]]:
    if load_model is not None:
        scorer = load_scorer(load_model)
        check_data(target, source)
        return scorer, {"loaded_from": str(load_model)}
    scorer = make_scorer(name, seed=seed, overrides=overrides)
    report = scorer.fit(target, source)
    return scorer, {
        "fit_seconds": report.seconds,
        "losses_every_100": list(report.losses),
        **report.metrics,
    }


def filter_datasets(
    source_id: str,
    target_id: str,
    xi: float,
    output_id: str,
    scorer: str = DEFAULT_SCORER,
    mode: str = "segments",
    save_model: Path | None = None,
    load_model: Path | None = None,
    seed: int = 0,
    force: bool = False,
    overrides: dict[str, str] | None = None,
) -> FilterOutcome:
    """Scores every source transition and writes the curated dataset `output_id`.

    Every check that can fail (xi, mode, ids, spaces, NaN) runs before any training.
    """
    check_xi(xi)
    make_scorer(scorer, seed=seed, overrides=overrides)  # unknown scorer or setting: fail now
    if mode not in MODES:
        raise DynshiftError(f"unknown mode {mode!r}; valid modes: {', '.join(MODES)}")
    if save_model is not None and load_model is not None:
        raise DynshiftError("give --save-model or --load-model, not both")
    datasets.check_new_dataset(output_id, force)
    if save_model is not None and Path(save_model).exists() and not force:
        raise DynshiftError(f"{save_model} exists; pass --force to replace it")
    clock = time.perf_counter()
    source_ds, target_ds = datasets.load(source_id), datasets.load(target_id)
    source, target = datasets.read_transitions(source_ds), datasets.read_transitions(target_ds)
    seconds = {"read": time.perf_counter() - clock}
    check_data(target, source)
    clock = time.perf_counter()
    model, fit_info = _fit_or_load(scorer, load_model, seed, target, source, overrides or {})
    seconds["fit"] = time.perf_counter() - clock
    clock = time.perf_counter()
    scores = model.score(source)
    seconds["score"] = time.perf_counter() - clock
    held_out = getattr(model, "held_out", None)
    target_scores = model.score(held_out if held_out is not None else target)
    keep, threshold = select_top(scores, xi)
    if save_model is not None:
        model.save(Path(save_model))
    metadata = {
        "scorer": model.config_dict(),
        "xi": xi,
        "mode": mode,
        "threshold": threshold,
        "kept": int(keep.sum()),
        "source_transitions": len(source),
        "scores": score_summary(scores),
        "target_scores": score_summary(target_scores),
        "target_scores_on": "held-out target" if held_out is not None else "all target data",
        "separation_auc": roc_auc(target_scores, scores),
        "fit": fit_info,
        "source": {"id": source_id, "content_sha256": source.content_hash()},
        "target": {"id": target_id, "content_sha256": target.content_hash()},
        "model": str(save_model or load_model) if (save_model or load_model) else None,
        "seed": seed,
        "seconds": seconds,
    }
    clock = time.perf_counter()
    dataset = _write_curated(output_id, source_ds, source, scores, keep, mode, metadata, force)
    seconds["write"] = time.perf_counter() - clock  # after the write: not in its metadata
    return FilterOutcome(dataset, model, scores, keep, threshold, target_scores, source, metadata)


def _write_curated(
    output_id: str,
    source_ds: Any,
    source: Transitions,
    scores: np.ndarray,
    keep: np.ndarray,
    mode: str,
    metadata: dict[str, Any],
    force: bool,
) -> Any:
    if mode == "segments":
        data, index = segments(source, keep)
        infos = {SCORE_KEY: scores[index], KEEP_KEY: np.ones(len(index), dtype=bool)}
        what = f"the top {metadata['xi']:g} of its transitions as episodes of consecutive runs"
    else:
        data, infos = source, {SCORE_KEY: scores, KEEP_KEY: keep}
        what = "every episode whole, with per-step 'keep' and 'igdf_score' infos"
    meta = source_ds.storage.metadata
    info = DatasetInfo(
        env_spec=source_ds.spec.env_spec,
        eval_env_spec=datasets.eval_env_spec(source_ds),
        ref_min_score=meta.get("ref_min_score"),
        ref_max_score=meta.get("ref_max_score"),
        description=(
            f"{source_ds.spec.dataset_id} curated by dynshift filter "
            f"({metadata['scorer']['scorer']}, xi={metadata['xi']:g}): {what}."
        ),
        provenance={"filter": metadata, "source_provenance": datasets.provenance(source_ds)},
        algorithm_name=meta.get("algorithm_name", "unknown"),
    )
    return datasets.write_dataset(output_id, data, info, force=force, step_infos=infos)
