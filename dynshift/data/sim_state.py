"""The MuJoCo simulator state of every recorded step, so the step can be replayed elsewhere.

An observation is not a full state (Hopper's hides the x position, every task hides MuJoCo's
solver warm start), so a transition cannot be re-simulated from the data alone. dynshift
records, for every transition, MuJoCo's state before and after the step: time, qpos, qvel, act
(and the rest of `mjSTATE_FULLPHYSICS`) plus the constraint solver's warm start
(`mjSTATE_WARMSTART`), which is what makes a replayed step bit-identical. Controls come from
the recorded action, and these tasks apply no other forces, so nothing else is needed.

Cost: 2 x `state_size` float64 values per transition; Hopper 2 x 19 x 8 = 304 bytes,
Walker2d 2 x 28 x 8 = 448 bytes, HalfCheetah 2 x 28 x 8 = 448 bytes (observations are 88-136
bytes), i.e. a dataset with states is about three to four times the size of one without.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium
import mujoco
import numpy as np

from dynshift.core.errors import DynshiftError

STATE_SPEC = int(mujoco.mjtState.mjSTATE_FULLPHYSICS) | int(mujoco.mjtState.mjSTATE_WARMSTART)
STATE_KEY = "sim_state"  # Minari info key, one value per observation


@dataclass(frozen=True)
class SimStates:
    """MuJoCo states around each transition, aligned with `Transitions` rows.

    Attributes:
        before: (N, state_size) the state the step started from (observation s).
        after: (N, state_size) the state it ended in (observation s').
    """

    before: np.ndarray
    after: np.ndarray

    def __len__(self) -> int:
        return len(self.before)


def concatenate_states(parts: list[SimStates]) -> SimStates:
    return SimStates(
        np.concatenate([p.before for p in parts]), np.concatenate([p.after for p in parts])
    )


def mujoco_env(env: gymnasium.Env) -> Any:
    """The Gymnasium `MujocoEnv` under every wrapper (the object holding model and data)."""
    raw = env.unwrapped
    if not hasattr(raw, "model") or not hasattr(raw, "data"):
        raise DynshiftError(f"{env.spec.id if env.spec else env} is not a MuJoCo env")
    return raw


def state_size(env: gymnasium.Env) -> int:
    return int(mujoco.mj_stateSize(mujoco_env(env).model, STATE_SPEC))


def get_state(env: gymnasium.Env) -> np.ndarray:
    raw = mujoco_env(env)
    state = np.empty(mujoco.mj_stateSize(raw.model, STATE_SPEC))
    mujoco.mj_getState(raw.model, raw.data, state, STATE_SPEC)
    return state


def set_state(env: gymnasium.Env, state: np.ndarray) -> None:
    raw = mujoco_env(env)
    mujoco.mj_setState(raw.model, raw.data, np.ascontiguousarray(state), STATE_SPEC)


def state_provenance(env: gymnasium.Env) -> dict[str, Any]:
    """What a dataset's metadata says about its recorded states."""
    return {
        "key": STATE_KEY,
        "mjtState": STATE_SPEC,
        "parts": "mjSTATE_FULLPHYSICS | mjSTATE_WARMSTART (mj_getState layout)",
        "size": state_size(env),
        "per": "observation (Minari infos: index k is the state at observations[k])",
        "mujoco": mujoco.__version__,
    }


class StateRecorder(gymnasium.Wrapper):
    """Records the simulator state before and after every `step`, in step order.

    Used around SAC's training env, whose replay buffer holds the steps in the same order (one
    env, no wrap-around), so the recorded rows line up with the buffer's.
    """

    def __init__(self, env: gymnasium.Env) -> None:
        super().__init__(env)
        self.before: list[np.ndarray] = []
        self.after: list[np.ndarray] = []

    def step(self, action: Any) -> Any:
        self.before.append(get_state(self.env))
        result = self.env.step(action)
        self.after.append(get_state(self.env))
        return result

    def states(self) -> SimStates:
        size = state_size(self.env)
        if not self.before:
            return SimStates(np.empty((0, size)), np.empty((0, size)))
        return SimStates(np.stack(self.before), np.stack(self.after))
