"""Minari datasets written from real rollouts, read back, subset, exchanged as D4RL HDF5."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import gymnasium
import h5py
import minari
import numpy as np
import pytest
from click.testing import CliRunner

import dynshift
from dynshift import DynshiftError
from dynshift import data as D
from dynshift.cli import main
from dynshift.core.transitions import FIELDS
from dynshift.data import fast_writer, minari_io
from dynshift.data.rollouts import rollout
from tests.helpers import random_data, step_info, write_random

ID = "dynshift/hopper-morph/random-v0"


@pytest.fixture(autouse=True)
def datasets_root(minari_root: Path) -> Path:
    return minari_root


def make_data(n: int = 2000, preset: str = "hopper-morph", seed: int = 0) -> D.Transitions:
    return random_data(n, preset, seed)


def write(dataset_id: str = ID, data: D.Transitions | None = None) -> minari.MinariDataset:
    return write_random(dataset_id, "hopper-morph", 2000, data=data)


def assert_same(a: D.Transitions, b: D.Transitions) -> None:
    for name in FIELDS:
        np.testing.assert_allclose(
            np.asarray(getattr(a, name), dtype=float),
            np.asarray(getattr(b, name), dtype=float),
            err_msg=name,
        )


def test_rollout_flags_time_limits_as_timeouts_never_terminals() -> None:
    env = dynshift.make_env("hopper", max_episode_steps=50)
    data = rollout(env, lambda obs: np.zeros(3, dtype=np.float32), 400, seed=0)
    assert not data.terminals.any()  # standing still never falls
    assert data.timeouts.sum() == 8 and data.timeouts[49] and data.timeouts[-1]
    np.testing.assert_array_equal(data.next_observations[:49], data.observations[1:50])


def test_write_read_round_trip_with_metadata(datasets_root: Path) -> None:
    data = make_data()
    dataset = write(data=data)
    assert_same(D.read_transitions(minari.load_dataset(ID)), data)
    meta = dataset.storage.metadata
    assert meta["total_steps"] == len(data)
    assert meta["algorithm_name"] == "random" and meta["ref_max_score"] == 3234.3
    prov = D.provenance(dataset)
    assert prov["content_sha256"] == data.content_hash() and "mujoco" in prov["versions"]
    # the platform too: the same seed gives the same numbers only on the same arithmetic
    assert prov["machine"]["cores"] == os.cpu_count() and prov["machine"]["cpu"]
    assert prov["machine"]["torch_threads"] >= 1
    assert D.summary(ID)["shift"] == "geom-size:torso_geom=0.125"
    assert D.summary(ID)["eval_env"] == "Hopper-v5"
    assert [p.name for p in datasets_root.iterdir()] == ["dynshift"]  # no temp folders left


def test_provenance_names_the_commit_of_the_checkout(datasets_root: Path) -> None:
    root = Path(D.__file__).resolve().parents[2]
    if not (root / ".git").exists():
        pytest.skip("dynshift runs from an installed package here, not from a checkout")
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True)
    except FileNotFoundError:
        pytest.skip("no git on this machine")
    if head.returncode != 0:
        pytest.skip(f"git cannot read this checkout: {head.stderr.decode().strip()}")
    commit = D.provenance(write())["versions"]["dynshift_commit"]
    assert commit.removesuffix("+dirty") == head.stdout.decode().strip()


def test_recover_environment_in_a_fresh_process(datasets_root: Path, tmp_path: Path) -> None:
    write()
    code = (
        "import minari, sys\n"
        "env = minari.load_dataset(sys.argv[1]).recover_environment()\n"
        "print(env.unwrapped.model.geom('torso_geom').size[0])\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, ID],
        capture_output=True,
        text=True,
        check=True,
        env={"MINARI_DATASETS_PATH": str(datasets_root), "DYNSHIFT_CACHE": str(tmp_path / "fresh")},
    )
    assert float(out.stdout) == pytest.approx(0.125)


def test_same_seed_same_data() -> None:
    assert make_data(seed=3).content_hash() == make_data(seed=3).content_hash()
    assert make_data(seed=3).content_hash() != make_data(seed=4).content_hash()


@pytest.mark.parametrize(
    "bad", ["hopper.random-v0", "hopper-random", "a b-v0", "x/-v", "t/short-namespace-v0"]
)
def test_ids_minari_rejects_fail_before_work(bad: str) -> None:
    with pytest.raises(DynshiftError, match="dataset id"):
        D.check_new_dataset(bad, force=False)


def test_existing_id_needs_force() -> None:
    write()
    with pytest.raises(DynshiftError, match="exists; pass --force"):
        write()


def test_subset_cuts_as_timeout_and_head_tail() -> None:
    data = make_data(1000)
    before = data.timeouts.copy()
    part = D.subset(data, 100)
    assert len(part) == 100 and part.timeouts[-1] and not part.terminals[-1]
    np.testing.assert_array_equal(data.timeouts, before)  # the source is not modified
    both = D.subset(data, 100, head_tail=True)
    assert len(both) == 200
    np.testing.assert_array_equal(both.observations[100:], data.observations[-100:])
    with pytest.raises(DynshiftError, match="only 1000 transitions"):
        D.subset(data, 600, head_tail=True)


def test_cli_subset_info_export_import_round_trip(tmp_path: Path) -> None:
    write()
    runner = CliRunner()
    result = runner.invoke(
        main,
        [
            "subset",
            ID,
            "--fraction",
            "0.1",
            "--dataset-id",
            "dynshift/hopper-morph/random-10pct-v0",
        ],
    )
    assert result.exit_code == 0, result.output
    info = json.loads(
        runner.invoke(main, ["info", "dynshift/hopper-morph/random-10pct-v0", "--json"]).stdout
    )
    assert info["total_steps"] == 200 and info["provenance"]["subset_of"] == ID
    path = tmp_path / "out.hdf5"
    assert runner.invoke(main, ["export", ID, str(path)]).exit_code == 0
    result = runner.invoke(
        main,
        [
            "import",
            str(path),
            "--env",
            "hopper-morph",
            "--dataset-id",
            "dynshift/hopper-morph/again-v0",
        ],
    )
    assert result.exit_code == 0, result.output
    assert_same(
        D.read_transitions(minari.load_dataset("dynshift/hopper-morph/again-v0")),
        D.read_transitions(minari.load_dataset(ID)),
    )
    text = runner.invoke(main, ["info", ID]).stdout
    assert "2000 steps" in text and "geom-size:torso_geom=0.125" in text


# D4RL's Hopper references (gym v2; d4rl/infos.py REF_MIN_SCORE / REF_MAX_SCORE)
D4RL_HOPPER = (-20.272305, 3234.3)


def test_info_shows_the_d4rl_score_beside_the_datasets_own() -> None:
    own = (100.0, 500.0)  # a weak "expert": the dataset's own scale says 100 far too early
    data = random_data(600)
    write_random("test/hopper/scored-v0", data=data, refs=own)
    returns = data.episode_returns()
    info = json.loads(CliRunner().invoke(main, ["info", "test/hopper/scored-v0", "--json"]).stdout)
    d4rl = 100 * (returns - D4RL_HOPPER[0]) / (D4RL_HOPPER[1] - D4RL_HOPPER[0])
    assert info["d4rl_score"]["mean"] == pytest.approx(d4rl.mean())
    assert info["d4rl_score"]["reference"] == "D4RL's hopper random and expert returns"
    mine = 100 * (returns - own[0]) / (own[1] - own[0])
    assert info["normalised_return"]["mean"] == pytest.approx(mine.mean())
    assert info["normalised_return"]["reference"].startswith("the dataset's own")
    text = CliRunner().invoke(main, ["info", "test/hopper/scored-v0"]).stdout
    assert f"D4RL score {d4rl.mean():.1f}" in text and "-20.2723 / 3234.3" in text


def test_import_without_next_observations_drops_only_episode_ends(tmp_path: Path) -> None:
    data = make_data(500)
    path = tmp_path / "d4rl.hdf5"
    with h5py.File(path, "w") as f:
        for key in D.D4RL_KEYS:
            f[key] = getattr(data, key)
    imported, dropped = D.import_d4rl(path)
    ends = data.terminals | data.timeouts
    assert dropped == ends.sum() and len(imported) == len(data) - dropped
    np.testing.assert_array_equal(imported.observations, data.observations[~ends])
    np.testing.assert_array_equal(imported.next_observations, data.next_observations[~ends])
    assert not imported.terminals.any()


@pytest.mark.parametrize(
    ("key", "message"),
    [("rewards", "missing key(s) rewards"), ("actions", "missing key(s) actions")],
)
def test_import_errors_name_the_key(tmp_path: Path, key: str, message: str) -> None:
    data = make_data(100)
    path = tmp_path / "bad.hdf5"
    with h5py.File(path, "w") as f:
        for k in D.D4RL_KEYS:
            if k != key:
                f[k] = getattr(data, k)
    result = CliRunner().invoke(
        main, ["import", str(path), "--env", "hopper", "--dataset-id", "xx/yy-v0"]
    )
    assert result.exit_code == 2 and message in result.stderr
    with h5py.File(path, "a") as f:
        f[key] = getattr(data, key)[:50]
    result = CliRunner().invoke(
        main, ["import", str(path), "--env", "hopper", "--dataset-id", "xx/yy-v0"]
    )
    assert result.exit_code == 2 and f"{key} has 50 rows" in result.stderr
    assert not D.dataset_exists("xx/yy-v0")


def test_unknown_dataset_is_a_clear_error() -> None:
    result = CliRunner().invoke(main, ["info", "dynshift/none-v0"])
    assert result.exit_code == 2 and "no local dataset 'dynshift/none-v0'" in result.stderr


def test_a_killed_writers_temp_folder_is_cleaned_up(datasets_root: Path) -> None:
    datasets_root.mkdir(parents=True, exist_ok=True)
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    stale = datasets_root / f".dynshift-tmp-{dead}-abc" / "dynshift" / "x-v0" / "data"
    stale.mkdir(parents=True)
    write()
    assert not stale.exists() and minari.list_local_datasets().keys() == {ID}


def test_info_agrees_with_minari_show(datasets_root: Path) -> None:
    write()
    minari_cli = Path(sys.executable).parent / "minari"
    shown = subprocess.run(
        [str(minari_cli), "show", ID],
        capture_output=True,
        text=True,
        check=True,
        env={"MINARI_DATASETS_PATH": str(datasets_root), "COLUMNS": "200"},
    ).stdout
    ours = D.summary(ID)
    assert re.search(rf"Total Steps\s*│\s*{ours['total_steps']}\b", shown)
    assert re.search(rf"Total Episodes\s*│\s*{ours['total_episodes']}\b", shown)
    assert "dynshift/Hopper-morph-v0" in shown and ours["env"] == "dynshift/Hopper-morph-v0"


def test_a_relative_datasets_path_works(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MINARI_DATASETS_PATH", "relative/minari")
    write()
    assert minari.load_dataset(ID).total_steps == 2000


def test_files_read_back_identically_with_minaris_own_reader(monkeypatch) -> None:
    # cross the file-reopening boundaries of both the writer and the reader
    monkeypatch.setattr(fast_writer, "EPISODES_PER_OPEN", 7)
    monkeypatch.setattr(minari_io, "EPISODES_PER_OPEN", 7)
    data = make_data(1500)
    scores = np.random.default_rng(0).random(len(data))
    info = D.DatasetInfo(
        dynshift.make_env("hopper-morph").spec,
        gymnasium.make("Hopper-v5").spec,
        0.0,
        1.0,
        "t",
        {},
        "random",
    )
    D.write_dataset(ID, data, info, step_infos={"igdf_score": scores})
    dataset = minari.load_dataset(ID)
    bounds = data.episode_bounds()
    assert dataset.total_episodes == len(bounds) and dataset.total_steps == len(data)
    for ep, (start, end) in zip(dataset.iterate_episodes(), bounds, strict=True):
        np.testing.assert_array_equal(ep.observations[:-1], data.observations[start:end])
        np.testing.assert_array_equal(ep.observations[-1], data.next_observations[end - 1])
        np.testing.assert_array_equal(ep.actions, data.actions[start:end])
        np.testing.assert_array_equal(ep.rewards, data.rewards[start:end])
        np.testing.assert_array_equal(ep.terminations, data.terminals[start:end])
        assert ep.truncations[-1] == (not data.terminals[end - 1])
        np.testing.assert_array_equal(ep.infos["igdf_score"][1:], scores[start:end])
        assert np.isnan(ep.infos["igdf_score"][0])
    np.testing.assert_array_equal(step_info(dataset, "igdf_score"), scores)
    assert D.read_transitions(dataset).content_hash() == data.content_hash()
    sample = dataset.sample_episodes(3)
    assert len(sample) == 3


def test_export_writes_only_regular_files_and_needs_force_to_replace(tmp_path: Path) -> None:
    write()
    runner = CliRunner()
    path = tmp_path / "out.hdf5"
    assert runner.invoke(main, ["export", ID, str(path)]).exit_code == 0
    again = runner.invoke(main, ["export", ID, str(path)])
    assert again.exit_code == 2 and "pass --force" in again.output
    assert runner.invoke(main, ["export", ID, str(path), "--force"]).exit_code == 0
    link = tmp_path / "link.hdf5"
    link.symlink_to(tmp_path / "elsewhere")
    for target in (link, Path("/dev/null")):  # a symlink, a device: never replaced, even forced
        result = runner.invoke(main, ["export", ID, str(target), "--force"])
        assert result.exit_code == 2 and "not a regular file" in result.output
    assert link.is_symlink() and not (tmp_path / "elsewhere").exists()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ("nan", "observations holds NaN or inf"),
        ("width", "observations have (12,) values per row"),
        ("flat", "observations must be 2-D"),
        ("actions", "actions lie outside"),
        ("strings", "rewards holds"),
    ],
)
def test_import_refuses_arrays_that_do_not_fit_the_env(
    tmp_path: Path, change: str, message: str
) -> None:
    data = make_data(100)
    arrays = {k: getattr(data, k) for k in (*D.D4RL_KEYS, "next_observations")}
    if change == "nan":
        arrays["observations"] = arrays["observations"].copy()
        arrays["observations"][5, 2] = np.nan
    elif change == "width":
        arrays["observations"] = np.zeros((100, 12))
        arrays["next_observations"] = np.zeros((100, 12))
    elif change == "flat":
        arrays["observations"] = np.zeros(100)
    elif change == "actions":
        arrays["actions"] = arrays["actions"] * 3.0
    else:
        arrays["rewards"] = np.array(["x"] * 100, dtype="S1")
    path = tmp_path / "bad.hdf5"
    with h5py.File(path, "w") as f:
        for key, value in arrays.items():
            f[key] = value
    args = ["import", str(path), "--env", "hopper-morph", "--dataset-id", "dynshift/bad/x-v0"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2 and message in result.output, result.output
    assert result.output.count("\n") == 1 and not D.dataset_exists("dynshift/bad/x-v0")


def test_the_commit_is_read_when_dynshift_is_imported() -> None:
    """An output written after the checkout moved on names the code its process started from."""
    code = (
        "import dynshift\n"
        "from dynshift.core.provenance import source_revision\n"
        "print(source_revision.cache_info().currsize)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "1"  # already read: `import dynshift` read it
