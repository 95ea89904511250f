"""Shifted Gymnasium MuJoCo v5 environments, built from a `ShiftSpec` and registered by id.

The patched XML is generated from the spec when an env is built and cached by content hash, so
an env spec's kwargs hold only ``base_env`` and the spec string: ``env.spec.to_json()`` rebuilds
the same dynamics on any machine with dynshift installed, and no machine path ever leaks into a
dataset.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any, cast

import gymnasium
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from gymnasium.spaces import Box

from dynshift.core.errors import DynshiftError
from dynshift.core.files import atomic_write_text
from dynshift.envs.base import BASE_ENVS, ENV_TITLES, BaseEnv, get_base_env
from dynshift.envs.patch import check_compiles, patch_base
from dynshift.envs.presets import PRESETS, get_preset
from dynshift.envs.spec import ShiftSpec, as_spec


def resolve(name: str, shift: ShiftSpec | str | None = None) -> tuple[BaseEnv, ShiftSpec]:
    """Turns a preset name or an env name plus an optional shift into (base env, spec)."""
    if name in PRESETS:
        if shift:
            raise DynshiftError(f"{name!r} is a preset; give either a preset or an env + shift")
        preset = PRESETS[name]
        return BASE_ENVS[preset.env], preset.shift
    try:
        return get_base_env(name), as_spec(shift)
    except DynshiftError:
        if "-" in name and name.split("-")[0] in BASE_ENVS:
            get_preset(name)  # raises with the list of presets
        raise


# --- XML generation -----------------------------------------------------------------------


def cache_dir() -> Path:
    """Where generated XML lives: $DYNSHIFT_CACHE, else ~/.cache/dynshift."""
    root = os.environ.get("DYNSHIFT_CACHE") or Path.home() / ".cache" / "dynshift"
    return Path(root) / "xml"


def xml_file(base: BaseEnv, spec: ShiftSpec) -> str:
    """An XML path for the v5 env: the stock asset when nothing in the model changes."""
    if not spec.xml_ops:
        return str(base.xml_path)
    text = patch_base(base, spec).text
    digest = hashlib.sha256(text.encode()).hexdigest()[:20]
    path = cache_dir() / f"{base.name}-{digest}.xml"
    if not path.exists():
        check_compiles(text, spec)
        atomic_write_text(path, text)
    return str(path)


# --- env construction ---------------------------------------------------------------------


class ActionNoise(gymnasium.Wrapper):
    """Adds uniform noise to chosen action dimensions before the simulator executes them.

    This is the paper's joint-noise shift. The agent (and any dataset recorded from it) sees the
    clean action; only the executed control is perturbed. The noise stream is seeded by
    ``reset(seed=...)``, so a seeded rollout is reproducible. MuJoCo clamps the control to
    ``ctrlrange`` as it would any action.
    """

    def __init__(self, env: gymnasium.Env, noise: dict[int, float]) -> None:
        super().__init__(env)
        n = cast(Box, env.action_space).shape[0]
        for index in noise:
            if not -n <= index < n:
                raise DynshiftError(f"action-noise index {index} out of range for {n} actions")
        self._scale = np.zeros(n)
        for index, half_width in noise.items():
            self._scale[index] = half_width
        self._rng = np.random.default_rng()

    @property
    def spec(self) -> Any:  # type: ignore[override]
        # The noise is part of the env its entry point builds, not an extra wrapper to replay.
        return self.env.spec

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        return self.env.reset(seed=seed, options=options)

    def noisy(self, action: np.ndarray) -> np.ndarray:
        """The action the simulator executes."""
        noise = self._rng.uniform(-1.0, 1.0, size=self._scale.shape) * self._scale
        return np.asarray(action, dtype=np.float64) + noise

    def step(self, action: np.ndarray) -> Any:
        return self.env.step(self.noisy(action))


def build_env(
    base: BaseEnv, spec: ShiftSpec, xml_path: str | None = None, **kwargs: Any
) -> gymnasium.Env:
    """The raw v5 env (no TimeLimit or checker wrappers) with `spec` applied.

    Args:
        base: Which task.
        spec: The shift; its XML part selects the model file, its action-noise part a wrapper.
        xml_path: A model file to use instead of generating one (a user's own patched model).
        **kwargs: Passed to the v5 env class (``frame_skip``, ``render_mode``, ...).
    """
    if "xml_file" in kwargs:
        raise DynshiftError("xml_file is set by the shift; pass shift=... instead")
    env_class = gymnasium.envs.registration.load_env_creator(base.entry_point)
    env = cast(gymnasium.Env, env_class(xml_file=xml_path or xml_file(base, spec), **kwargs))
    if spec.action_noise:
        env = ActionNoise(env, {op.action_index: op.values[0] for op in spec.action_noise})
    return env


def make_shifted(base_env: str, shift: str = "", **kwargs: Any) -> gymnasium.Env:
    """Gymnasium entry point of every ``dynshift/*`` id; kwargs are what the env spec stores."""
    return build_env(get_base_env(base_env), ShiftSpec.parse(shift), **kwargs)


make_shifted.metadata = MujocoEnv.metadata  # type: ignore[attr-defined]


def make_env(name: str, shift: ShiftSpec | str | None = None, **kwargs: Any) -> gymnasium.Env:
    """A shifted env with Gymnasium's standard wrappers (TimeLimit 1000, order and env checks).

    Args:
        name: A preset (``hopper-morph``) or a base env (``hopper``, ``Hopper-v5``).
        shift: With a base env: the shift, as a spec or its string form. None gives stock dynamics.
        **kwargs: Passed on to the v5 env class (``render_mode``, ``reset_noise_scale``, ...).

    Example:
        >>> env = make_env("hopper", shift="mass:foot=0.5x")
        >>> env.spec.kwargs["shift"]
        'mass:foot=0.5x'
    """
    if name in PRESETS and not shift:
        return gymnasium.make(PRESETS[name].gym_id, **kwargs)
    base, spec = resolve(name, shift)
    return gymnasium.make(f"dynshift/{ENV_TITLES[base.name]}-v0", shift=str(spec), **kwargs)


def space_mismatch(a: gymnasium.Env, b: gymnasium.Env) -> tuple[str, Any, Any] | None:
    """The first of observation and action space whose shapes differ: (name, a's, b's)."""
    for what in ("observation_space", "action_space"):
        shape_a, shape_b = getattr(a, what).shape, getattr(b, what).shape
        if shape_a != shape_b:
            return what, shape_a, shape_b
    return None


def register_envs() -> None:
    """Registers ``dynshift/<Env>-v0`` (taking ``shift=``) and one id per preset."""
    for base in BASE_ENVS.values():
        _register(f"dynshift/{ENV_TITLES[base.name]}-v0", base.name, "")
    for preset in PRESETS.values():
        _register(preset.gym_id, preset.env, str(preset.shift))


def _register(gym_id: str, base_env: str, shift: str) -> None:
    if gym_id in gymnasium.registry:
        return
    gymnasium.register(
        id=gym_id,
        entry_point="dynshift.envs:make_shifted",  # stored in datasets' env specs: keep it
        max_episode_steps=1000,
        kwargs={"base_env": base_env, "shift": shift},
    )
