"""`dynshift expert-unit`: an expert's SAC run in units that land, and the shipped pair at its end.

Real SB3 SAC in Hopper-v5 at a tiny budget (600 steps in chunks of 200).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner, Result
from stable_baselines3 import SAC

from dynshift.cli import main
from dynshift.core.errors import DynshiftError
from dynshift.data.experts import CONFIRM_SEED
from dynshift.data.policy_file import read_policy
from dynshift.data.rollouts import episode_returns
from dynshift.data.sac import _check_finite, sampling
from dynshift.envs.base import get_base_env
from dynshift.envs.build import make_env

TINY = ["--sac", "total_steps=600", "--sac", "learning_starts=100", "--sac", "eval_every=200",
        "--sac", "eval_episodes=2", "--confirm-top", "2", "--confirm-episodes", "2"]  # fmt: skip


def _unit(tmp_path: Path, *args: str) -> Result:
    where = ["--workdir", str(tmp_path / "work"), "--results", str(tmp_path / "results")]
    return CliRunner().invoke(main, ["expert-unit", "--env", "hopper", *TINY, *where, *args])


def test_units_continue_one_run_and_the_last_writes_the_expert_and_its_medium(
    tmp_path: Path,
) -> None:
    first = _unit(tmp_path, "--milestone", "400")
    assert first.exit_code == 0, first.output
    record = json.loads((tmp_path / "results" / "hopper" / "run.json").read_text())
    assert record["steps"] == 400 and [e["step"] for e in record["evals"]] == [200, 400]
    base = get_base_env("hopper")
    for e in record["evals"]:
        expected = 100 * (e["return"] - base.d4rl_random) / (base.d4rl_expert - base.d4rl_random)
        assert abs(e["d4rl_score"] - expected) < 1e-9
    assert (tmp_path / "results" / "hopper" / "step-400.safetensors").is_file()
    landed_first = record["evals"]
    assert not (tmp_path / "policies").exists()

    last = _unit(tmp_path, "--milestone", "600", "--policies", str(tmp_path / "policies"))
    assert last.exit_code == 0, last.output
    record = json.loads((tmp_path / "results" / "hopper" / "run.json").read_text())
    assert record["evals"][:2] == landed_first  # continued, not redone
    expert = read_policy(str(tmp_path / "policies" / "hopper-expert.safetensors"))
    medium = read_policy(str(tmp_path / "policies" / "hopper-medium.safetensors"))
    chosen = record["expert_checkpoint"]
    confirmed = chosen["confirmed"]  # the two best by the run's evaluations, measured afresh
    best_two = sorted(record["evals"], key=lambda e: -e["return"])[:2]
    assert [c["step"] for c in confirmed] == [e["step"] for e in best_two]
    best = max(confirmed, key=lambda c: c["return"])
    assert chosen["step"] == best["step"] and chosen["expert_return"] == best["return"]
    assert all(len(c) == 5 and "d4rl_score" in c for c in confirmed)
    # measured as `collect` records: sampled actions, the deterministic return beside
    env = make_env("hopper")
    seed = CONFIRM_SEED  # seed 0's fresh episodes
    sampled = episode_returns(env, sampling(expert.actor, seed), 2, seed)
    assert best["return"] == pytest.approx(np.mean(sampled))
    assert best["deterministic_return"] == pytest.approx(
        np.mean(episode_returns(env, expert.actor, 2, seed))
    )
    assert expert.record["checkpoint"]["step"] == best["step"]
    assert expert.record["quality"] == "expert"
    # the medium: of the first kept checkpoints past a third of the expert's fresh return,
    # the first whose fresh return lies in a quarter to a half of it (else the first)
    chosen = record["medium_checkpoint"]
    past = [e["step"] for e in record["evals"] if e["return"] >= best["return"] / 3][:2]
    tried = chosen["tried"]
    assert [t["step"] for t in tried] == (past or [best_two[0]["step"]])
    in_band = [t for t in tried if best["return"] / 4 <= t["return"] <= best["return"] / 2]
    assert chosen["step"] == (in_band or tried)[0]["step"] == medium.record["checkpoint"]["step"]
    assert medium.record["measured"]["return"] == (in_band or tried)[0]["return"]


def test_the_final_rule_ships_the_last_checkpoint(tmp_path: Path) -> None:
    last = _unit(tmp_path, "--milestone", "600", "--policies", str(tmp_path / "policies"),
                 "--expert-rule", "final")  # fmt: skip
    assert last.exit_code == 0, last.output
    record = json.loads((tmp_path / "results" / "hopper" / "run.json").read_text())
    assert record["expert_checkpoint"]["rule"] == "final"
    expert = read_policy(str(tmp_path / "policies" / "hopper-expert.safetensors"))
    assert expert.record["checkpoint"]["step"] == 600
    # the run's end: the pair ships, so no checkpoint to resume from and no more candidates
    folder = tmp_path / "results" / "hopper"
    landed = json.loads((folder / "run.json").read_text())["landed"]
    assert landed["resume"] is None and landed["kept"] == []
    assert not (folder / "resume.zip").exists()


def test_a_lost_work_folder_warm_restarts_from_the_landed_checkpoint(tmp_path: Path) -> None:
    assert _unit(tmp_path, "--milestone", "400").exit_code == 0
    folder = tmp_path / "results" / "hopper"
    landed = json.loads((folder / "run.json").read_text())
    assert landed["landed"]["resume"] == "resume.zip" and landed["warm_from"] is None
    assert (folder / "resume.zip").stat().st_size < 5 * 2**20  # the weights, not the buffer
    # beside the milestone's, the actors the last unit may choose from land (both, of two)
    assert landed["landed"]["kept"] == [200] and (folder / "step-200.safetensors").is_file()
    shutil.rmtree(tmp_path / "work")  # another machine: the replay buffer is gone
    (folder / "step-200.safetensors").unlink()  # and, here, the landed actor of step 200
    again = _unit(tmp_path, "--milestone", "600", "--policies", str(tmp_path / "policies"))
    assert again.exit_code == 0, again.output
    assert "warm restart from the landed step 400" in again.stderr
    record = json.loads((folder / "run.json").read_text())
    assert record["warm_from"] == 400 and record["steps"] == 600
    assert record["evals"][:2] == landed["evals"]  # what landed stays; the run goes on
    run = next((tmp_path / "work").iterdir())
    assert json.loads((run / "run.json").read_text())["warm_from"] == 400
    # the pair is chosen among the checkpoints still kept: 400 (landed) and 600
    confirmed = {c["step"] for c in record["expert_checkpoint"]["confirmed"]}
    tried = {t["step"] for t in record["medium_checkpoint"]["tried"]}
    assert confirmed == {400, 600} and tried <= {400, 600}


def test_a_milestone_off_the_schedule_is_one_line_and_trains_nothing(tmp_path: Path) -> None:
    result = _unit(tmp_path, "--milestone", "300")
    assert result.exit_code == 2 and result.output.startswith("error: ")
    assert "multiple of eval_every (200)" in result.output
    assert not (tmp_path / "results").exists()


def test_a_sac_run_whose_weights_turn_non_finite_stops_before_saving(tmp_path: Path) -> None:
    model = SAC("MlpPolicy", make_env("hopper"), policy_kwargs={"net_arch": [8, 8]}, seed=0)
    _check_finite(model, 100.0, 200, 0, tmp_path)  # a healthy model passes
    with pytest.raises(DynshiftError, match="non-finite by step 400 \\(its chunk of step 200"):
        _check_finite(model, float("nan"), 400, 200, tmp_path)
    with torch.no_grad():
        next(model.policy.actor.parameters())[0, 0] = float("inf")
    with pytest.raises(DynshiftError, match="nothing committed yet"):
        _check_finite(model, 100.0, 200, 0, tmp_path)
