"""The stock Gymnasium MuJoCo v5 tasks that shifts apply to (the target domains)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gymnasium

from dynshift.core.errors import DynshiftError, choices

ENV_TITLES = {"halfcheetah": "HalfCheetah", "hopper": "Hopper", "walker2d": "Walker2d"}
ASSETS = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets"


@dataclass(frozen=True)
class BaseEnv:
    """A stock Gymnasium MuJoCo v5 task that shifts apply to.

    Attributes:
        name: dynshift's name (``hopper``).
        gym_id: The stock Gymnasium id (``Hopper-v5``), the target domain.
        entry_point: The v5 env class.
        xml: The XML file v5 loads from Gymnasium's assets (Walker2d-v5 loads walker2d_v5.xml).
        d4rl_random: D4RL's random-policy reference return (gym v2).
        d4rl_expert: D4RL's expert reference return (gym v2).
    """

    name: str
    gym_id: str
    entry_point: str
    xml: str
    d4rl_random: float
    d4rl_expert: float

    @property
    def xml_path(self) -> Path:
        return ASSETS / self.xml


BASE_ENVS: dict[str, BaseEnv] = {
    "halfcheetah": BaseEnv(
        "halfcheetah",
        "HalfCheetah-v5",
        "gymnasium.envs.mujoco.half_cheetah_v5:HalfCheetahEnv",
        "half_cheetah.xml",
        -280.178953,
        12135.0,
    ),
    "hopper": BaseEnv(
        "hopper",
        "Hopper-v5",
        "gymnasium.envs.mujoco.hopper_v5:HopperEnv",
        "hopper.xml",
        -20.272305,
        3234.3,
    ),
    "walker2d": BaseEnv(
        "walker2d",
        "Walker2d-v5",
        "gymnasium.envs.mujoco.walker2d_v5:Walker2dEnv",
        "walker2d_v5.xml",
        1.629008,
        4592.3,
    ),
}
_ALIASES = {"half_cheetah": "halfcheetah", "half-cheetah": "halfcheetah", "walker": "walker2d"}


def get_base_env(name: str) -> BaseEnv:
    """The base env called `name` (case-insensitive, ``Hopper-v5`` accepted too)."""
    key = name.lower()
    key = _ALIASES.get(key, key)
    for base in BASE_ENVS.values():
        if key in (base.name, base.gym_id.lower()):
            return base
    raise DynshiftError(f"unknown env {name!r}; valid envs: {choices(BASE_ENVS)}")
