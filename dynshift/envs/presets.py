"""The named shifts: the IGDF paper's twelve and severity families beyond it.

Presets are generated here, in code, and everything else (the catalogue in docs/, the XML in
xml_variants/, the registered Gymnasium ids) is generated from them.
"""

from __future__ import annotations

from dataclasses import dataclass

from dynshift.core.errors import DynshiftError, choices
from dynshift.envs.base import ENV_TITLES
from dynshift.envs.spec import ShiftSpec


@dataclass(frozen=True)
class Preset:
    """A named source domain.

    Attributes:
        name: The CLI name, ``<env>-<variant>`` (``hopper-morph``).
        env: The base environment (a key of `ENV_TITLES`).
        family: The kind of shift (mass, joint-noise, broken, morph, gravity, friction,
            kinematic, morphology, head-sweep).
        shift: What changes.
        description: One sentence for catalogues.
        paper: Whether the IGDF paper uses this exact shift.
    """

    name: str
    env: str
    family: str
    shift: ShiftSpec
    description: str
    paper: bool = False

    @property
    def variant(self) -> str:
        return self.name[len(self.env) + 1 :]

    @property
    def gym_id(self) -> str:
        """The registered Gymnasium id, e.g. ``dynshift/Hopper-morph-v0``."""
        return f"dynshift/{ENV_TITLES[self.env]}-{self.variant}-v0"


def _r(x: float) -> float:
    return round(x, 6)


def _spec(text: str) -> ShiftSpec:
    return ShiftSpec.parse(text)


def _paper_presets() -> list[Preset]:
    noise = "action-noise:-1=0.05"
    noise_doc = "uniform noise in [-0.05, 0.05] on the last action dimension"
    return [
        Preset(
            "halfcheetah-mass",
            "halfcheetah",
            "mass",
            _spec("mass:bfoot=0.5x"),
            "back foot (body 4) mass x0.5",
            True,
        ),
        Preset(
            "halfcheetah-joint-noise", "halfcheetah", "joint-noise", _spec(noise), noise_doc, True
        ),
        Preset(
            "halfcheetah-broken",
            "halfcheetah",
            "broken",
            _spec("joint-range:bthigh=-0.0052,0.0105"),
            "broken back thigh: range [-0.52, 1.05] -> [-0.0052, 0.0105] rad",
            True,
        ),
        Preset(
            "halfcheetah-morph",
            "halfcheetah",
            "morph",
            _spec(
                "geom-fromto:bthigh=0,0,0,-0.0001,0,-0.0001;body-pos:bshin=-0.0001,0,-0.0001;"
                "geom-fromto:fthigh=0,0,0,0.0001,0,0.0001;body-pos:fshin=0.0001,0,0.0001"
            ),
            "no thighs: both thigh capsules shrunk to 1e-4, shins moved up to the hips",
            True,
        ),
        Preset(
            "hopper-mass",
            "hopper",
            "mass",
            _spec("mass:foot=0.5x"),
            "foot (last body) mass x0.5",
            True,
        ),
        Preset("hopper-joint-noise", "hopper", "joint-noise", _spec(noise), noise_doc, True),
        Preset(
            "hopper-broken",
            "hopper",
            "broken",
            _spec("joint-range:thigh_joint=-0.15,0;joint-range:foot_joint=-18,18"),
            "broken joints: thigh [-150, 0] -> [-0.15, 0] deg, foot [-45, 45] -> [-18, 18] deg",
            True,
        ),
        Preset(
            "hopper-morph",
            "hopper",
            "morph",
            _spec("geom-size:torso_geom=0.125"),
            "big head: torso capsule radius 0.05 -> 0.125",
            True,
        ),
        Preset(
            "walker2d-mass",
            "walker2d",
            "mass",
            _spec("mass:foot_left=0.5x"),
            "left foot (last body) mass x0.5",
            True,
        ),
        Preset("walker2d-joint-noise", "walker2d", "joint-noise", _spec(noise), noise_doc, True),
        Preset(
            "walker2d-broken",
            "walker2d",
            "broken",
            _spec("joint-range:foot_joint=-0.45,0.45"),
            "broken right foot: range [-45, 45] -> [-0.45, 0.45] deg",
            True,
        ),
        Preset(
            "walker2d-morph",
            "walker2d",
            "morph",
            _walker_thigh(0.005),
            "no right thigh: thigh 0.45 -> 0.005 m, lower leg lengthened, foot 0.2 m higher",
            True,
        ),
    ]


def _walker_thigh(thigh: float) -> ShiftSpec:
    """The paper's right-thigh edit, parameterised by the thigh's length (stock 0.45 m).

    The paper (in Walker2d-v2's global coordinates) shrinks the thigh to 0.005 m, starts the
    lower leg at the new knee and raises the foot by 0.2 m. In v5's local coordinates that is:
    the leg body moves to the new knee, its capsule spans knee -> stock-height foot joint + raise,
    and the foot body keeps its own frame. Shorter thighs in between raise the foot in proportion.
    """
    raise_ = _r(0.2 * (0.45 - thigh) / 0.445)
    knee = 1.05 - thigh  # world height of the knee at the initial pose
    ankle = 0.1 + raise_
    return _spec(
        f"geom-fromto:thigh_geom=0,0,0,0,0,{_r(-thigh)};body-pos:leg=0,0,{_r(-thigh)};"
        f"joint-pos:leg_joint=0,0,0;geom-fromto:leg_geom=0,0,0,0,0,{_r(ankle - knee)};"
        f"body-pos:foot=0.2,0,{_r(raise_ - knee)}"
    )


def _cheetah_thighs(c: float) -> ShiftSpec:
    """Both thighs as capsules from hip to knee, the knee pulled to `c` of its stock offset."""
    bk, fk = (0.16 * c, -0.25 * c), (-0.14 * c, -0.24 * c)
    return _spec(
        f"geom-fromto:bthigh=0,0,0,{_r(bk[0])},0,{_r(bk[1])};body-pos:bshin={_r(bk[0])},0,{_r(bk[1])};"
        f"geom-fromto:fthigh=0,0,0,{_r(fk[0])},0,{_r(fk[1])};body-pos:fshin={_r(fk[0])},0,{_r(fk[1])}"
    )


_KINEMATIC_PAIRS = {
    "halfcheetah": ("bthigh", "fthigh"),
    "hopper": ("thigh_joint", "foot_joint"),
    "walker2d": ("foot_joint", "foot_left_joint"),
}
_SEVERITY = {"easy": 0.8, "medium": 0.5, "hard": 0.2}
_FACTORS = (0.1, 0.5, 2.0, 5.0)


def _family_presets(env: str) -> list[Preset]:
    presets = []
    for f in _FACTORS:
        presets.append(
            Preset(
                f"{env}-gravity-{f:g}", env, "gravity", _spec(f"gravity={f:g}x"), f"gravity x{f:g}"
            )
        )
        presets.append(
            Preset(
                f"{env}-friction-{f:g}",
                env,
                "friction",
                _spec(f"friction={f:g}x"),
                f"friction of every geom and the floor x{f:g}",
            )
        )
    a, b = _KINEMATIC_PAIRS[env]
    for level, f in _SEVERITY.items():
        presets.append(
            Preset(
                f"{env}-kinematic-{level}",
                env,
                "kinematic",
                _spec(f"joint-range:{a}={f:g}x;joint-range:{b}={f:g}x"),
                f"{a} and {b} ranges x{f:g}",
            )
        )
    morph = _morphology(env)
    for level, (spec, doc) in morph.items():
        presets.append(Preset(f"{env}-morphology-{level}", env, "morphology", spec, doc))
    return presets


def _morphology(env: str) -> dict[str, tuple[ShiftSpec, str]]:
    if env == "hopper":
        return {
            lvl: (_spec(f"geom-size:torso_geom={r:g}"), f"head radius 0.05 -> {r:g}")
            for lvl, r in (("easy", 0.075), ("medium", 0.1), ("hard", 0.125))
        }
    if env == "walker2d":
        return {
            lvl: (_walker_thigh(t), f"right thigh 0.45 -> {t:g} m, lower leg lengthened")
            for lvl, t in (("easy", 0.3), ("medium", 0.15), ("hard", 0.005))
        }
    levels = {
        lvl: (_cheetah_thighs(c), f"thighs shortened to {c:g} of the hip-knee distance")
        for lvl, c in (("easy", 0.66), ("medium", 0.33))
    }
    paper = next(p for p in _paper_presets() if p.name == "halfcheetah-morph")
    levels["hard"] = (paper.shift, "no thighs (the paper's morph)")
    return levels


def _head_sweep() -> list[Preset]:
    radii = (0.0625, 0.075, 0.0875, 0.1, 0.1125, 0.125)
    return [
        Preset(
            f"hopper-head-{r:g}",
            "hopper",
            "head-sweep",
            _spec(f"geom-size:torso_geom={r:g}"),
            f"head radius 0.05 -> {r:g} (the paper's Figure 1b sweep)",
        )
        for r in radii
    ]


def _all_presets() -> dict[str, Preset]:
    presets = _paper_presets()
    for env in ENV_TITLES:
        presets += _family_presets(env)
    presets += _head_sweep()
    return {p.name: p for p in presets}


PRESETS: dict[str, Preset] = _all_presets()


def get_preset(name: str) -> Preset:
    """The preset called `name`, or an error that lists every preset."""
    try:
        return PRESETS[name]
    except KeyError:
        raise DynshiftError(f"unknown preset {name!r}; valid presets: {choices(PRESETS)}") from None


def resolve_preset(env: str, name: str) -> Preset:
    """Accepts a preset's full name or its variant relative to `env` (``morph`` for hopper)."""
    if name in PRESETS:
        preset = PRESETS[name]
    else:
        preset = get_preset(f"{env}-{name}") if f"{env}-{name}" in PRESETS else get_preset(name)
    if preset.env != env:
        raise DynshiftError(f"preset {preset.name!r} is for {preset.env}, not {env}")
    return preset
