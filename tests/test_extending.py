"""The recipes of docs/extending.md: every kind of registry entry added from outside.

Each is registered from this test module only (the one-file change the page describes) and
then used through the real CLI on real files, so the registries are the only place the CLI,
the errors and the help read names from.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import minari
import numpy as np
import pytest
import torch
from click.testing import CliRunner

from dynshift.cli import main
from dynshift.core.text import format_number
from dynshift.core.transitions import Transitions
from dynshift.data.fast_writer import StepInfos
from dynshift.data.qualities import QUALITIES, Collected, Quality
from dynshift.data.rollouts import rollout
from dynshift.envs.kinds import KINDS, ShiftKind
from dynshift.envs.mjcf import Change, effective, find_named, set_attr
from dynshift.filtering.layouts import LAYOUTS, Curated, Layout
from dynshift.offline.methods import METHODS, Batch, Method, Sampler
from dynshift.scoring import SCORERS, FitReport, ScorerEntry
from dynshift.scoring.base import check_data, read_config, write_model
from tests.helpers import write_random


class LinearModelScorer:
    """Score = -squared error of s' under a least-squares linear model fitted on the target."""

    name = "test-linear"
    held_out: Transitions | None = None

    def __init__(self, ridge: float = 1e-3) -> None:
        self.ridge = ridge
        self.weights: np.ndarray | None = None

    @staticmethod
    def _features(data: Transitions) -> np.ndarray:
        return np.hstack([data.observations, data.actions, np.ones((len(data), 1))])

    def fit(self, target: Transitions, source: Transitions) -> FitReport:
        check_data(target, source)
        x = self._features(target)
        gram = x.T @ x + self.ridge * np.eye(x.shape[1])
        self.weights = np.linalg.solve(gram, x.T @ target.next_observations)
        return FitReport()

    def score(self, data: Transitions) -> np.ndarray:
        assert self.weights is not None
        error = data.next_observations - self._features(data) @ self.weights
        return -(error**2).sum(axis=1)

    def config_dict(self) -> dict[str, Any]:
        return {"scorer": self.name, "ridge": self.ridge}

    def save(self, path: Path) -> None:
        assert self.weights is not None
        write_model(Path(path), self.config_dict(), {"weights": torch.from_numpy(self.weights)})

    @classmethod
    def load(cls, path: Path) -> LinearModelScorer:
        scorer = cls(read_config(path)["ridge"])
        tensors = torch.load(Path(path) / "weights.pt", weights_only=True)
        scorer.weights = tensors["weights"].numpy()
        return scorer


def _make_linear(seed: int, settings: Mapping[str, str]) -> LinearModelScorer:
    return LinearModelScorer(float(settings.get("ridge", 1e-3)))


def _source_only(sampler: Sampler) -> Batch:
    assert sampler.source is not None
    rows = sampler.source.rows(sampler.draw(sampler.source, sampler.batch))
    return {**rows, "weight": torch.ones(sampler.batch)}


def _armature(root: Any, op: Any) -> list[Change]:
    joint = find_named(root, "joint", op.target)
    old = effective(root, joint, "armature") or "0"
    return [set_attr(joint, "armature", format_number(float(old) * op.values[0]), old, op.target)]


def _zero_actions(config: Any, run: Any, progress: Any) -> Collected:
    env = run.make_env()
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    return Collected(rollout(env, lambda _obs: zero, config.size, seed=config.seed), {}, "zeros")


def _kept_only(
    source: Transitions, scores: np.ndarray, keep: np.ndarray, xi: float, carried: StepInfos
) -> Curated:
    index = np.flatnonzero(keep)
    data = source.take(index)
    data.timeouts[:] = ~data.terminals  # every kept transition an episode of its own
    return Curated(data, {"igdf_score": scores[index]}, "single-step episodes")


@pytest.fixture
def registered() -> Iterator[None]:
    SCORERS.add(
        "test-linear",
        ScorerEntry(
            "test-linear",
            _make_linear,
            LinearModelScorer.load,
            "similarity",
            "linear dynamics model",
        ),
    )
    METHODS.add("test-source-only", Method("test-source-only", "B source rows", True, _source_only))
    KINDS.add(
        "test-armature",
        ShiftKind("test-armature", "joint", True, (), True, "joint armature", _armature),
    )
    QUALITIES.add("test-zeros", Quality("test-zeros", _zero_actions, lambda c: "zero actions"))
    LAYOUTS.add("test-single", Layout("test-single", _kept_only))
    try:
        yield
    finally:
        QUALITIES.remove("test-zeros")
        LAYOUTS.remove("test-single")
        SCORERS.remove("test-linear")
        METHODS.remove("test-source-only")
        KINDS.remove("test-armature")


@pytest.fixture
def files(tmp_path: Path, minari_root: Path) -> Path:
    write_random("test/hopper/random-v0", "hopper", 600)
    write_random("test/hopper-morph/random-v0", "hopper-morph", 1200)
    return tmp_path


def test_a_registered_scorer_filters_and_reloads(registered: None, files: Path) -> None:
    runner = CliRunner()
    assert "test-linear" in runner.invoke(main, ["filter", "--help"]).stdout
    args = [
        "filter",
        "--source",
        "test/hopper-morph/random-v0",
        "--target",
        "test/hopper/random-v0",
    ]
    model = files / "linear"
    result = runner.invoke(
        main, [*args, "--scorer", "test-linear", "--output", "test/lin-v0", "--save-model", model]
    )
    assert result.exit_code == 0, result.output
    curated = minari.load_dataset("test/lin-v0")
    assert curated.total_steps == 300
    again = runner.invoke(main, [*args, "--output", "test/lin2-v0", "--load-model", str(model)])
    assert again.exit_code == 0, again.output
    assert minari.load_dataset("test/lin2-v0").total_steps == 300
    SCORERS.remove("test-linear")
    gone = runner.invoke(main, [*args, "--scorer", "test-linear", "--output", "test/lin3-v0"])
    assert gone.exit_code == 2 and "test-linear" in gone.stderr


def test_a_registered_method_trains_and_compares(registered: None, files: Path) -> None:
    out = files / "run"
    args = [
        "train",
        "--target",
        "test/hopper/random-v0",
        "--source",
        "test/hopper-morph/random-v0",
        "--method",
        "test-source-only",
        "--steps",
        "20",
        "--eval-every",
        "10",
        "--eval-episodes",
        "1",
        "--iql",
        "hidden=16,16",
        "--iql",
        "batch=16",
        "--out",
        str(out),
    ]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    assert json.loads((out / "run.json").read_text())["method"] == "test-source-only"
    table = CliRunner().invoke(main, ["compare", str(out)]).stdout
    assert "test-source-only" in table
    no_source = CliRunner().invoke(main, [*args[:3], *args[5:-1], str(files / "other")])
    assert no_source.exit_code == 2 and "needs --source" in no_source.stderr


def test_a_registered_shift_kind_patches_and_verifies(registered: None, tmp_path: Path) -> None:
    out = tmp_path / "armature"
    result = CliRunner().invoke(
        main,
        ["make-env", "hopper", "--shift", "test-armature:foot_joint=50x", "--out", str(out)],
    )
    assert result.exit_code == 0, result.output
    assert 'armature="50"' in (out / "model.xml").read_text()
    assert "armature" in result.stdout  # the diff and the compiled consequences show it
    bad = CliRunner().invoke(main, ["make-env", "hopper", "--shift", "test-armature:foot_joint=2"])
    assert bad.exit_code == 2 and "only takes a multiplier" in bad.stderr


def test_a_registered_quality_is_collected(registered: None, minari_root: Path, tmp_path: Path):
    args = ["collect", "--env", "hopper-mass", "--quality", "test-zeros", "--size", "50"]
    result = CliRunner().invoke(
        main, [*args, "--dataset-id", "test/zeros-v0", "--workdir", str(tmp_path / "w")]
    )
    assert result.exit_code == 0, result.output
    dataset = minari.load_dataset("test/zeros-v0")
    assert dataset.total_steps == 50 and "zero actions" in dataset.storage.metadata["description"]
    assert all((ep.actions == 0).all() for ep in dataset.iterate_episodes())


def test_a_registered_layout_writes_the_curated_dataset(registered: None, files: Path) -> None:
    args = [
        "filter",
        "--source",
        "test/hopper-morph/random-v0",
        "--target",
        "test/hopper/random-v0",
    ]
    result = CliRunner().invoke(
        main, [*args, "--scorer", "random", "--mode", "test-single", "--output", "test/single-v0"]
    )
    assert result.exit_code == 0, result.output
    curated = minari.load_dataset("test/single-v0")
    assert curated.total_steps == curated.total_episodes == 300
