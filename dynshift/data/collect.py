"""`dynshift collect`: a dataset quality recorded as a Minari dataset, with reference scores.

The SAC run behind it (`dynshift.data.sac`) is resumable and shared by every quality of the
same env, seed and settings; the quality itself comes from `dynshift.data.qualities`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium
import minari
import numpy as np

from dynshift.core.errors import DynshiftError
from dynshift.data.fast_writer import StepInfos
from dynshift.data.labels import check_compatible, label_provenance
from dynshift.data.minari_io import DatasetInfo, check_new_dataset, versions, write_dataset
from dynshift.data.qualities import QUALITIES, Collected, label_target
from dynshift.data.rollouts import episode_returns, random_policy
from dynshift.data.sac import ProgressHook, SACConfig, SACRun
from dynshift.data.sim_state import STATE_KEY, state_provenance
from dynshift.envs.base import BaseEnv
from dynshift.envs.build import resolve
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
    seed: int = 0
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
        resolve(self.env, self.shift or None)  # unknown env or preset fails here, before work
        if self.label_shift and not self.label_target:
            raise DynshiftError("--label-shift needs --label-target (the env it shifts)")
        if self.label_target:
            resolve(self.label_target, self.label_shift or None)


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
    run = SACRun(workdir, config.env, config.shift, config.seed, config.sac, config.device)
    _check_label_target(config, run)
    collected = QUALITIES.get(config.quality).record(config, run, progress)
    step_infos, label_info = _step_infos(config, collected)
    refs = reference_scores(run.base, run, Path(workdir), config.seed)
    env_spec = run.make_env().spec
    provenance = {
        "quality": config.quality,
        "env": run.base.name,
        "preset": config.env if config.env in PRESETS else None,
        "shift": str(run.spec),
        "collect_config": asdict(config),
        "seed": config.seed,
        **collected.provenance,
        **refs,
        "sim_state": state_provenance(run.make_env()) if collected.states else None,
        "labels": label_info,
        "versions": versions(),
    }
    info = DatasetInfo(
        env_spec=env_spec,
        eval_env_spec=gymnasium.make(run.base.gym_id).spec,
        ref_min_score=refs["ref_min_score"],
        ref_max_score=refs["ref_max_score"],
        description=_description(config, run),
        provenance=provenance,
        algorithm_name=collected.algorithm,
    )
    return write_dataset(dataset_id, collected.data, info, force=force, step_infos=step_infos)


def _check_label_target(config: CollectConfig, run: SACRun) -> None:
    """Refuses a label target that cannot work, before any training."""
    target = label_target(config)
    if target is None:
        return
    check_compatible(run.make_env(), target)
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


def _description(config: CollectConfig, run: SACRun) -> str:
    what = QUALITIES.get(config.quality).describe(config)
    shift = str(run.spec) or "none (stock dynamics)"
    return (
        f"{config.quality} data of {run.base.gym_id} with shift {shift}: {what}. "
        f"Scored on the stock {run.base.gym_id} (eval_env). Made by dynshift collect."
    )
