"""`dynshift filter`: keep the top xi of source transitions by score, as a curated dataset.

The stage runs as named steps, each timed: check the request (before any work), read both
datasets, fit (or load) the scorer, score, select, write the curated dataset in its layout
(`dynshift.filtering.layouts`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import minari
import numpy as np

from dynshift.core.errors import DynshiftError
from dynshift.core.files import check_replaceable, check_writable_dir
from dynshift.core.ranges import SEED, check_seed
from dynshift.core.timing import Phases
from dynshift.core.transitions import Transitions
from dynshift.data.fast_writer import StepInfos
from dynshift.data.labels import TARGET_NEXT_KEY
from dynshift.data.minari_io import (
    GAP_KEY,
    check_new_dataset,
    derived_info,
    load,
    provenance,
    read_sim_states,
    read_step_info,
    read_transitions,
    write_dataset,
)
from dynshift.data.sim_state import STATE_KEY
from dynshift.filtering.layouts import LAYOUTS
from dynshift.filtering.select import (
    check_xi,
    composition,
    label_agreement,
    roc_auc,
    score_summary,
    select_top,
)
from dynshift.scoring import DEFAULT_SCORER, SCORERS, Scorer, load_scorer, make_scorer
from dynshift.scoring.base import check_data


@dataclass(frozen=True)
class FilterConfig:
    """One filter run.

    Attributes:
        source: Source dataset id.
        target: Target dataset id.
        output: Id of the curated dataset.
        xi: Fraction of source transitions to keep, in (0, 1].
        scorer: Which scorer ranks the source transitions.
        mode: Layout of the curated dataset.
        save_model: Save the trained scorer in this folder.
        load_model: Use a saved scorer instead of training one.
        seed: Seeds the scorer's training.
        settings: Scorer settings, key -> value as text (e.g. updates -> 2000).
    """

    source: str
    target: str
    output: str
    xi: float = field(default=0.25)
    scorer: str = field(default=DEFAULT_SCORER, metadata={"choices": SCORERS})
    mode: str = field(default="segments", metadata={"choices": LAYOUTS})
    save_model: Path | None = None
    load_model: Path | None = None
    seed: int = field(default=0, metadata={"range": SEED})
    settings: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_xi(self.xi)
        check_seed(self.seed)
        if self.source == self.target:
            raise DynshiftError(
                f"--source and --target are the same dataset ({self.source}): filtering a "
                "dataset against itself keeps an arbitrary xi of it"
            )
        LAYOUTS.get(self.mode)
        make_scorer(self.scorer, seed=self.seed, overrides=self.settings)  # bad setting: now
        if self.save_model is not None and self.load_model is not None:
            raise DynshiftError("give --save-model or --load-model, not both")


@dataclass(frozen=True)
class FilterOutcome:
    """Everything a filter run produced, for the CLI, the report and tests."""

    dataset: minari.MinariDataset
    scorer: Scorer
    scores: np.ndarray
    keep: np.ndarray
    threshold: float
    target_scores: np.ndarray
    source: Transitions
    metadata: dict[str, Any]


@dataclass(frozen=True)
class Inputs:
    """Both datasets, as Minari handles and as flat transitions."""

    source_ds: minari.MinariDataset
    target_ds: minari.MinariDataset
    source: Transitions
    target: Transitions
    carried: StepInfos


def carried_infos(dataset: minari.MinariDataset, data: Transitions) -> StepInfos:
    """The source's per-step infos a curated set keeps: labels and simulator states."""
    infos: dict[str, Any] = {}
    if data.gaps is not None:
        infos[GAP_KEY] = data.gaps
        target_next = read_step_info(dataset, TARGET_NEXT_KEY)
        if target_next is not None:
            infos[TARGET_NEXT_KEY] = target_next
    if provenance(dataset).get("sim_state"):
        states = read_sim_states(dataset)
        infos[STATE_KEY] = (states.before, states.after)
    return infos


def check_request(config: FilterConfig, force: bool) -> None:
    """Every check that needs no data: the output id and the model path."""
    check_new_dataset(config.output, force)
    if config.save_model is not None:
        check_replaceable(config.save_model, force)
        check_writable_dir(config.save_model)


def read_inputs(config: FilterConfig) -> Inputs:
    """Both datasets, checked for what a scorer cannot learn from."""
    source_ds, target_ds = load(config.source), load(config.target)
    source = read_transitions(source_ds)
    carried = carried_infos(source_ds, source)
    inputs = Inputs(source_ds, target_ds, source, read_transitions(target_ds), carried)
    check_data(inputs.target, inputs.source)
    return inputs


def fit_scorer(config: FilterConfig, inputs: Inputs) -> tuple[Scorer, dict[str, Any]]:
    """The trained scorer (or the loaded one) and what its training measured."""
    if config.load_model is not None:
        return load_scorer(config.load_model), {"loaded_from": str(config.load_model)}
    scorer = make_scorer(config.scorer, seed=config.seed, overrides=config.settings)
    report = scorer.fit(inputs.target, inputs.source)
    return scorer, {
        "fit_seconds": report.seconds,
        "losses_every_100": list(report.losses),
        **report.metrics,
    }


def _metadata(
    config: FilterConfig,
    inputs: Inputs,
    scorer: Scorer,
    scores: np.ndarray,
    target_scores: np.ndarray,
    keep: np.ndarray,
    threshold: float,
    fit_info: dict[str, Any],
) -> dict[str, Any]:
    model = config.save_model or config.load_model
    return {
        "scorer": scorer.config_dict(),
        "xi": config.xi,
        "mode": config.mode,
        "threshold": threshold,
        "kept": int(keep.sum()),
        "source_transitions": len(inputs.source),
        "scores": score_summary(scores),
        "target_scores": score_summary(target_scores),
        "target_scores_on": "held-out target" if scorer.held_out is not None else "all target data",
        "separation_auc": roc_auc(target_scores, scores),
        "labels": _label_metrics(inputs, scores, keep),
        "composition": composition(inputs.source, keep, inputs.target),
        "fit": fit_info,
        "source": {"id": config.source, "content_sha256": inputs.source.content_hash()},
        "target": {"id": config.target, "content_sha256": inputs.target.content_hash()},
        "model": str(Path(model).absolute()) if model else None,
        "seed": config.seed,
    }


def _label_metrics(inputs: Inputs, scores: np.ndarray, keep: np.ndarray) -> dict[str, Any] | None:
    """The selection judged against the source's ground-truth gap labels, if it has them."""
    gaps = inputs.source.gaps
    if gaps is None:
        return None
    labels = provenance(inputs.source_ds).get("labels") or {}
    env = inputs.target_ds.spec.env_spec
    target = (env.id, (env.kwargs or {}).get("shift", "")) if env else None
    return {
        "label_target_id": labels.get("target_id"),
        "label_target_shift": labels.get("target_shift"),
        "label_target_is_target_env": target
        == (labels.get("target_id"), labels.get("target_shift")),
        **label_agreement(scores, gaps, keep),
    }


def write_curated(
    config: FilterConfig,
    inputs: Inputs,
    scores: np.ndarray,
    keep: np.ndarray,
    metadata: dict[str, Any],
    force: bool,
) -> minari.MinariDataset:
    """The curated dataset in the config's layout, with the filter's metadata."""
    curated = LAYOUTS.get(config.mode).build(inputs.source, scores, keep, config.xi, inputs.carried)
    source_prov = provenance(inputs.source_ds)
    info = derived_info(
        inputs.source_ds,
        description=(
            f"{inputs.source_ds.spec.dataset_id} curated by dynshift filter "
            f"({metadata['scorer']['scorer']}, xi={config.xi:g}): {curated.description}."
        ),
        provenance={
            "filter": metadata,
            "source_provenance": source_prov,
            # what the kept steps still carry, where later stages look for it
            "labels": source_prov.get("labels"),
            "sim_state": source_prov.get("sim_state"),
        },
    )
    return write_dataset(config.output, curated.data, info, force=force, step_infos=curated.infos)


def filter_datasets(config: FilterConfig, force: bool = False) -> FilterOutcome:
    """Scores every source transition and writes the curated dataset `config.output`.

    Every check that can fail (xi, mode, ids, spaces, NaN) runs before any training.
    """
    check_request(config, force)
    phases = Phases()
    with phases("read"):
        inputs = read_inputs(config)
    with phases("fit"):
        scorer, fit_info = fit_scorer(config, inputs)
    with phases("score"):
        scores = scorer.score(inputs.source)
    held_out = scorer.held_out
    target_scores = scorer.score(held_out if held_out is not None else inputs.target)
    keep, threshold = select_top(scores, config.xi)
    if config.save_model is not None:
        scorer.save(Path(config.save_model))
    metadata = _metadata(config, inputs, scorer, scores, target_scores, keep, threshold, fit_info)
    metadata["seconds"] = phases.seconds  # the same dict: "write" is added after the write
    with phases("write"):
        dataset = write_curated(config, inputs, scores, keep, metadata, force)
    return FilterOutcome(
        dataset, scorer, scores, keep, threshold, target_scores, inputs.source, metadata
    )
