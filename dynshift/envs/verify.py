"""Proof that a shift changes the dynamics, and what it changes in the compiled model.

The verification puts the target and the source simulator in the same state, applies the same
action, steps once and compares the next observations. It isolates the dynamics from the
behaviour policy and from compounding error, so a shift that silently does nothing (a friction
scale under the floor's value, a mass undone by ``settotalmass``) shows up as a zero.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, cast

import gymnasium
import mujoco
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from gymnasium.spaces import Box

from dynshift.core.errors import DynshiftError
from dynshift.envs.base import BaseEnv
from dynshift.envs.build import build_env
from dynshift.envs.patch import quiet_warnings
from dynshift.envs.spec import ShiftSpec

NOOP_TOLERANCE = 1e-6  # mean normalised difference below this counts as "no effect"


@dataclass(frozen=True)
class Verification:
    """The one-step effect of a shift, in units of the target's per-dimension state std.

    Attributes:
        n_states: How many target states were compared.
        mean_diff: Mean over states of mean_d |s'_src - s'_tgt|_d / std_d.
        max_diff: The largest per-state value of the same quantity.
        step_scale: Mean over states of mean_d |s'_tgt - s|_d / std_d: how far a normal step
            moves, so `mean_diff / step_scale` says how visible the shift is in one transition.
        per_dim: mean over states of |s'_src - s'_tgt|_d / std_d for each observation dimension.
    """

    n_states: int
    mean_diff: float
    max_diff: float
    step_scale: float
    per_dim: tuple[float, ...]

    @property
    def relative(self) -> float:
        """The shift's effect as a fraction of a normal step's movement."""
        return self.mean_diff / self.step_scale if self.step_scale > 0 else float("inf")

    @property
    def is_noop(self) -> bool:
        return self.mean_diff < NOOP_TOLERANCE

    def summary(self) -> str:
        return (
            f"one-step effect over {self.n_states} target states: mean {self.mean_diff:.4g} std, "
            f"max {self.max_diff:.4g} std per dimension ({100 * self.relative:.3g}% of a "
            f"normal step, which moves {self.step_scale:.3g} std)"
        )

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "relative": self.relative}


def target_states(
    env: gymnasium.Env, n: int, seed: int, hold: int = 8
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(qpos, qvel, action) of `n` states a random policy reaches in `env`.

    Each uniform random action is held for `hold` steps: white-noise actions barely move the
    joints, so they never reach the joint limits that kinematic shifts change.
    """
    raw = cast(MujocoEnv, env.unwrapped)
    space = cast(Box, env.action_space)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    qpos, qvel, actions = [], [], []
    for i in range(n):
        if i % hold == 0:
            action = rng.uniform(space.low, space.high)
        qpos.append(raw.data.qpos.copy())
        qvel.append(raw.data.qvel.copy())
        actions.append(action)
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return np.array(qpos), np.array(qvel), np.array(actions)


def _step_from(env: gymnasium.Env, qpos: np.ndarray, qvel: np.ndarray, a: np.ndarray) -> np.ndarray:
    cast(MujocoEnv, env.unwrapped).set_state(qpos, qvel)
    return np.asarray(env.step(a)[0])


def verify_envs(
    target: gymnasium.Env, source: gymnasium.Env, n_states: int = 500, seed: int = 0
) -> Verification:
    """Compares one step of `source` with one of `target` from the same states and actions.

    Both envs must be raw (`build_env`), so stepping after `set_state` is not counted by a
    TimeLimit. The source is stepped through its own wrappers, so action noise is included.
    """
    raw_target, raw_source = cast(MujocoEnv, target.unwrapped), cast(MujocoEnv, source.unwrapped)
    if raw_target.model.nq != raw_source.model.nq:
        raise ValueError("source and target models have different numbers of joints")
    qpos, qvel, actions = target_states(target, n_states, seed)
    rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    with quiet_warnings():
        source.reset(seed=seed + 1)
        for q, v, a in zip(qpos, qvel, actions, strict=True):
            raw_target.set_state(q, v)
            obs = raw_target._get_obs()  # type: ignore[attr-defined]
            rows.append((obs, _step_from(target, q, v, a), _step_from(source, q, v, a)))
    check_stable(raw_source)
    s, s_tgt, s_src = (np.array(column) for column in zip(*rows, strict=True))
    std = np.maximum(s_tgt.std(axis=0), 1e-8)
    diff = np.abs(s_src - s_tgt) / std
    per_state = diff.mean(axis=1)
    return Verification(
        n_states=n_states,
        mean_diff=float(per_state.mean()),
        max_diff=float(per_state.max()),
        step_scale=float((np.abs(s_tgt - s) / std).mean()),
        per_dim=tuple(float(x) for x in diff.mean(axis=0)),
    )


UNSTABLE = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL,
            mujoco.mjtWarning.mjWARN_BADQPOS)  # fmt: skip


def check_stable(env: MujocoEnv) -> None:
    """Refuses a model whose steps MuJoCo had to reset (NaN, Inf or huge values in the state):
    a finite but absurd setting (damping 1e308) compiles and then steps nothing but garbage.

    Raises:
        DynshiftError: naming the state that blew up.
    """
    bad = [w.name[len("mjWARN_BAD") :].lower() for w in UNSTABLE if env.data.warning[w].number]
    if bad:
        raise DynshiftError(
            "the shifted model's simulation is unstable: MuJoCo found NaN, Inf or huge values "
            f"in its {' and '.join(bad)} within one step (a factor too large?)"
        )


def verify_shift(
    base: BaseEnv,
    spec: ShiftSpec,
    n_states: int = 500,
    seed: int = 0,
    target_xml: str | None = None,
    source_xml: str | None = None,
) -> Verification:
    """`verify_envs` for the stock task (or a user's base model) against its shifted version."""
    with quiet_warnings():  # building a model that steps garbage warns as it resets
        target = build_env(base, ShiftSpec(), xml_path=target_xml)
        source = build_env(base, spec, xml_path=source_xml)
    try:
        return verify_envs(target, source, n_states=n_states, seed=seed)
    finally:
        target.close()
        source.close()


# --- compiled consequences ----------------------------------------------------------------


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(model, obj, i) or f"#{i}"


def _fmt(values: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in np.atleast_1d(values)) + "]"


def compiled_changes(base: mujoco.MjModel, shifted: mujoco.MjModel) -> list[str]:
    """What the compiled model holds differently: masses, ranges (rad and deg), sizes, physics.

    This is the truth a user should see, beyond the XML edit: the big Hopper head also makes the
    torso 7.6x heavier, and a joint range given in degrees is shown in radians too.
    """
    lines = []
    body, joint, geom = (
        mujoco.mjtObj.mjOBJ_BODY,
        mujoco.mjtObj.mjOBJ_JOINT,
        mujoco.mjtObj.mjOBJ_GEOM,
    )
    for i in range(min(base.nbody, shifted.nbody)):
        a, b = base.body_mass[i], shifted.body_mass[i]
        if not np.isclose(a, b, rtol=1e-9, atol=1e-12):
            lines.append(f"body {_name(base, body, i)} mass {a:.6g} -> {b:.6g} kg (x{b / a:.4g})")
    for i in range(min(base.njnt, shifted.njnt)):
        a, b = base.jnt_range[i], shifted.jnt_range[i]
        if not np.allclose(a, b, rtol=1e-9, atol=1e-12):
            hinge = base.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE
            text = f"joint {_name(base, joint, i)} range {_fmt(a)} -> {_fmt(b)}"
            lines.append(
                text
                + (f" rad = {_fmt(np.degrees(a))} -> {_fmt(np.degrees(b))} deg" if hinge else " m")
            )
        a, b = base.dof_damping[base.jnt_dofadr[i]], shifted.dof_damping[shifted.jnt_dofadr[i]]
        if not np.isclose(a, b):
            lines.append(f"joint {_name(base, joint, i)} damping {a:.6g} -> {b:.6g}")
    for i in range(min(base.ngeom, shifted.ngeom)):
        a, b = base.geom_size[i], shifted.geom_size[i]
        if not np.allclose(a, b, rtol=1e-9, atol=1e-12):
            lines.append(f"geom {_name(base, geom, i)} size {_fmt(a)} -> {_fmt(b)}")
    ratio = shifted.geom_friction[:, 0] / base.geom_friction[:, 0]
    if not np.allclose(ratio, 1.0):
        lines.append(
            f"geom friction x{ratio.min():.4g}..x{ratio.max():.4g} (all {base.ngeom} geoms)"
        )
    if not np.allclose(base.opt.gravity, shifted.opt.gravity):
        lines.append(f"gravity {_fmt(base.opt.gravity)} -> {_fmt(shifted.opt.gravity)}")
    return lines


def compiled_model_changes(base: BaseEnv, xml_text: str, base_xml: str | None = None) -> list[str]:
    """`compiled_changes` between the base model file and a patched model's text."""
    stock = mujoco.MjModel.from_xml_path(base_xml or str(base.xml_path))
    return compiled_changes(stock, mujoco.MjModel.from_xml_string(xml_text))
