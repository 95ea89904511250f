"""Shifted environments: spec -> patched MJCF -> verified, registered Gymnasium env.

- `spec`: `ShiftSpec`/`ShiftOp`, the exact string form users type and datasets store.
- `kinds`: the registry of shift kinds (grammar, validation and MJCF edit of each).
- `mjcf`: safe MJCF parsing, default-class resolution, mass semantics.
- `patch`: a spec applied to a model file.
- `base`, `presets`: the stock v5 tasks and the named shifts.
- `build`: building and registering the ``dynshift/*`` Gymnasium ids.
- `verify`, `variants`, `catalogue`: proof of effect, the make-env writer, the preset catalogue.
"""

from dynshift.envs.base import BASE_ENVS, BaseEnv, get_base_env
from dynshift.envs.build import build_env, make_env, make_shifted, register_envs, resolve
from dynshift.envs.presets import PRESETS, Preset, get_preset
from dynshift.envs.spec import ShiftOp, ShiftSpec

__all__ = [
    "BASE_ENVS",
    "PRESETS",
    "BaseEnv",
    "Preset",
    "ShiftOp",
    "ShiftSpec",
    "build_env",
    "get_base_env",
    "get_preset",
    "make_env",
    "make_shifted",
    "register_envs",
    "resolve",
]
