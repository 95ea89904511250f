"""Stacked IQL runs equal solo runs; killed runs resume to the uninterrupted result."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from dynshift import DynshiftError
from dynshift.cli import main
from dynshift.offline import stacked as stacked_module
from dynshift.offline.iql import IQL, IQLConfig
from dynshift.offline.runner import partial_folder, train_runs
from dynshift.offline.stacked import StackedIQL, load_members, member_state
from dynshift.offline.train import TrainConfig, prepare, read_data
from dynshift.scoring import make_scorer
from tests.helpers import random_data, write_random

TINY = {"hidden": (32, 32), "batch": 32}


@pytest.fixture
def data_root(tmp_path: Path, minari_root: Path) -> Path:
    write_random("test/hopper/random-v0", "hopper", 400, refs=(-20.0, 3000.0))
    write_random("test/hopper-morph/random-v0", "hopper-morph", 800, refs=(-20.0, 3000.0))
    scorer = make_scorer("igdf", overrides={"updates": "20"})
    scorer.fit(random_data(400), random_data(800, "hopper-morph"))
    scorer.save(tmp_path / "scorer")
    return tmp_path


def _config(root: Path, method: str, seed: int, steps: int = 100) -> TrainConfig:
    return TrainConfig(
        target="test/hopper/random-v0",
        source="test/hopper-morph/random-v0",
        method=method,
        scorer_model=root / "scorer" if method == "igdf" else None,
        eval_every=50,
        eval_episodes=1,
        iql=IQLConfig(steps=steps, seed=seed, **TINY),
    )


def test_a_stacked_run_draws_the_solo_batches_and_matches_its_losses(data_root: Path) -> None:
    runs = (("mix", 0), ("igdf", 0), ("balanced", 3), ("bc", 1))
    configs = [_config(data_root, m, s) for m, s in runs]
    data = read_data(configs[0], with_source=True)
    dims = data.target.observations.shape[1], data.target.actions.shape[1]
    solo = [prepare(c, data, data_root / f"solo{k}") for k, c in enumerate(configs)]
    stack = [prepare(c, data, data_root / f"stack{k}") for k, c in enumerate(configs)]
    cloning = [m == "bc" for m, _ in runs]
    solo_models = [IQL(c.iql, *dims, cloning=bc) for c, bc in zip(configs, cloning, strict=True)]
    stacked = StackedIQL([c.iql for c in configs], *dims, cloning=cloning)
    worst = 0.0
    for _ in range(100):
        batches = [p.sampler.sample() for p in stack]
        losses = stacked.update(
            {
                k: torch.stack([b[k] for b in batches])
                for k in ("s", "a", "r", "s_next", "done", "weight")
            }
        )
        for model, prepared, batch, got in zip(solo_models, solo, batches, losses, strict=True):
            expected_batch = prepared.sampler.sample()
            for key, value in expected_batch.items():
                torch.testing.assert_close(batch[key], value, rtol=0, atol=0)
            expected = model.update(expected_batch)
            for key in expected:
                worst = max(worst, abs(got[key] - expected[key]) / max(abs(expected[key]), 1e-6))
    assert worst < 1e-4, worst


def test_the_cli_trains_methods_and_seeds_as_one_stack(data_root: Path) -> None:
    out = data_root / "runs"
    data = ["--target", "test/hopper/random-v0", "--source", "test/hopper-morph/random-v0"]
    budget = ["--steps", "60", "--eval-every", "30", "--eval-episodes", "1"]
    budget += ["--iql", "hidden=32,32", "--iql", "batch=32"]
    stack = ["--method", "mix", "--method", "balanced", "--seeds", "0,1"]
    result = CliRunner().invoke(main, ["train", *data, *stack, *budget, "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == [
        "balanced-s0",
        "balanced-s1",
        "mix-s0",
        "mix-s1",
    ]
    record = json.loads((out / "mix-s1" / "run.json").read_text())
    assert record["seed"] == 1 and record["stack"] == {
        "runs": 4,
        "resumed_from_step": 0,
        "history": [
            {"from": 0, "to": 60, "stack": ["mix-s0", "mix-s1", "balanced-s0", "balanced-s1"]}
        ],
    }
    solo_args = ["train", *data, "--method", "mix", "--seed", "1", *budget]
    solo = CliRunner().invoke(main, [*solo_args, "--out", str(data_root / "solo")])
    assert solo.exit_code == 0, solo.output
    stacked_rows = _rows(out / "mix-s1")
    solo_rows = _rows(data_root / "solo")
    np.testing.assert_allclose(stacked_rows[:, 4:], solo_rows[:, 4:], rtol=1e-4)  # losses


def _rows(folder: Path) -> np.ndarray:
    lines = (folder / "metrics.csv").read_text().splitlines()[1:]
    return np.array([[float(x) for x in line.split(",")] for line in lines])


def test_a_killed_run_resumes_to_the_uninterrupted_result(data_root: Path) -> None:
    cli = "from dynshift.cli import main; main()"
    args = [sys.executable, "-c", cli, "train", "--target", "test/hopper/random-v0"]
    args += ["--source", "test/hopper-morph/random-v0", "--method", "balanced", "--steps", "800"]
    args += ["--eval-every", "100", "--eval-episodes", "1", "--iql", "hidden=32,32"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    whole = subprocess.run([*args, "--out", str(data_root / "whole")], env=env, capture_output=True)
    assert whole.returncode == 0, whole.stderr
    out = data_root / "killed"
    proc = subprocess.Popen([*args, "--out", str(out)], env=env, stderr=subprocess.PIPE)
    checkpoint = partial_folder(out) / "checkpoint.pt"
    deadline = time.time() + 120
    while time.time() < deadline and not _at_least(checkpoint, 300):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not out.exists() and checkpoint.exists()
    so_far = (partial_folder(out) / "metrics.csv").read_text().splitlines()  # readable mid-run
    assert len(so_far) - 1 == len(torch.load(checkpoint, weights_only=True)["rows"]) >= 3
    resumed = subprocess.run([*args, "--out", str(out)], env=env, capture_output=True)
    assert resumed.returncode == 0, resumed.stderr
    record = json.loads((out / "run.json").read_text())
    assert record["stack"]["resumed_from_step"] >= 300
    assert (out / "metrics.csv").read_bytes() == (data_root / "whole" / "metrics.csv").read_bytes()
    assert not partial_folder(out).exists()


def _at_least(checkpoint: Path, step: int) -> bool:
    if not checkpoint.exists():
        return False
    try:
        return torch.load(checkpoint, weights_only=True)["step"] >= step
    except Exception:  # being replaced this very moment
        return False


def test_bad_stacks_and_changed_resumes_are_refused(data_root: Path) -> None:
    result = CliRunner().invoke(
        main,
        [
            *("train", "--target", "test/hopper/random-v0", "--method", "target-only"),
            *("--steps", "5", "--seeds", "0,0", "--out", str(data_root / "x")),
        ],
    )
    assert result.exit_code == 2 and "distinct" in result.output
    other = _config(data_root, "mix", 1)
    write_random("test/hopper-mass/random-v0", "hopper-mass", 100, refs=(-20.0, 3000.0))
    other = TrainConfig(**{**other.__dict__, "source": "test/hopper-mass/random-v0"})
    with pytest.raises(DynshiftError, match="need one source"):
        train_runs([_config(data_root, "mix", 0), other], [data_root / "a", data_root / "b"])
    partial = partial_folder(data_root / "c")
    partial.mkdir()
    torch.save({"config": "{}", "step": 50}, partial / "checkpoint.pt")
    with pytest.raises(DynshiftError, match="checkpoint of another config"):
        train_runs([_config(data_root, "mix", 0)], [data_root / "c"])
    assert (partial / "checkpoint.pt").exists() and not (data_root / "c").exists()


class _Stop(Exception):
    """Raised from the progress hook: a run stopped right after a checkpoint."""


def _stop_at(step: int) -> Callable[[int, int, float | None], None]:
    def hook(done: int, total: int, score: float | None) -> None:
        if done >= step:
            raise _Stop

    return hook


def test_a_stack_takes_a_run_it_lacked_and_resumes_the_others(data_root: Path) -> None:
    """A run added to a stopped stack trains alone to the others' step, then with them."""
    configs = [_config(data_root, m, 0, steps=200) for m in ("mix", "balanced", "target-only")]
    outs = [data_root / "stack" / c.method for c in configs]
    with pytest.raises(_Stop):
        train_runs(configs[:2], outs[:2], progress=_stop_at(100))
    assert [torch.load(partial_folder(o) / "checkpoint.pt")["step"] for o in outs[:2]] == [100] * 2
    records = train_runs(configs, outs)
    assert [(r["stack"]["runs"], r["stack"]["resumed_from_step"]) for r in records] == [
        (3, 100)
    ] * 3
    stacks = [[(h["from"], h["to"], h["stack"]) for h in r["stack"]["history"]] for r in records]
    names = [o.name for o in outs]
    assert stacks == [
        [(0, 100, names[:2]), (100, 200, names)],
        [(0, 100, names[:2]), (100, 200, names)],
        [(0, 100, names[2:]), (100, 200, names)],  # the one it lacked: caught up alone
    ]
    for config, out in zip(configs, outs, strict=True):
        train_runs([config], [data_root / "solo" / config.method])
        solo = _rows(data_root / "solo" / config.method)
        assert _rows(out)[:, 0].tolist() == [50, 100, 150, 200]
        np.testing.assert_allclose(_rows(out)[:, 4:], solo[:, 4:], rtol=1e-4)  # losses


def test_a_checkpoint_resumes_only_on_the_data_it_trained_on(data_root: Path) -> None:
    """A dataset written again under its id (another seed, another machine) is other data."""
    configs = [_config(data_root, m, 0, steps=200) for m in ("mix", "target-only")]
    outs = [data_root / "stack" / c.method for c in configs]
    with pytest.raises(_Stop):
        train_runs(configs, outs, progress=_stop_at(100))
    shutil.rmtree(data_root / "minari" / "test" / "hopper-morph" / "random-v0")
    write_random("test/hopper-morph/random-v0", "hopper-morph", 800, seed=1, refs=(-20.0, 3000.0))
    with pytest.raises(DynshiftError, match="other data than source test/hopper-morph") as err:
        train_runs(configs, outs)
    assert "target" not in str(err.value).split("than")[1]  # the target did not change
    # target-only never read the source: alone it resumes where it stopped
    assert train_runs(configs[1:], outs[1:])[0]["stack"]["resumed_from_step"] == 100
    assert train_runs(configs[:1], outs[:1], force=True)[0]["stack"]["resumed_from_step"] == 0


def test_compare_names_the_runs_still_training(data_root: Path) -> None:
    folder = data_root / "runs"
    train_runs([_config(data_root, "mix", 0)], [folder / "mix-s0"])
    with pytest.raises(_Stop):
        balanced = _config(data_root, "balanced", 0, steps=200)
        train_runs([balanced], [folder / "balanced-s0"], progress=_stop_at(100))
    result = CliRunner().invoke(main, ["compare", str(folder)])
    assert result.exit_code == 0 and "| mix |" in result.stdout and "balanced" not in result.stdout
    assert result.stderr.startswith("note: still training, so not in the table: balanced-s0 at")
    assert "step 100/200, last evaluation" in result.stderr
    (folder / "mix-s0" / "run.json").unlink()
    result = CliRunner().invoke(main, ["compare", str(folder)])
    assert result.exit_code == 2 and "holds no finished run yet (training: balanced-s0 at" in (
        result.output
    )


def test_scorer_applies_to_the_methods_of_the_stack_that_use_its_kind(data_root: Path) -> None:
    out = data_root / "runs"
    args = ["train", "--target", "test/hopper/random-v0", "--source", "test/hopper-morph/random-v0"]
    args += ["--steps", "10", "--eval-every", "10", "--eval-episodes", "1", "--iql", "batch=32"]
    result = CliRunner().invoke(
        main,
        [*args, "--method", "igdf", "--method", "mix", "--scorer", "random", "--out", str(out)],
    )
    assert result.exit_code == 0, result.output
    assert json.loads((out / "igdf-s0" / "run.json").read_text())["scorer"] == "random"
    assert json.loads((out / "mix-s0" / "run.json").read_text())["scorer"] is None
    result = CliRunner().invoke(
        main, [*args, "--method", "mix", "--scorer", "random", "--out", str(data_root / "y")]
    )
    assert result.exit_code == 2 and "['mix'] takes it; valid: igdf" in result.output
    with pytest.raises(DynshiftError, match="needs delta"):
        TrainConfig(target="t", source="s", method="dara", scorer="igdf")


def test_target_only_in_a_stack_normalises_as_its_solo_run(data_root: Path) -> None:
    data = ["--target", "test/hopper/random-v0", "--source", "test/hopper-morph/random-v0"]
    budget = ["--steps", "40", "--eval-every", "20", "--eval-episodes", "1"]
    budget += ["--iql", "hidden=32,32", "--iql", "batch=32", "--iql", "normalise_states=true"]
    stack = ["--method", "mix", "--method", "target-only"]
    result = CliRunner().invoke(
        main, ["train", *data, *stack, *budget, "--out", str(data_root / "s")]
    )
    assert result.exit_code == 0, result.output
    solo = ["train", *data, "--method", "target-only", *budget, "--out", str(data_root / "t")]
    assert CliRunner().invoke(main, solo).exit_code == 0
    np.testing.assert_allclose(
        _rows(data_root / "s" / "target-only-s0")[:, 4:], _rows(data_root / "t")[:, 4:], rtol=1e-4
    )


def _batches(steps: int, members: int, seed: int) -> list[dict[str, torch.Tensor]]:
    """Hopper-shaped random batches (11-d states, 3-d actions), (members, 64, ...) each."""
    g = torch.Generator().manual_seed(seed)
    k, b = members, 64
    return [
        {
            "s": torch.randn(k, b, 11, generator=g),
            "a": torch.rand(k, b, 3, generator=g) * 2 - 1,
            "r": torch.randn(k, b, generator=g),
            "s_next": torch.randn(k, b, 11, generator=g),
            "done": torch.zeros(k, b),
            "weight": torch.ones(k, b),
        }
        for _ in range(steps)
    ]


def test_a_run_is_bitwise_the_same_in_any_place_of_any_stack() -> None:
    # CPU fused Adam rounds a tensor's last numel % 8 floats in a scalar loop: with Hopper's
    # 3-d actions the last member's log-std and output bias fell in it, and a copy of a run in
    # the last place drifted from the same run elsewhere (seen in the grid; 20-60 steps here).
    steps, run = 80, _batches(80, 1, seed=0)
    finals = []
    for members, place in ((2, 1), (3, 0), (6, 5)):
        seeds = [10 + i for i in range(members)]
        seeds[place] = 0
        model = StackedIQL([IQLConfig(steps=steps, seed=s) for s in seeds], 11, 3)
        others = _batches(steps, members, seed=members)
        for own, batch in zip(run, others, strict=True):
            batch = {key: value.clone() for key, value in batch.items()}
            for key, value in own.items():
                batch[key][place] = value[0]
            model.update(batch)
        finals.append([p[place] for p in (*model.actor.parameters(), model.log_std)])
    for other in finals[1:]:
        assert all(torch.equal(a, b) for a, b in zip(finals[0], other, strict=True))


def test_a_checkpoint_with_one_optimiser_group_resumes() -> None:
    # Checkpoints written before the tail group (0a923c3 and earlier) hold one fused group,
    # indexed in network order; hidden (32, 256) puts tail tensors first and in the middle.
    config = IQLConfig(steps=50, seed=0, hidden=(32, 256))
    old = StackedIQL([config, replace(config, seed=1)], 11, 3)
    for name, params in stacked_module._optimised(old).items():
        setattr(old, name, torch.optim.Adam(params, lr=config.lr, fused=True))
    old.actor_lr = torch.optim.lr_scheduler.CosineAnnealingLR(old.actor_opt, config.steps)
    for batch in _batches(5, 2, seed=1):
        old.update(batch)
    new = StackedIQL([config, replace(config, seed=1)], 11, 3)
    load_members(new, [member_state(old, k) for k in range(2)])
    for name, params in stacked_module._optimised(old).items():
        ours = stacked_module._optimised(new)[name]
        theirs = getattr(old, name).state
        for p, q in zip(params, ours, strict=True):
            for key, value in theirs[p].items():
                assert torch.equal(value, getattr(new, name).state[q][key]), (name, key)
    assert [g["lr"] for g in new.actor_opt.param_groups] == [
        old.actor_opt.param_groups[0]["lr"]
    ] * 2
    old.update(batch), new.update(batch)
    assert [g["lr"] for g in new.actor_opt.param_groups] == [
        old.actor_opt.param_groups[0]["lr"]
    ] * 2


def test_a_bc_run_is_the_same_alone_and_beside_iql_runs() -> None:
    # A stack of cloning members skips the critics; beside IQL runs they train, unread.
    steps, run = 40, _batches(40, 1, seed=0)
    finals = []
    for cloning in ([True], [True, False, False]):
        configs = [IQLConfig(steps=steps, seed=s) for s in (0, 10, 11)[: len(cloning)]]
        model = StackedIQL(configs, 11, 3, cloning=cloning)
        others = _batches(steps, len(cloning), seed=7)
        for own, batch in zip(run, others, strict=True):
            batch = {key: value.clone() for key, value in batch.items()}
            for key, value in own.items():
                batch[key][0] = value[0]
            losses = model.update(batch)
        critics = {"q_loss", "v_loss"} if len(cloning) > 1 else set()
        assert set(losses[0]) == {"actor_loss", *critics}
        finals.append([p[0] for p in (*model.actor.parameters(), model.log_std)])
    for a, b in zip(*finals, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
