"""Ground-truth dynamics-gap labels: what the target env would have done at every step.

For each recorded transition (s, a, s') of a shifted env, the recorded simulator state before
the step is restored into the target env's model, the recorded action (the clean one: a
joint-noise shift's perturbation is part of the source dynamics, not of the target's) is
applied for the target's frame skip, and the target's next observation s'_T is read. The label
is the gap

    gap = sqrt(mean_d ((s'_d - s'_T,d) / sigma_d)^2)

the root mean square over observation dimensions of the difference in units of sigma, the
per-dimension standard deviation of the target next observations over the labelled data (a
dimension with sigma < 1e-8 is measured in raw units). A gap of 0 means the target dynamics
make exactly this transition. The target's own action noise, if it has any, is not applied:
labels are deterministic.
"""

from __future__ import annotations

import os
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, cast

import gymnasium
import minari
import mujoco
import numpy as np
from gymnasium.spaces import Box

from dynshift.core.errors import DynshiftError
from dynshift.core.transitions import Transitions
from dynshift.data.fast_writer import StepInfos
from dynshift.data.minari_io import (
    GAP_KEY,
    check_new_dataset,
    derived_info,
    load,
    provenance,
    read_sim_states,
    read_transitions,
    write_dataset,
)
from dynshift.data.sim_state import STATE_KEY, STATE_SPEC, SimStates, mujoco_env, state_size
from dynshift.envs.build import make_env, resolve, space_mismatch

TARGET_NEXT_KEY = "target_next_observation"
NORM = "rms over dimensions of (s' - s'_target) / std(s'_target), std over the labelled data"


@dataclass(frozen=True)
class Labels:
    """The target's view of every transition.

    Attributes:
        target_next_observations: (N, obs_dim) s'_T, the target's next observation.
        gaps: (N,) the gap (module doc) between the recorded s' and s'_T.
        obs_std: (obs_dim,) sigma, the scale the gap is measured in.
    """

    target_next_observations: np.ndarray
    gaps: np.ndarray
    obs_std: np.ndarray

    def step_infos(self) -> dict[str, np.ndarray]:
        return {TARGET_NEXT_KEY: self.target_next_observations, GAP_KEY: self.gaps}


def target_env(env: str, shift: str | None = None) -> gymnasium.Env:
    """The label target: a preset, a stock env, or an env with a shift spec."""
    resolve(env, shift)  # a bad name or spec fails here, naming the valid ones
    return make_env(env, shift=shift)


def _joints(env: gymnasium.Env) -> list[tuple[str, int]]:
    model = mujoco_env(env).model
    return [(model.joint(i).name, int(model.jnt_type[i])) for i in range(model.njnt)]


def check_compatible(source: gymnasium.Env, target: gymnasium.Env) -> None:
    """Refuses a target whose states or spaces do not mean what the source's mean."""
    names = source.spec.id if source.spec else "source", target.spec.id if target.spec else "?"
    mismatch = space_mismatch(source, target)
    if mismatch:
        what, mine, theirs = mismatch
        raise DynshiftError(
            f"label target {names[1]} has {what} {theirs}, the source {names[0]} {mine}"
        )
    if _joints(source) != _joints(target):
        raise DynshiftError(
            f"label target {names[1]} has joints {[j for j, _ in _joints(target)]}, "
            f"the source {names[0]} {[j for j, _ in _joints(source)]}"
        )
    if state_size(source) != state_size(target):
        raise DynshiftError(
            f"label target {names[1]} has a simulator state of {state_size(target)} values, "
            f"the source {names[0]} {state_size(source)}"
        )


def _split_state(model: Any) -> tuple[np.ndarray, np.ndarray]:
    """Where `mjSTATE_FULLPHYSICS` and the warm start sit inside a recorded state vector.

    Found by writing a state of distinct values and reading both parts back, so it follows
    MuJoCo's own layout rather than a copy of it.
    """
    data = mujoco.MjData(model)
    probe = np.arange(mujoco.mj_stateSize(model, STATE_SPEC), dtype=np.float64)
    mujoco.mj_setState(model, data, probe, STATE_SPEC)
    physics = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(model, data, physics, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    return physics.astype(np.int64), data.qacc_warmstart.astype(np.int64)


def target_next_observations(
    target: gymnasium.Env,
    states: np.ndarray,
    actions: np.ndarray,
    chunk: int = 8192,
    threads: int | None = None,
) -> np.ndarray:
    """s'_T of every (state, action): the target's own step from a restored state.

    The steps run in MuJoCo's threaded `rollout` (one thread per core, up to 8): the simulation
    is most of the cost and the rows are independent. Each row is `frame_skip` `mj_step`s with
    the action held, from the recorded physics state and warm start, as the env's own step.
    """
    from mujoco.rollout import Rollout

    raw: Any = mujoco_env(target)
    model, frame_skip = raw.model, raw.frame_skip
    physics_at, warmstart_at = _split_state(model)
    threads = threads or max(1, min(8, os.cpu_count() or 1))
    datas = [mujoco.MjData(model) for _ in range(threads)]
    out = np.empty((len(states), cast(Box, target.observation_space).shape[0]))
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    with Rollout(nthread=threads) as pool:
        for lo in range(0, len(states), chunk):
            rows = states[lo : lo + chunk]
            control = np.asarray(actions[lo : lo + chunk], dtype=np.float64)[:, None, :]
            result, _ = pool.rollout(
                model,
                datas,
                rows[:, physics_at],
                np.repeat(control, frame_skip, axis=1),
                initial_warmstart=rows[:, warmstart_at],
            )
            for i, final in enumerate(result[:, -1]):
                mujoco.mj_setState(model, raw.data, final, full)
                out[lo + i] = raw._get_obs()
    return out


def label_scale(std: np.ndarray) -> np.ndarray:
    """sigma as the label divides by it: a flat dimension (std < 1e-8) stays in raw units."""
    return np.where(std < 1e-8, 1.0, std)


def gap(next_observations: np.ndarray, target_next: np.ndarray, std: np.ndarray) -> np.ndarray:
    """The label (module doc) of each row."""
    scale = label_scale(std)
    return np.sqrt(np.mean(((next_observations - target_next) / scale) ** 2, axis=1))


class Labeller:
    """Labels transitions against a target while they are still being recorded.

    A recording loop is one Python thread; `submit` hands each finished chunk of (state,
    action) rows to a background worker whose MuJoCo `rollout` runs without the GIL on the
    other cores, so most of the labelling cost hides behind the recording. `labels` waits for
    the worker and measures the gaps once every s' is known.
    """

    def __init__(
        self, source: gymnasium.Env, target: gymnasium.Env, threads: int | None = None
    ) -> None:
        """`threads`: MuJoCo threads of the worker; default one core less than the machine's
        (the recording keeps one)."""
        check_compatible(source, target)
        self.target = target
        self._pool = ThreadPoolExecutor(max_workers=1)
        self._parts: list[Future[np.ndarray]] = []
        self._threads = threads or max(1, min(8, (os.cpu_count() or 2) - 1))

    def submit(self, states: np.ndarray, actions: np.ndarray) -> None:
        if states.shape[1] != state_size(self.target):
            raise DynshiftError(
                f"the recorded {STATE_KEY} has {states.shape[1]} values, "
                f"the label target's state {state_size(self.target)}"
            )
        job = (self.target, states.copy(), actions.copy(), 8192, self._threads)
        self._parts.append(self._pool.submit(target_next_observations, *job))

    def labels(self, next_observations: np.ndarray) -> Labels:
        """The labels of every submitted row, in order; `next_observations` are the recorded s'."""
        parts = [p.result() for p in self._parts]
        self._pool.shutdown()
        if sum(len(p) for p in parts) != len(next_observations):
            raise DynshiftError(
                f"{sum(len(p) for p in parts)} labelled rows for {len(next_observations)} "
                "transitions"
            )
        target_next = np.concatenate(parts)
        std = target_next.std(axis=0)
        return Labels(target_next, gap(next_observations, target_next, std), std)


def label(
    data: Transitions, states: SimStates, source: gymnasium.Env, target: gymnasium.Env
) -> Labels:
    """Labels every transition of `data` (recorded in `source`) against `target`."""
    if len(states) != len(data):
        raise DynshiftError(f"{len(states)} recorded states for {len(data)} transitions")
    labeller = Labeller(source, target, threads=max(1, min(8, os.cpu_count() or 1)))
    labeller.submit(states.before, data.actions)
    return labeller.labels(data.next_observations)


def label_provenance(labels: Labels, target: gymnasium.Env) -> dict[str, Any]:
    """What a labelled dataset's metadata says about its labels."""
    spec = target.spec
    return {
        "target_env": spec.to_json() if spec else None,
        "target_id": spec.id if spec else None,
        "target_shift": (spec.kwargs or {}).get("shift", "") if spec else None,
        "norm": NORM,
        "obs_std": labels.obs_std.tolist(),
        "mean_gap": float(labels.gaps.mean()),
        "zero_gap_fraction": float(np.mean(labels.gaps == 0.0)),
        "keys": [TARGET_NEXT_KEY, GAP_KEY],
    }


def label_dataset(
    dataset_id: str,
    target: str,
    shift: str | None = None,
    output: str | None = None,
    force: bool = False,
) -> minari.MinariDataset:
    """Adds labels against `target` to a dataset dynshift collected (in place, atomically).

    Args:
        dataset_id: A dataset with recorded simulator states.
        target: The label target: a preset or a stock env.
        shift: A shift spec for a stock `target`.
        output: Write the labelled copy under this id instead of replacing `dataset_id`.
        force: With `output`, replace an existing dataset of that id.
    """
    if output:
        check_new_dataset(output, force)
    target_env_ = target_env(target, shift)
    dataset = load(dataset_id)
    states = read_sim_states(dataset)
    data = read_transitions(dataset)
    source_env = gymnasium.make(dataset.spec.env_spec)
    labels = label(data, states, source_env, target_env_)
    record = {**provenance(dataset), "labels": label_provenance(labels, target_env_)}
    if output:
        record["labelled_from"] = dataset_id
    info = derived_info(dataset, dataset.storage.metadata.get("description", ""), record)
    infos: StepInfos = {STATE_KEY: (states.before, states.after), **labels.step_infos()}
    return write_dataset(output or dataset_id, data, info, force=True, step_infos=infos)
