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

Each unit also lands the SB3 checkpoint at its milestone (`resume.zip`: the actor, the critics
and their optimisers, 3 MB, without the 200 MB replay buffer), replaced by the next unit's. A
unit whose work folder is gone (another machine) warm-restarts the run from it
(`SACRun.warm_start`): the buffer refills with random actions for `learning_starts` steps,
then training goes on from the landed weights. What that costs in return is measured in
docs/benchmarks.md (`bench_warm_restart.py`); the run records the step it restarted at.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dynshift.core.errors import DynshiftError
from dynshift.core.files import atomic_copy, atomic_write_text, sha256_of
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
        "warm_from": state.warm_from,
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


RESUME = "resume.zip"


def _warm_restart(run: SACRun, folder: Path) -> int | None:
    """Warm-restarts `run` from what landed in `folder` when its work folder is gone and a
    unit landed before; returns the step, or None (a resume, or a fresh run)."""
    landed = folder / "run.json"
    if run.load_state().steps or not landed.exists():
        return None
    record = json.loads(landed.read_text())
    if record.get("sac_run") != run.folder.name:
        raise DynshiftError(
            f"{landed} records run {record.get('sac_run')}, not {run.folder.name} (other "
            "settings or seed): move it aside to start another run"
        )
    if not (folder / RESUME).exists():
        raise DynshiftError(f"{folder} has no {RESUME} to warm-restart the run from")
    evals = [{k: e[k] for k in ("step", "return", "std")} for e in record["evals"]]
    return run.warm_start(folder / RESUME, evals).steps


def run_expert_unit(
    unit: ExpertUnit,
    workdir: Path,
    results: Path,
    policies: Path | None = None,
    progress: ProgressHook | None = None,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Trains the env's run to `unit.milestone` and lands it (module doc); returns run.json.

    With `policies`, the unit that reaches the run's end also writes ENV-expert and ENV-medium
    there (the shipped pair).
    """
    sac = unit.sac()
    run = SACRun(Path(workdir), unit.env, "", unit.seed, sac)
    folder = Path(results) / unit.env
    warm = _warm_restart(run, folder)
    if warm is not None and log is not None:
        log(f"{run.folder} is gone: warm restart from the landed step {warm}")
    state = run.train(progress, until=unit.milestone)
    record = _record(unit, run, state)
    folder.mkdir(parents=True, exist_ok=True)
    policy = folder / f"step-{state.steps}.safetensors"
    landed = {"step": state.steps, "policy": policy.name}
    landed["sha256"] = _policy(run, record, "checkpoint", state.steps, policy)
    atomic_copy(run.checkpoint(state.steps), folder / RESUME)
    landed["resume"], landed["resume_sha256"] = RESUME, sha256_of(folder / RESUME)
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
