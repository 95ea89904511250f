"""Expert behaviour policies trained in units that land: one env's SAC run to its next milestone.

The shipped policies are what the leaderboard, the grid and `collect --policy-file` stand on, so
they must be what the field calls an expert: SB3 SAC with RL Zoo's MuJoCo settings
(`SACConfig`'s defaults: learning_starts 10000, SB3's defaults otherwise) in the stock v5 env
for 1e6 steps, as D4RL trained its experts. That is about 3.5 hours of one core per env here, so
a run advances in units: each trains the resumable `SACRun` (its replay buffer and checkpoints
in the work folder) to the next milestone of the same schedule and lands what a stranger needs
in `results/ENV/`: every evaluation so far with its D4RL score, and the policy at the milestone
as a policy file. The unit that reaches the end writes the shipped pair: the expert (the final
checkpoint) and the medium (D4RL's rule, the first checkpoint whose evaluation reaches a third
of the expert's return).

A lost work folder costs the run from its last milestone: it starts again from step 0 (the
replay buffer cannot be rebuilt), while what landed stays committed.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dynshift.core.files import atomic_write_text
from dynshift.core.provenance import machine, source_revision
from dynshift.core.ranges import SEED, check_seed
from dynshift.data.minari_io import normalised_score, versions
from dynshift.data.policy_file import write_policy
from dynshift.data.qualities import medium_checkpoint
from dynshift.data.sac import ProgressHook, RunState, SACConfig, SACRun
from dynshift.envs.base import BASE_ENVS, get_base_env

MEDIUM_FRACTION = 1 / 3  # D4RL's medium: a third of the expert's return


@dataclass(frozen=True)
class ExpertUnit:
    """One unit of an expert's SAC run.

    Attributes:
        env: The stock env the expert acts in.
        milestone: The step this unit trains to (a multiple of the run's eval_every).
        seed: The SAC run's seed.
        sac_settings: SAC settings over RL Zoo's (key -> value as text); every unit of one run
            must give the same, or it is another run.
    """

    env: str = field(metadata={"choices": tuple(BASE_ENVS)})
    milestone: int = 250_000
    seed: int = field(default=0, metadata={"range": SEED})
    sac_settings: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        get_base_env(self.env)
        check_seed(self.seed)

    def sac(self) -> SACConfig:
        """RL Zoo's settings, 1e6 steps and 10 evaluation episodes, then `sac_settings`."""
        return SACConfig(eval_episodes=10).with_overrides(dict(self.sac_settings))


def scored(env: str, evals: list[dict[str, float]]) -> list[dict[str, float]]:
    """Every evaluation with its D4RL-normalised return beside the raw one."""
    base = get_base_env(env)
    returns = np.array([e["return"] for e in evals])
    d4rl = normalised_score(returns, base.d4rl_random, base.d4rl_expert)
    return [{**e, "d4rl_score": float(score)} for e, score in zip(evals, d4rl, strict=True)]


def _record(unit: ExpertUnit, run: SACRun, state: RunState) -> dict[str, Any]:
    return {
        "env": unit.env,
        "shift": "",
        "seed": unit.seed,
        "sac": asdict(unit.sac()),
        "sac_run": run.folder.name,
        "steps": state.steps,
        "evals": scored(unit.env, state.evals),
        "versions": versions(),
        "machine": machine(),
        "dynshift_revision": source_revision(),
    }


def _policy(run: SACRun, record: dict[str, Any], quality: str, step: int, path: Path) -> str:
    """Writes the run's policy at `step` as a policy file; returns its sha256."""
    checkpoint = next(e for e in record["evals"] if e["step"] == step)
    meta = {k: record[k] for k in ("env", "shift", "seed", "sac", "sac_run")}
    return write_policy(
        path,
        run.load_policy(step),
        {**meta, "quality": quality, "checkpoint": checkpoint, "trained_with": record},
    )


def run_expert_unit(
    unit: ExpertUnit,
    workdir: Path,
    results: Path,
    policies: Path | None = None,
    progress: ProgressHook | None = None,
) -> dict[str, Any]:
    """Trains the env's run to `unit.milestone` and lands it (module doc); returns run.json.

    With `policies`, the unit that reaches the run's end also writes ENV-expert and ENV-medium
    there (the shipped pair).
    """
    sac = unit.sac()
    run = SACRun(Path(workdir), unit.env, "", unit.seed, sac)
    state = run.train(progress, until=unit.milestone)
    record = _record(unit, run, state)
    folder = Path(results) / unit.env
    folder.mkdir(parents=True, exist_ok=True)
    policy = folder / f"step-{state.steps}.safetensors"
    landed = {"step": state.steps, "policy": policy.name}
    landed["sha256"] = _policy(run, record, "checkpoint", state.steps, policy)
    if state.steps == sac.total_steps and policies is not None:
        expert = record["evals"][-1]
        medium = medium_checkpoint(state, MEDIUM_FRACTION)
        record["expert_checkpoint"], record["medium_checkpoint"] = expert, medium
        for quality, step in (("expert", expert["step"]), ("medium", medium["step"])):
            _policy(
                run,
                record,
                quality,
                int(step),
                Path(policies) / f"{unit.env}-{quality}.safetensors",
            )
    atomic_write_text(
        folder / "run.json", json.dumps({**record, "landed": landed}, indent=2) + "\n"
    )
    return record
