"""`dynshift train`: what an IQL run on target (+ source) data is, scored in the target env.

A run folder holds ``run.json`` (config, datasets and their hashes, final score), ``metrics.csv``
(step, normalised score, losses), ``policy.pt`` (actor state dict and state normaliser, tensors
only), ``curve.png`` and, for methods that train a scorer without ``--scorer-model``, that
scorer.

A run is a sequence of named steps: read the data, prepare the method (scores, normaliser,
sampler), train with periodic evaluation, write the outputs, and the record of it all. This
module holds the steps; `dynshift.offline.runner` trains one run or a stack of them, resumably.
"""

from __future__ import annotations

import csv
import json
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import minari
import numpy as np
import torch
from gymnasium.envs.registration import EnvSpec

from dynshift.core.errors import DynshiftError
from dynshift.core.nets import Normaliser
from dynshift.core.provenance import machine
from dynshift.core.ranges import WEIGHT, check_seed
from dynshift.core.transitions import Transitions
from dynshift.data.minari_io import (
    eval_env_spec,
    load,
    provenance,
    read_transitions,
    versions,
)
from dynshift.filtering.select import check_xi
from dynshift.offline.iql import LEGACY_SETTINGS, GaussianPolicy, IQLConfig, reward_factor
from dynshift.offline.methods import METHODS, Arrays, Method, Sampler, shuffled_scores
from dynshift.scoring import SCORERS, ScorerEntry, load_scorer, make_scorer, scorer_entry
from dynshift.scoring.base import check_data

ProgressHook = Callable[[int, int, float | None], None]  # (step, total, last normalised score)


@dataclass(frozen=True)
class TrainConfig:
    """One offline RL run.

    Attributes:
        target: Target dataset id (its eval env scores the policy).
        method: How each step's batch is drawn from target and source.
        source: Source dataset id (a curated one for igdf-static). Optional for target-only,
            which ignores its data but records it, so that its runs share the task row.
        scorer_model: A scorer saved by `dynshift filter --save-model` (igdf, dara).
        scorer: The scorer to train per run instead of the method's default (igdf: the
            filter's default, dara: dara), of the kind the method needs; oracle always ranks
            by the labels.
        xi: Kept fraction of each step's source sample (igdf).
        alpha: Weight scale of kept source rows in the Q loss (igdf).
        eta: DARA's reward-correction coefficient.
        eval_every: Gradient steps between evaluations.
        eval_episodes: Episodes per evaluation.
        iql: IQL hyper-parameters (steps, seed, ...).
        scorer_settings: Settings of the scorer trained per run, key -> value as text (e.g.
            updates -> 2000); only for a scorer that learns (not oracle or random).
    """

    target: str
    method: str = field(metadata={"choices": METHODS})
    source: str | None = None
    scorer_model: Path | None = None
    scorer: str | None = field(default=None, metadata={"choices": SCORERS})
    xi: float = 0.25
    alpha: float = 1.0
    eta: float = 0.1
    eval_every: int = 5000
    eval_episodes: int = 10
    iql: IQLConfig = field(default_factory=IQLConfig)
    scorer_settings: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        method = METHODS.get(self.method)
        if method.needs_source and not self.source:
            raise DynshiftError(f"method {self.method} needs --source")
        if self.eval_every < 1 or self.eval_episodes < 1:
            raise DynshiftError("--eval-every and --eval-episodes must be >= 1")
        if self.iql.steps < 1:
            raise DynshiftError(f"--steps must be >= 1, got {self.iql.steps}")
        check_seed(self.iql.seed)
        check_xi(self.xi)
        for name in ("alpha", "eta"):
            if not WEIGHT.holds(getattr(self, name)):
                raise DynshiftError(f"--{name} must be {WEIGHT.text()}, got {getattr(self, name)}")
        if method.needs_source and self.source == self.target:
            raise DynshiftError(
                f"--source and --target are the same dataset ({self.target}); method "
                f"{self.method} needs a source from other dynamics"
            )
        replaced = self.scorer not in (None, method.default_scorer)
        if method.fixed_scorer and (replaced or self.scorer_model):
            given = f"--scorer {self.scorer}" if replaced else "--scorer-model"
            raise DynshiftError(
                f"method {self.method} ranks by its own scorer ({method.default_scorer}); "
                f"{given} does not apply to it"
            )
        if self.scorer:
            kind = SCORERS.get(self.scorer).estimates
            if method.scores != kind:
                raise DynshiftError(
                    f"scorer {self.scorer} gives a {kind} score; method {self.method} needs "
                    f"{method.scores or 'no scorer'}"
                )
        if self.scorer_settings:
            self._check_scorer_settings(method.default_scorer)

    def _check_scorer_settings(self, default: str | None) -> None:
        name = trained_scorer(self.method, self.scorer, self.scorer_model)
        if name is None:
            raise DynshiftError(
                f"--scorer-set is for a scorer trained per run; method {self.method} "
                + ("loads --scorer-model" if self.scorer_model else f"trains none ({default})")
            )
        make_scorer(name, overrides=self.scorer_settings)  # an unknown setting: now


def trained_scorer(method: str, scorer: str | None, scorer_model: Path | None) -> str | None:
    """The scorer a run of `method` trains and that learns (so takes settings), or None."""
    name = scorer or METHODS.get(method).default_scorer
    if scorer_model is not None or name is None or not SCORERS.get(name).trains:
        return None
    return name


@dataclass(frozen=True)
class RunData:
    """What a run reads: both datasets, the target's eval env and reference scores."""

    target_ds: minari.MinariDataset
    source_ds: minari.MinariDataset | None
    target: Transitions
    source: Transitions | None  # None when the method does not use it
    eval_spec: EnvSpec
    ref_min: float
    ref_max: float


@dataclass(frozen=True)
class Prepared:
    """The method made ready: the state normaliser and the sampler of every step."""

    norm: Normaliser
    sampler: Sampler
    scorer: str | None = None  # the scorer behind the source scores, if the method uses one
    reward_factor: float = 1.0  # every reward (target and source) was multiplied by it
    reward_rule: str = ""  # how the factor was found


REFERENCE_KEYS = (  # written by `collect` (data.collect.reference_scores)
    "ref_min_score",
    "ref_max_score",
    "ref_max_source",
    "d4rl_ref_min_score",
    "d4rl_ref_max_score",
)


def reference_scores(target_ds: minari.MinariDataset) -> dict[str, Any]:
    """The returns the target's scores are normalised with, and D4RL's, as the dataset has them."""
    meta = target_ds.storage.metadata
    return {
        k: meta[k] if isinstance(meta[k], str) else float(meta[k])
        for k in REFERENCE_KEYS
        if k in meta
    }


def content_hashes(data: RunData) -> dict[str, str | None]:
    """What a run trained on, exactly: a dataset regenerated under its id (another machine's
    SAC gives other transitions from the same seed) is other data."""
    source = data.source.content_hash() if data.source is not None else None
    return {"target": data.target.content_hash(), "source": source}


def read_data(config: TrainConfig, with_source: bool | None = None) -> RunData:
    """Both datasets (a given source id is checked even when the method ignores it).

    `with_source` reads the source's transitions even when this config's method does not use
    them (a stack where another method does); by default the method decides.
    """
    target_ds = load(config.target)
    source_ds = load(config.source) if config.source else None
    wanted = METHODS.get(config.method).needs_source if with_source is None else with_source
    uses_source = source_ds is not None and wanted
    target = read_transitions(target_ds)
    source = read_transitions(source_ds) if uses_source and source_ds is not None else None
    check_data(target, source if source is not None else target)
    spec = eval_env_spec(target_ds) or target_ds.spec.env_spec
    meta = target_ds.storage.metadata
    ref_min, ref_max = meta.get("ref_min_score"), meta.get("ref_max_score")
    if ref_min is None or ref_max is None:
        raise DynshiftError(f"{config.target} has no reference scores to normalise with")
    assert spec is not None
    return RunData(target_ds, source_ds, target, source, spec, ref_min, ref_max)


def source_scores(
    config: TrainConfig, data: RunData, folder: Path
) -> tuple[np.ndarray, ScorerEntry] | None:
    """The scorer estimate the method needs per source row: from a saved scorer or one trained
    (and saved) here, seeded by the run's seed (Algorithm 2: one scorer per run)."""
    method = METHODS.get(config.method)
    if method.scores is None or data.source is None:
        return None
    if config.scorer_model is not None:
        scorer = load_scorer(config.scorer_model)
        entry = scorer_entry(scorer)
        if entry.estimates != method.scores:
            raise DynshiftError(
                f"--scorer-model holds a {entry.name} scorer ({entry.estimates}); method "
                f"{config.method} needs a {method.scores} scorer such as {method.default_scorer}"
            )
    elif (folder / "scorer").exists():  # a resumed run: the scorer it trained before
        scorer = load_scorer(folder / "scorer")
    else:
        name = config.scorer or method.default_scorer
        assert name is not None
        scorer = make_scorer(name, seed=config.iql.seed, overrides=config.scorer_settings)
        scorer.fit(data.target, data.source)
        scorer.save(folder / "scorer")
    return scorer.score(data.source), scorer_entry(scorer)


def prepare(config: TrainConfig, data: RunData, folder: Path) -> Prepared:
    """Scores, the normaliser over target + source states, relabelled and scaled rewards, the
    sampler.

    The reward factor comes from the target's episodes alone (the task's reward scale) and
    multiplies the source's rewards too, so both domains' values stay on one scale.
    """
    method: Method = METHODS.get(config.method)
    target = data.target
    factor, rule = reward_factor(config.iql, target.episode_returns())
    scored = source_scores(config, data, folder)
    scores, entry = scored if scored is not None else (None, None)
    if scores is not None and method.shuffled:
        scores = shuffled_scores(scores, config.iql.seed)
    states = [data.target.observations]
    if data.source is not None and method.needs_source:  # as its solo run: a stack reads the
        states.append(data.source.observations)  # source for all, target-only ignores it
    norm = (
        Normaliser.fit(*states) if config.iql.normalise_states else Normaliser.identity(states[0])
    )
    source = None
    if data.source is not None and method.needs_source:
        rewards = data.source.rewards
        if method.relabel is not None and scores is not None:
            rewards = method.relabel(rewards, scores, config.eta)
        source = Arrays.of(data.source, norm.mean, norm.std, rewards * factor)
    sampler = Sampler(
        config.method,
        Arrays.of(target, norm.mean, norm.std, target.rewards * factor),
        source,
        config.iql.batch,
        config.iql.seed,
        scores=scores,
        xi=config.xi,
        alpha=config.alpha,
        td_weight=entry.td_weight if entry is not None else None,
    )
    return Prepared(norm, sampler, entry.name if entry is not None else None, factor, rule)


def config_of(record: Mapping[str, Any]) -> TrainConfig:
    """The config a run.json's ``config`` holds, to prepare a finished run's method again (a
    record from before the reward scaling and log-std fields existed trained without them)."""
    fields = dict(record)
    fields["iql"] = IQLConfig(**{**LEGACY_SETTINGS, **fields["iql"]})
    fields["scorer_model"] = Path(fields["scorer_model"]) if fields["scorer_model"] else None
    return TrainConfig(**fields)


def prepared_again(record: Mapping[str, Any], saved: Path | None, data: RunData) -> Sampler:
    """A finished run's sampler, prepared again on `data`: with the scorer saved in `saved`
    (so the run's own scores), or, for a method whose scorer learns, one refitted with the
    run's seed in a scratch folder when none is given."""
    config = config_of(record["config"])
    if saved is not None and not (saved / "scorer").exists():
        raise DynshiftError(f"{saved} has no saved scorer to prepare the run with")
    with tempfile.TemporaryDirectory() as scratch:  # a scorer fitted here is not kept
        return prepare(config, data, saved or Path(scratch)).sampler


def run_source_shares(folder: Path, draws: int = 1000) -> dict[str, float]:
    """A finished run's source shares (`Sampler.source_shares`): as its run.json records them,
    or, for a run recorded before they were, measured on its method prepared again (its own
    saved scorer, so the same scores; needs its datasets)."""
    folder = Path(folder)
    record = json.loads((folder / "run.json").read_text())
    if "source_shares" in record:
        return record["source_shares"]
    config = config_of(record["config"])
    trains = trained_scorer(config.method, config.scorer, config.scorer_model)
    if trains and not (folder / "scorer").exists():
        raise DynshiftError(f"{folder} has no saved scorer to measure its source shares with")
    saved = folder if (folder / "scorer").exists() else None
    return prepared_again(record, saved, read_data(config)).source_shares(draws)


def write_metrics(path: Path, rows: list[dict[str, float]]) -> None:
    """The evaluations so far as CSV, one row per evaluation (step, score, return, losses);
    a column that earlier rows lack (a run resumed from an older checkpoint) is blank there."""
    names = list(dict.fromkeys(key for row in rows for key in row))
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=names)
        writer.writeheader()
        writer.writerows(rows)


def write_outputs(
    folder: Path, rows: list[dict[str, float]], actor: GaussianPolicy, norm: Normaliser
) -> None:
    """metrics.csv, policy.pt (tensors only) and curve.png."""
    write_metrics(folder / "metrics.csv", rows)
    torch.save(
        {**{f"actor.{k}": v for k, v in actor.state_dict().items()}, **norm.tensors()},
        folder / "policy.pt",
    )
    write_curve(folder / "curve.png", rows)


def write_curve(path: Path, rows: list[dict[str, float]]) -> None:
    """The run's normalised score at every evaluation so far, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot([r["step"] for r in rows], [r["normalised_score"] for r in rows], marker="o")
    ax.set_xlabel("gradient step")
    ax.set_ylabel("normalised score (target env)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def task_source(config: TrainConfig, source_ds: minari.MinariDataset | None) -> str | None:
    """The source id of the task row: for igdf-static, the dataset the curated one came from.

    A curated source is a view of the original one, so its runs belong in the same row as the
    other methods' (the run's own `source.id` still names the curated dataset).
    """
    if config.method == "igdf-static" and source_ds is not None:
        origin = provenance(source_ds).get("filter", {}).get("source", {}).get("id")
        return origin or config.source
    return config.source


def run_record(
    config: TrainConfig,
    data: RunData,
    prepared: Prepared,
    rows: list[dict[str, float]],
    seconds: float,
    steps_timed: int,
    hashes: Mapping[str, str | None] | None = None,
) -> dict[str, Any]:
    """The content of run.json; `steps_timed` steps took `seconds` (a resumed run: fewer).
    `hashes`: the data's `content_hashes`, if the caller has them (hashing 1e6 rows again per
    run of a stack is a second of work each)."""
    hashes = hashes or content_hashes(data)
    return {
        "config": {**asdict(config), "scorer_model": str(config.scorer_model or "")},
        "task": f"{task_source(config, data.source_ds) or '-'} -> {config.target}",
        "method": config.method,
        "scorer": prepared.scorer,
        "seed": config.iql.seed,
        "eval_env": data.eval_spec.id,
        "final_normalised_score": rows[-1]["normalised_score"],
        "reference_scores": reference_scores(data.target_ds),
        "target": {"id": config.target, "content_sha256": hashes["target"]},
        "source": {
            "id": config.source,
            "used": data.source is not None,
            "content_sha256": hashes["source"],
        },
        # how much of the data IQL saw came from the source (rows; Q-loss weight)
        "source_shares": prepared.sampler.source_shares(),
        "reward_factor": prepared.reward_factor,
        "reward_rule": prepared.reward_rule,
        "steps_per_second": steps_timed / seconds if seconds > 0 else None,
        "versions": versions(),
        "machine": machine(),
    }
