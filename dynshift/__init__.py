"""dynshift: cross-domain offline RL data.

Importing the package registers the ``dynshift/*`` Gymnasium ids (``dynshift/Hopper-v0`` with a
``shift=`` kwarg, and one id per preset such as ``dynshift/Hopper-morph-v0``).
"""

from importlib.metadata import PackageNotFoundError, version

from dynshift.core import provenance as _provenance  # noqa: F401 (pins the commit at start)
from dynshift.core.errors import DynshiftError
from dynshift.envs import (
    BASE_ENVS,
    PRESETS,
    Preset,
    ShiftOp,
    ShiftSpec,
    build_env,
    get_preset,
    make_env,
    register_envs,
)

try:
    __version__ = version("dynshift")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"

register_envs()

__all__ = [
    "BASE_ENVS",
    "PRESETS",
    "DynshiftError",
    "Preset",
    "ShiftOp",
    "ShiftSpec",
    "__version__",
    "build_env",
    "get_preset",
    "make_env",
    "register_envs",
]
