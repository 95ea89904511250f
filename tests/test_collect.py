"""SAC collection end to end with tiny budgets: real SB3, real MuJoCo, real Minari files."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import minari
import numpy as np
import pytest
from click.testing import CliRunner

from dynshift import DynshiftError
from dynshift import data as D
from dynshift.cli import main
from dynshift.data.collect import CollectConfig, collect
from dynshift.data.qualities import QUALITIES
from dynshift.data.sac import NumpyActor, SACConfig, SACRun
from tests.helpers import TINY_SAC


@pytest.fixture(scope="module")
def collected(tmp_path_factory: pytest.TempPathFactory) -> dict[str, minari.MinariDataset]:
    root = tmp_path_factory.mktemp("collect")
    mp = pytest.MonkeyPatch()
    mp.setenv("MINARI_DATASETS_PATH", str(root / "minari"))
    mp.setenv("DYNSHIFT_CACHE", str(root / "cache"))
    out = {}
    for quality in QUALITIES:
        config = CollectConfig(
            env="hopper-mass", quality=quality, size=300, medium_fraction=0.05, sac=TINY_SAC
        )
        out[quality] = collect(config, f"test/hopper-mass/{quality}-v0", root / "work")
    out["_root"] = root  # type: ignore[assignment]
    yield out
    mp.undo()


def test_every_quality_loads_with_the_right_size(collected: dict) -> None:
    for quality in QUALITIES:
        dataset = minari.load_dataset(f"test/hopper-mass/{quality}-v0")
        prov = D.provenance(dataset)
        assert prov["quality"] == quality and prov["shift"] == "mass:foot=0.5x"
        expected = {"replay": 400, "medium-replay": prov.get("medium_checkpoint", {}).get("step")}
        assert dataset.total_steps == expected.get(quality, 300)
        meta = dataset.storage.metadata
        assert meta["algorithm_name"].startswith("sb3/SAC") or quality == "random"
        assert meta["ref_min_score"] is not None and meta["ref_max_score"] is not None
        assert prov["d4rl_ref_max_score"] == 3234.3 and "torch" in prov["versions"]
        assert prov["machine"]["cpu"] and prov["machine"]["cores"] >= 1


def test_one_sac_run_serves_every_quality(collected: dict) -> None:
    runs = list((collected["_root"] / "work").iterdir())
    assert len(runs) == 1
    log = (runs[0] / "log.txt").read_text()
    assert log.count("step 200 eval") == 1 and log.count("step 400 eval") == 1


def test_replay_flags_and_medium_expert_order(collected: dict) -> None:
    replay = D.read_transitions(minari.load_dataset("test/hopper-mass/replay-v0"))
    bounds = replay.episode_bounds()
    inner = np.array([e - 1 for _, e in bounds[:-1]])
    assert (replay.terminals[inner] | replay.timeouts[inner]).all()
    assert not (replay.terminals & replay.timeouts).any()
    me = D.read_transitions(minari.load_dataset("test/hopper-mass/medium-expert-v0"))
    medium = D.read_transitions(minari.load_dataset("test/hopper-mass/medium-v0"))
    assert len(me) == 300
    assert me.timeouts[149] or me.terminals[149]  # the medium half ends before the expert half
    np.testing.assert_array_equal(me.observations[:1], medium.observations[:1])


def test_numpy_actor_matches_sb3(collected: dict) -> None:
    from stable_baselines3 import SAC

    run_dir = next((collected["_root"] / "work").iterdir())
    model = SAC.load(run_dir / "checkpoints" / "step_400.zip", device="cpu")
    actor = NumpyActor.from_sac(model)
    obs = np.random.default_rng(0).normal(size=(20, 11))
    expected, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(np.array([actor(o) for o in obs]), expected, atol=1e-5)


def test_same_seed_same_data_and_a_killed_run_resumes_identically(tmp_path: Path) -> None:
    uninterrupted = SACRun(tmp_path / "a", "hopper", "", 1, TINY_SAC)
    uninterrupted.train()
    killed = SACRun(tmp_path / "b", "hopper", "", 1, TINY_SAC)
    code = (
        "import sys; from pathlib import Path; from dynshift.data.sac import SACConfig, SACRun\n"
        "cfg = SACConfig(total_steps=400, learning_starts=100, batch_size=64, eval_every=200,"
        " eval_episodes=1, net_arch=(32, 32))\n"
        "SACRun(Path(sys.argv[1]), 'hopper', '', 1, cfg).train()\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code, str(tmp_path / "b")])
    deadline = time.time() + 120
    while killed.load_state().steps < 200 and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert killed.load_state().steps == 200  # killed in the middle of the second chunk
    killed.train()
    assert "resuming from step 200" in (killed.folder / "log.txt").read_text()
    assert killed.load_state().evals == uninterrupted.load_state().evals
    assert killed.replay(400).content_hash() == uninterrupted.replay(400).content_hash()
    other = SACRun(tmp_path / "c", "hopper", "", 2, TINY_SAC)
    other.train()
    assert other.replay(400).content_hash() != uninterrupted.replay(400).content_hash()


def test_a_longer_budget_goes_on_from_the_finished_shorter_run_exactly(tmp_path: Path) -> None:
    """A 600-step run begins at the end of the finished 400-step run of the same settings and
    ends as a 600-step run from the start does; another seed or setting is not continued."""
    longer = replace(TINY_SAC, total_steps=600)
    shorter = SACRun(tmp_path / "a", "hopper", "", 1, TINY_SAC)
    shorter.train()
    continued = SACRun(tmp_path / "a", "hopper", "", 1, longer)
    found = continued.shorter_run()
    assert found is not None and found.folder == shorter.folder
    assert SACRun(tmp_path / "a", "hopper", "", 2, longer).shorter_run() is None
    assert SACRun(tmp_path / "a", "hopper", "", 1, replace(longer, tau=0.01)).shorter_run() is None
    continued.train()
    assert "resuming from step 400" in (continued.folder / "log.txt").read_text()
    assert json.loads((continued.folder / "run.json").read_text())["extended_from"] == (
        shorter.folder.name
    )
    straight = SACRun(tmp_path / "b", "hopper", "", 1, longer)
    straight.train()
    assert continued.load_state().evals == straight.load_state().evals
    assert continued.replay(600).content_hash() == straight.replay(600).content_hash()
    np.testing.assert_array_equal(
        np.load(continued.states_file(600)), np.load(straight.states_file(600))
    )


def test_a_second_process_on_the_same_run_waits_then_finds_it_done(tmp_path: Path) -> None:
    """Recipe steps or Ray tasks side by side may ask for one SAC run: it trains once."""
    from dynshift.core.files import exclusive_lock

    run = SACRun(tmp_path, "hopper", "", 3, TINY_SAC)
    result: list = []
    with exclusive_lock(run.folder / "train.lock"):  # another trainer holds the run
        waiter = threading.Thread(target=lambda: result.append(run.train()))
        waiter.start()
        waiter.join(timeout=2.0)
        assert waiter.is_alive() and not (run.folder / "log.txt").exists()  # not started
    waiter.join(timeout=120)
    assert result and result[0].steps == TINY_SAC.total_steps
    first = (run.folder / "run.json").stat().st_mtime_ns
    assert run.train().steps == TINY_SAC.total_steps  # done: nothing trains again
    assert (run.folder / "run.json").stat().st_mtime_ns == first


def test_bad_input_fails_before_any_training(tmp_path: Path, minari_root: Path) -> None:
    runner = CliRunner()
    base = [
        "collect",
        "--env",
        "hopper",
        "--quality",
        "medium",
        "--workdir",
        str(tmp_path / "work"),
        "--sac-steps",
        "400",
    ]
    cases = [
        (["--dataset-id", "bad.id-v0"], "cannot contain dots"),
        (["--dataset-id", "xx/no-version"], "malformed"),
        (["--dataset-id", "xx/yy-v0", "--sac", "nope=1"], "unknown SAC setting 'nope'"),
        (["--dataset-id", "xx/yy-v0", "--medium-fraction", "0"], "medium-fraction"),
    ]
    for extra, message in cases:
        result = runner.invoke(main, [*base, *extra])
        assert result.exit_code == 2 and message in result.stderr, result.output
    result = runner.invoke(
        main, ["collect", "--env", "hoper", "--quality", "random", "--dataset-id", "xx/yy-v0"]
    )
    assert result.exit_code == 2 and "valid envs" in result.stderr
    assert not (tmp_path / "work").exists()


def test_cli_collect_random_and_existing_id(tmp_path: Path, minari_root: Path) -> None:
    args = [
        "collect",
        "--env",
        "walker2d-broken",
        "--quality",
        "random",
        "--size",
        "500",
        "--dataset-id",
        "test/walker2d-broken/random-v0",
        "--workdir",
        str(tmp_path / "w"),
    ]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    assert minari.load_dataset("test/walker2d-broken/random-v0").total_steps == 500
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2 and "exists; pass --force" in result.stderr
    assert CliRunner().invoke(main, [*args, "--force"]).exit_code == 0


def test_sac_overrides_are_typed() -> None:
    config = SACConfig().with_overrides(
        {"learning_rate": "1e-3", "net_arch": "64,64", "total_steps": "5000"}
    )
    assert config.learning_rate == 1e-3 and config.net_arch == (64, 64)
    with pytest.raises(DynshiftError, match="not a valid value"):
        SACConfig().with_overrides({"batch_size": "many"})


def test_sac_leaves_no_folders_in_the_system_temp_dir(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import tempfile

    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    SACRun(tmp_path / "work", "hopper", "", 0, TINY_SAC).train()
    assert [p.name for p in temp.iterdir() if p.name.startswith("SB3-")] == []


@pytest.mark.parametrize(
    "setting",
    [
        "learning_rate=nan",
        "learning_rate=-1",
        "tau=0",
        "gamma=1.5",
        "net_arch=0",
        "learning_starts=-5",
    ],
)
def test_bad_sac_settings_fail_before_any_folder_is_made(tmp_path: Path, setting: str) -> None:
    args = ["collect", "--env", "hopper", "--quality", "medium", "--dataset-id", "t/a-v0"]
    result = CliRunner().invoke(
        main, [*args, "--sac", setting, "--workdir", str(tmp_path / "work")]
    )
    assert result.exit_code == 2 and result.output.startswith("error: SAC setting")
    assert result.output.count("\n") == 1 and not (tmp_path / "work").exists()
