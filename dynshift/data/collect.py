"""`dynshift collect`: a dataset quality recorded as a Minari dataset, with reference scores.

The SAC run behind it (`dynshift.data.sac`) is resumable and shared by every quality of the
same env, seed and settings; the quality itself comes from `dynshift.data.qualities`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium
import minari
import numpy as np

from dynshift.core.errors import DynshiftError
from dynshift.core.files import check_writable_dir
from dynshift.core.provenance import machine
from dynshift.core.ranges import SEED, check_seed
from dynshift.data.behaviour import behaviour_run, mean_return
from dynshift.data.fast_writer import StepInfos
from dynshift.data.labels import check_compatible, label_provenance
from dynshift.data.minari_io import DatasetInfo, check_new_dataset, versions, write_dataset
from dynshift.data.policy_file import check_acts_in, read_policy, shipped_policies
from dynshift.data.qualities import QUALITIES, Collected, label_target, policy_rollouts
from dynshift.data.rollouts import episode_returns, random_policy
from dynshift.data.sac import ProgressHook, SACConfig, SACRun
from dynshift.data.sim_state import STATE_KEY, state_provenance
from dynshift.envs.base import BaseEnv
from dynshift.envs.build import make_env, resolve
from dynshift.envs.presets import PRESETS


@dataclass(frozen=True)
class CollectConfig:
    """What to collect.

    Attributes:
        env: A preset (``hopper-mass``) or a stock env (``hopper``, the target domain).
        shift: A shift spec when `env` is a stock env.
        quality: Which data to record (D4RL's qualities, plus the whole replay buffer).
        size: Transitions for random, medium and expert; medium-expert has half of each.
            Replay qualities are the buffer itself.
        medium_fraction: Medium is the first checkpoint reaching this fraction of the expert's
            evaluation return (D4RL: about 1/3).
        medium_return: Instead, medium is the checkpoint whose evaluation return is closest
            to this (a return band shared across envs).
        medium_return_from: Instead, medium is the checkpoint closest to this dataset's mean
            episode return.
        behaviour_from: Record with the policies of the SAC run that made this dataset (found
            in the workdir through its provenance) instead of training in `env`: the source
            then shares the target's behaviour policy, the paper's assumption.
        policy_file: Record with this behaviour policy file (`dynshift.data.policy_file`, a
            path or a shipped name like ``hopper-medium``) instead of a SAC run: minutes of
            rollouts instead of hours of SAC, the same policy on every machine.
        seed: Seeds SAC, the envs and the rollouts.
        device: Torch device for SAC.
        label_target: Also label every transition with the dynamics gap to this env (a preset
            or a stock env, ``hopper`` for a shifted Hopper's data); empty: no labels.
        label_shift: A shift spec for `label_target` when it is a stock env.
        sac: SAC settings.
    """

    env: str
    quality: str = field(metadata={"choices": QUALITIES})
    shift: str = ""
    size: int = 1_000_000
    medium_fraction: float = 1 / 3
    medium_return: float | None = None
    medium_return_from: str = ""
    behaviour_from: str = ""
    policy_file: str = ""
    seed: int = field(default=0, metadata={"range": SEED})
    device: str = field(default="auto", metadata={"choices": ("auto", "cpu", "cuda")})
    label_target: str = ""
    label_shift: str = ""
    sac: SACConfig = field(default_factory=SACConfig)

    def __post_init__(self) -> None:
        QUALITIES.get(self.quality)  # an unknown quality fails here, naming the valid ones
        if self.size < 2:
            raise DynshiftError(f"--size must be >= 2, got {self.size}")
        if not 0 < self.medium_fraction <= 1:
            raise DynshiftError(f"--medium-fraction must be in (0, 1], got {self.medium_fraction}")
        if self.medium_return is not None and not math.isfinite(self.medium_return):
            raise DynshiftError(
                f"--medium-return must be a finite return, got {self.medium_return}"
            )
        check_seed(self.seed)
        resolve(self.env, self.shift or None)  # unknown env or preset fails here, before work
        if self.medium_return is not None and self.medium_return_from:
            raise DynshiftError("give --medium-return or --medium-return-from, not both")
        if self.behaviour_from and QUALITIES.get(self.quality).replay:
            raise DynshiftError(
                f"--behaviour-from records fixed policies; quality {self.quality} is a replay "
                "buffer (choose random, medium, expert or medium-expert)"
            )
        if self.policy_file:
            self._check_policy_file()
        if self.label_shift and not self.label_target:
            raise DynshiftError("--label-shift needs --label-target (the env it shifts)")
        if self.label_target:
            resolve(self.label_target, self.label_shift or None)

    def _check_policy_file(self) -> None:
        given = [
            name
            for name, value in (
                ("--behaviour-from", self.behaviour_from),
                ("--medium-return", self.medium_return is not None),
                ("--medium-return-from", self.medium_return_from),
            )
            if value
        ]
        if given:
            raise DynshiftError(f"--policy-file records its own policy; drop {', '.join(given)}")
        policy = read_policy(self.policy_file)
        if self.quality != policy.record["quality"]:
            raise DynshiftError(
                f"--policy-file {self.policy_file} holds a {policy.record['quality']} policy; "
                f"use --quality {policy.record['quality']}"
            )


def reference_scores(base: BaseEnv, run: SACRun, workdir: Path, seed: int) -> dict[str, Any]:
    """ref_min: a random policy in the target env; ref_max: a measured target expert.

    The target expert is the final evaluation of the stock env's SAC run with the same seed and
    settings in this workdir (collect the target first); without one, D4RL's constant is used
    and the metadata says so.
    """
    target = gymnasium.make(base.gym_id)
    ref_min = float(np.mean(episode_returns(target, random_policy(target, seed), 10, seed)))
    target_run = SACRun(workdir, base.name, "", seed, run.sac, run.device)
    state = target_run.load_state()
    finished = state.steps >= run.sac.total_steps
    if finished and state.evals[-1]["return"] > ref_min:
        ref_max, source = state.evals[-1]["return"], f"measured: {target_run.folder.name}"
    elif finished:  # an expert no better than random cannot normalise anything
        ref_max, source = base.d4rl_expert, "D4RL constant (the target run's expert <= random)"
    else:
        ref_max, source = base.d4rl_expert, "D4RL constant (no finished target run in workdir)"
    return {
        "ref_min_score": ref_min,
        "ref_max_score": ref_max,
        "ref_max_source": source,
        "d4rl_ref_min_score": base.d4rl_random,
        "d4rl_ref_max_score": base.d4rl_expert,
    }


def collect(
    config: CollectConfig,
    dataset_id: str,
    workdir: Path,
    force: bool = False,
    progress: ProgressHook | None = None,
) -> minari.MinariDataset:
    """Collects a quality and writes it as a Minari dataset; returns the `MinariDataset`."""
    check_new_dataset(dataset_id, force)  # before any training
    if not config.policy_file:
        check_writable_dir(Path(workdir))  # its SAC runs go there
    base, spec = resolve(config.env, config.shift or None)
    env = make_env(config.env, shift=config.shift or None)
    if config.policy_file:
        collected, refs, origin = _from_policy_file(config, base, env)
    else:
        config, run, origin = _policy_source(config, Path(workdir))
        _check_label_target(config, run)
        collected = QUALITIES.get(config.quality).record(config, run, progress)
        refs = reference_scores(base, run, Path(workdir), config.seed)
    step_infos, label_info = _step_infos(config, collected)
    provenance = {
        "quality": config.quality,
        "env": base.name,
        "preset": config.env if config.env in PRESETS else None,
        "shift": str(spec),
        "collect_config": asdict(config),
        "seed": config.seed,
        **origin,
        **collected.provenance,
        **refs,
        "sim_state": state_provenance(env) if collected.states else None,
        "labels": label_info,
        "versions": versions(),
        "machine": machine(),
    }
    info = DatasetInfo(
        env_spec=env.spec,
        eval_env_spec=gymnasium.make(base.gym_id).spec,
        ref_min_score=refs["ref_min_score"],
        ref_max_score=refs["ref_max_score"],
        description=_description(config, str(spec), base.gym_id),
        provenance=provenance,
        algorithm_name=collected.algorithm,
    )
    return write_dataset(dataset_id, collected.data, info, force=force, step_infos=step_infos)


def _from_policy_file(
    config: CollectConfig, base: BaseEnv, env: gymnasium.Env
) -> tuple[Collected, dict[str, Any], dict[str, Any]]:
    """Rollouts of a policy file's actor, reference scores and the file's record.

    ref_max is the policy's own run's expert evaluation when that run trained in the stock
    target env, else D4RL's constant (the metadata says which).
    """
    policy = read_policy(config.policy_file)
    check_acts_in(policy, *_sizes(env), config.env)
    target = label_target(config)
    if target is not None:
        check_compatible(env, target)
    collected = policy_rollouts(config, policy.actor, policy.provenance())
    gym_target = gymnasium.make(base.gym_id)
    ref_min = float(
        np.mean(
            episode_returns(gym_target, random_policy(gym_target, config.seed), 10, config.seed)
        )
    )
    ref_max, source = shipped_expert_reference(base, ref_min)
    refs = {
        "ref_min_score": ref_min,
        "ref_max_score": ref_max,
        "ref_max_source": source,
        "d4rl_ref_min_score": base.d4rl_random,
        "d4rl_ref_max_score": base.d4rl_expert,
    }
    return collected, refs, {"behaviour_from": None, "policy": policy.provenance()}


def shipped_expert_reference(base: BaseEnv, ref_min: float) -> tuple[float, str]:
    """The expert return that data recorded with a policy file is normalised by: the shipped
    expert's measured evaluation, whatever policy recorded the data (a policy's own run's
    final checkpoint is no expert when the run was short, and a dataset scored against its
    own recorder reads 100 for anything), else D4RL's constant; with where it came from."""
    name = f"{base.name}-expert"
    if name not in shipped_policies():
        return base.d4rl_expert, f"D4RL constant (no shipped {name})"
    expert = read_policy(name)
    checkpoint = expert.record.get("checkpoint") or {}
    fresh = expert.record.get("measured") or {}  # fresh episodes, when the rule picked the best
    measured = float(fresh.get("return", checkpoint.get("return", ref_min)))
    if expert.record.get("shift") or measured <= ref_min:
        return base.d4rl_expert, f"D4RL constant (the shipped {name} is no stock-env expert)"
    return measured, (
        f"measured: shipped {name} (sha256 {expert.sha256[:12]}, {expert.record['sac_run']} "
        f"step {checkpoint.get('step')}"
        + (f", {fresh['episodes']} fresh episodes)" if "episodes" in fresh else ")")
    )


def _sizes(env: gymnasium.Env) -> tuple[int, int]:
    return env.observation_space.shape[0], env.action_space.shape[0]  # type: ignore[index]


def _policy_source(
    config: CollectConfig, workdir: Path
) -> tuple[CollectConfig, SACRun, dict[str, Any]]:
    """The SAC run whose policies record the data (trained here, or another dataset's), the
    config with its medium rule resolved to numbers, and where those came from (provenance)."""
    if config.behaviour_from:
        if config.medium_return is not None or config.medium_return_from:
            raise DynshiftError("--behaviour-from uses that dataset's medium checkpoint")
        found = behaviour_run(
            config.behaviour_from, workdir, config.env, config.shift, config.device
        )
        resolved = replace(
            config, medium_fraction=found.medium_fraction, medium_return=found.medium_return
        )
        return resolved, found.run, {"behaviour_from": found.record}
    origin: dict[str, Any] = {"behaviour_from": None}
    if config.medium_return_from:
        value = mean_return(config.medium_return_from)
        origin["medium_return_from"] = {"dataset_id": config.medium_return_from, "mean": value}
        config = replace(config, medium_return=value, medium_return_from="")
    run = SACRun(workdir, config.env, config.shift, config.seed, config.sac, config.device)
    return config, run, origin


def _check_label_target(config: CollectConfig, run: SACRun) -> None:
    """Refuses a label target that cannot work, before any training."""
    target = label_target(config)
    if target is None:
        return
    check_compatible(make_env(config.env, shift=config.shift or None), target)
    if QUALITIES.get(config.quality).replay and not run.has_states():
        raise DynshiftError(
            f"SAC run {run.folder} was recorded without simulator states, so its replay "
            "buffer cannot be labelled; move the run folder away to train it again"
        )


def _step_infos(
    config: CollectConfig, collected: Collected
) -> tuple[StepInfos, dict[str, Any] | None]:
    """The per-step infos to store: simulator states, and labels when asked for."""
    states, labels = collected.states, collected.labels
    if config.label_target and labels is None:
        raise DynshiftError(f"quality {config.quality!r} recorded no simulator states to label")
    infos: StepInfos = {STATE_KEY: (states.before, states.after)} if states else {}
    if labels is None:
        return infos, None
    target = label_target(config)
    assert target is not None
    return {**infos, **labels.step_infos()}, label_provenance(labels, target)


def _description(config: CollectConfig, spec: str, gym_id: str) -> str:
    what = QUALITIES.get(config.quality).describe(config)
    if config.behaviour_from:
        what += f", the policies of the SAC run that made {config.behaviour_from}"
    if config.policy_file:
        what = f"the {config.quality} policy of the policy file {Path(config.policy_file).name}"
    return (
        f"{config.quality} data of {gym_id} with shift {spec or 'none (stock dynamics)'}: "
        f"{what}. Scored on the stock {gym_id} (eval_env). Made by dynshift collect."
    )
