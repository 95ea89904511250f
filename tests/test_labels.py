"""Ground-truth dynamics-gap labels on real MuJoCo data: exact, stored, and refused when wrong."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium
import minari
import numpy as np
import pytest
from click.testing import CliRunner

import dynshift
from dynshift import DynshiftError
from dynshift import data as D
from dynshift.cli import main
from dynshift.data.collect import CollectConfig, collect
from dynshift.data.labels import TARGET_NEXT_KEY, label_dataset
from dynshift.data.minari_io import GAP_KEY, read_sim_states, read_step_info
from dynshift.data.sim_state import STATE_KEY, set_state
from tests.helpers import TINY_SAC, step_info, write_random


def _collect(dataset_id: str, env: str, work: Path, **kwargs: Any) -> minari.MinariDataset:
    quality = kwargs.pop("quality", "random")
    seed = int(kwargs.pop("seed", 0))
    config = CollectConfig(env=env, quality=quality, size=300, sac=TINY_SAC, seed=seed, **kwargs)
    return collect(config, dataset_id, work)


def test_a_no_op_shift_has_every_gap_exactly_zero(minari_root: Path, tmp_path: Path) -> None:
    dataset = _collect("test/lab/hopper-v0", "hopper", tmp_path, label_target="hopper")
    data = D.read_transitions(dataset)
    assert data.gaps is not None and np.all(data.gaps == 0.0)
    np.testing.assert_array_equal(step_info(dataset, TARGET_NEXT_KEY), data.next_observations)
    labels = D.provenance(dataset)["labels"]
    assert labels["target_id"] == "dynshift/Hopper-v0" and labels["zero_gap_fraction"] == 1.0


def test_a_label_is_what_a_fresh_target_env_does_from_the_recorded_state(
    minari_root: Path, tmp_path: Path
) -> None:
    dataset = _collect("test/lab/morph-v0", "hopper-morph", tmp_path, label_target="hopper")
    data = D.read_transitions(dataset)
    states = read_sim_states(dataset)
    target_next = step_info(dataset, TARGET_NEXT_KEY)
    assert data.gaps is not None and data.gaps.min() > 0  # the morphology changes every step
    fresh = gymnasium.make("Hopper-v5")
    fresh.reset(seed=123)
    for t in (0, 57, 299):
        set_state(fresh, states.before[t])
        obs, *_ = fresh.step(data.actions[t])
        np.testing.assert_array_equal(obs, target_next[t])
    # and the recorded state is the state of the recorded observation
    source = dynshift.make_env("hopper-morph")
    source.reset(seed=0)
    for t in (0, 150):
        set_state(source, states.before[t])
        np.testing.assert_array_equal(source.unwrapped._get_obs(), data.observations[t])


def test_replay_data_carries_the_states_of_every_sac_step(
    minari_root: Path, tmp_path: Path
) -> None:
    """Two SAC chunks: the states saved per chunk line up with the replay buffer's rows."""
    dataset = _collect("test/lab/replay-v0", "hopper-mass", tmp_path, quality="replay")
    data = D.read_transitions(dataset)
    states = read_sim_states(dataset)
    assert len(states) == len(data) == 400 and data.gaps is None
    env = dynshift.make_env("hopper-mass")
    env.reset(seed=0)
    for t in (0, 199, 200, 399):  # both sides of the chunk boundary
        set_state(env, states.after[t])
        np.testing.assert_array_equal(env.unwrapped._get_obs(), data.next_observations[t])
    (run,) = tmp_path.glob("hopper-mass-seed0-*")
    assert [p.name for p in run.glob("states_*.npy")] == ["states_400.npy"]
    labelled = label_dataset("test/lab/replay-v0", "hopper")
    gaps = D.read_transitions(labelled).gaps
    assert gaps is not None and gaps.min() > 0
    assert D.provenance(labelled)["content_sha256"] == D.provenance(dataset)["content_sha256"]


def test_dynshift_label_gives_the_labels_collect_gives(minari_root: Path, tmp_path: Path) -> None:
    _collect("test/lab/plain-v0", "hopper-morph", tmp_path)
    _collect("test/lab/labelled-v0", "hopper-morph", tmp_path, label_target="hopper")
    assert D.read_transitions(minari.load_dataset("test/lab/plain-v0")).gaps is None
    result = CliRunner().invoke(main, ["label", "test/lab/plain-v0", "--target-env", "hopper"])
    assert result.exit_code == 0, result.output
    assert "labelled test/lab/plain-v0 against dynshift/Hopper-v0" in result.output
    after = minari.load_dataset("test/lab/plain-v0")
    expected = step_info(minari.load_dataset("test/lab/labelled-v0"), GAP_KEY)
    np.testing.assert_array_equal(step_info(after, GAP_KEY), expected)
    assert STATE_KEY in after[0].infos


def test_a_target_with_other_joints_or_spaces_is_refused_and_nothing_written(
    minari_root: Path, tmp_path: Path
) -> None:
    with pytest.raises(DynshiftError, match="observation_space"):
        _collect("test/lab/x-v0", "hopper-morph", tmp_path, label_target="walker2d")
    assert not D.dataset_exists("test/lab/x-v0") and not list(tmp_path.glob("hopper*"))
    _collect("test/lab/y-v0", "hopper-morph", tmp_path)
    before = D.provenance(minari.load_dataset("test/lab/y-v0"))
    result = CliRunner().invoke(main, ["label", "test/lab/y-v0", "--target-env", "halfcheetah"])
    assert result.exit_code == 2 and result.output.count("\n") == 1, result.output
    assert "label target" in result.output
    assert D.provenance(minari.load_dataset("test/lab/y-v0")) == before


def test_a_dataset_without_simulator_states_cannot_be_labelled(minari_root: Path) -> None:
    write_random("test/lab/foreign-v0", "hopper-morph", n=200)
    result = CliRunner().invoke(main, ["label", "test/lab/foreign-v0", "--target-env", "hopper"])
    assert result.exit_code == 2 and "no recorded simulator state" in result.output
    with pytest.raises(DynshiftError, match="--label-shift needs --label-target"):
        CollectConfig(env="hopper", quality="random", label_shift="mass:foot=2x")


def _mixed_source(tmp_path: Path) -> None:
    """A labelled source: half stock Hopper (gap 0), half hopper-morph, scored in Hopper."""
    same = _collect("test/lab/same-v0", "hopper", tmp_path, label_target="hopper")
    other = _collect("test/lab/other-v0", "hopper-morph", tmp_path, label_target="hopper")
    _collect("test/lab/target-v0", "hopper", tmp_path, seed=5)
    parts = [D.read_transitions(same), D.read_transitions(other)]
    info = D.derived_info(
        other, "half stock, half morph", {"labels": D.provenance(other)["labels"]}
    )
    D.write_dataset(
        "test/lab/mixed-v0",
        D.concatenate(parts),
        info,
        step_infos={GAP_KEY: np.concatenate([p.gaps for p in parts])},
    )


def test_the_filter_is_judged_against_the_labels_and_oracle_is_the_ceiling(
    minari_root: Path, tmp_path: Path
) -> None:
    _mixed_source(tmp_path)
    args = ["filter", "--source", "test/lab/mixed-v0", "--target", "test/lab/target-v0"]
    result = CliRunner().invoke(
        main, [*args, "--output", "test/lab/oracle-v0", "--scorer", "oracle", "--xi", "0.5"]
    )
    assert result.exit_code == 0, result.output
    assert "precision 1.000 (random 0.500, oracle 1)" in result.output
    oracle = D.provenance(minari.load_dataset("test/lab/oracle-v0"))["filter"]["labels"]
    assert oracle["kept_mean_gap"] == 0.0 and oracle["source_mean_gap"] > 0
    assert oracle["label_target_is_target_env"] and oracle["spearman_score_vs_negative_gap"] > 0.8
    result = CliRunner().invoke(
        main, [*args, "--output", "test/lab/random-v0", "--scorer", "random", "--xi", "0.5"]
    )
    chance = D.provenance(minari.load_dataset("test/lab/random-v0"))["filter"]["labels"]
    assert 0.4 < chance["precision"] < 0.6 and abs(chance["spearman_score_vs_negative_gap"]) < 0.15


def test_oracle_needs_labels_and_trains_as_a_method(minari_root: Path, tmp_path: Path) -> None:
    from dynshift.offline.iql import IQLConfig
    from dynshift.offline.runner import train
    from dynshift.offline.train import TrainConfig

    _mixed_source(tmp_path)
    result = CliRunner().invoke(
        main,
        [
            *("filter", "--source", "test/lab/target-v0", "--target", "test/lab/same-v0"),
            *("--output", "test/lab/no-v0", "--scorer", "oracle"),
        ],
    )
    assert result.exit_code == 2 and "needs a source with dynamics-gap labels" in result.output
    assert not D.dataset_exists("test/lab/no-v0")
    config = TrainConfig(
        target="test/lab/target-v0",
        source="test/lab/mixed-v0",
        method="oracle",
        xi=0.5,
        eval_every=20,
        eval_episodes=1,
        iql=IQLConfig(steps=20, batch=64),
    )
    record = train(config, tmp_path / "run")
    assert record["method"] == "oracle" and record["scorer"] == "oracle"
    # --scorer and --scorer-model are for igdf's scorer: oracle keeps ranking by the labels
    for bad, given in ({"scorer": "igdf"}, "--scorer igdf"), ({"scorer_model": tmp_path}, "model"):
        with pytest.raises(DynshiftError, match=f"ranks by its own scorer.*{given}"):
            TrainConfig(target="t", source="s", method="oracle", **bad)
    stack = ["train", "--target", "test/lab/target-v0", "--source", "test/lab/mixed-v0"]
    stack += ["--method", "igdf", "--method", "oracle", "--scorer", "random", "--xi", "0.5"]
    stack += ["--steps", "10", "--eval-every", "10", "--eval-episodes", "1", "--iql", "batch=64"]
    result = CliRunner().invoke(main, [*stack, "--out", str(tmp_path / "stack")])
    assert result.exit_code == 0, result.output
    for method, scorer in ("igdf", "random"), ("oracle", "oracle"):
        run = json.loads((tmp_path / "stack" / f"{method}-s0" / "run.json").read_text())
        assert run["scorer"] == scorer


@pytest.mark.parametrize("mode", ["segments", "annotate"])
def test_labels_and_states_survive_curation(minari_root: Path, tmp_path: Path, mode: str) -> None:
    source = _collect("test/lab/morph-v0", "hopper-morph", tmp_path, label_target="hopper")
    _collect("test/lab/target-v0", "hopper", tmp_path, seed=5)
    args = ["filter", "--source", "test/lab/morph-v0", "--target", "test/lab/target-v0"]
    args += ["--output", f"test/lab/{mode}-v0", "--scorer", "random", "--mode", mode]
    result = CliRunner().invoke(main, [*args, "--report", str(tmp_path / "report")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "report" / "score_vs_gap.png").stat().st_size > 0
    curated = D.load(f"test/lab/{mode}-v0")
    kept = read_step_info(curated, "keep").astype(bool)
    rows = np.flatnonzero(kept) if mode == "annotate" else np.arange(len(kept))
    full, states = D.read_transitions(source), read_sim_states(source)
    index = rows if mode == "annotate" else None
    mine = D.read_transitions(curated)
    assert mine.gaps is not None
    if index is None:  # segments: the kept rows in order, matched by their observations
        index = np.array(
            [np.flatnonzero((full.observations == o).all(axis=1))[0] for o in mine.observations]
        )
    np.testing.assert_array_equal(mine.gaps[rows], full.gaps[index])
    np.testing.assert_array_equal(read_sim_states(curated).before[rows], states.before[index])
    np.testing.assert_array_equal(
        read_step_info(curated, TARGET_NEXT_KEY)[rows],
        read_step_info(source, TARGET_NEXT_KEY)[index],
    )
    assert D.provenance(curated)["labels"] == D.provenance(source)["labels"]
