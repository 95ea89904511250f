"""The shift kinds: each kind's grammar, validation and MJCF edit in one registry entry.

A kind says what its target names, which values it accepts and how it edits the model. Adding a
kind is one `KINDS.add(ShiftKind(...))` here (plus its test); the spec parser, the error
messages, `dynshift envs` and the docs read the table.

Friction needs care: MuJoCo combines two touching geoms' friction by taking the larger, so
scaling only the robot below the floor's value changes nothing. The friction shift scales every
geom, the floor included, and every default class, so each contact's friction scales by exactly
the factor.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from lxml import etree

from dynshift.core.errors import DynshiftError, choices
from dynshift.core.registry import Registry
from dynshift.core.text import format_number
from dynshift.envs.mjcf import (
    BUILTIN,
    Change,
    bake_settotalmass_if_set,
    compiled_body_mass,
    effective,
    find_named,
    floats,
    join,
    label,
    scale_body_mass,
    set_attr,
)

if TYPE_CHECKING:
    from dynshift.envs.spec import ShiftOp

Apply = Callable[[etree._Element, "ShiftOp"], list[Change]]
Check = Callable[["ShiftOp"], None]
_ORIENTATION = ("pos", "quat", "axisangle", "euler", "xyaxes", "zaxis")


@dataclass(frozen=True)
class ShiftKind:
    """One kind of operation: what it accepts and what it does.

    Attributes:
        name: The spelling in a spec string.
        target: What the target names ("body", "joint", "geom", "action index") or None for an
            operation on the whole model.
        scale: Whether a multiplier (``2x``) is accepted.
        arity: The numbers of values an absolute value may have (empty: multiplier only).
        positive: Whether absolute values (and multipliers) must be > 0.
        summary: One line for docs and error messages.
        apply: Edits the MJCF tree in place and returns the changes; None for a kind that is
            not a model edit (action noise acts in a wrapper).
        check: Extra validation beyond the generic rules (a range's order, say).
        negative_scale: Whether a multiplier may be <= 0 (gravity may be flipped).
    """

    name: str
    target: str | None
    scale: bool
    arity: tuple[int, ...]
    positive: bool
    summary: str
    apply: Apply | None
    check: Check | None = None
    negative_scale: bool = False


KINDS: Registry[ShiftKind] = Registry("shift kind")


def validate(op: ShiftOp) -> None:
    """The rules every op obeys, then its kind's own `check`."""
    where = f"shift op {op.kind}"
    if op.kind not in KINDS:
        raise DynshiftError(f"unknown shift kind {op.kind!r}; valid kinds: {choices(KINDS)}")
    kind = KINDS.get(op.kind)
    if kind.target is None and op.target is not None:
        raise DynshiftError(f"{where} takes no target (write {op.kind}=...), got {op.target!r}")
    if kind.target is not None and not op.target:
        raise DynshiftError(f"{where} needs a {kind.target}: {op.kind}:NAME=...")
    if not all(math.isfinite(v) for v in op.values):
        raise DynshiftError(f"{where}: values must be finite, got {op.values}")
    if op.scale:
        if not kind.scale:
            raise DynshiftError(f"{where} does not take a multiplier ('x'); give absolute values")
        if len(op.values) != 1:
            raise DynshiftError(f"{where}: a multiplier is one number, got {len(op.values)}")
        if op.values[0] <= 0 and not kind.negative_scale:
            raise DynshiftError(f"{where}: the multiplier must be > 0, got {op.values[0]}")
    else:
        if not kind.arity:
            raise DynshiftError(f"{where} only takes a multiplier, e.g. {op.kind}=2x")
        if len(op.values) not in kind.arity:
            expected = " or ".join(str(n) for n in kind.arity)
            raise DynshiftError(f"{where}: expected {expected} value(s), got {len(op.values)}")
        if kind.positive and any(v <= 0 for v in op.values):
            raise DynshiftError(f"{where}: values must be > 0, got {op.values}")
    if kind.check is not None:
        kind.check(op)


def _target(op: ShiftOp) -> str:
    assert op.target is not None  # validated: the kind has a target
    return op.target


def _scaled_or_absolute(old: str, op: ShiftOp) -> list[float]:
    return [v * op.values[0] for v in floats(old)] if op.scale else list(op.values)


# --- mass ---------------------------------------------------------------------------------


def _mass(root: etree._Element, op: ShiftOp) -> list[Change]:
    body = find_named(root, "body", _target(op))
    changes = bake_settotalmass_if_set(root)  # else settotalmass would undo the change
    factor = op.values[0] if op.scale else op.values[0] / compiled_body_mass(root, _target(op))
    return changes + scale_body_mass(root, body, factor)


KINDS.add(
    "mass",
    ShiftKind(
        "mass", "body", True, (1,), True, "body mass in kg (geometry kept, inertia follows)", _mass
    ),
)


# --- joints -------------------------------------------------------------------------------


def _joint_range(root: etree._Element, op: ShiftOp) -> list[Change]:
    joint = find_named(root, "joint", _target(op))
    old = effective(root, joint, "range") or BUILTIN[("joint", "range")]
    changes = [set_attr(joint, "range", join(_scaled_or_absolute(old, op)), old, label(joint))]
    if effective(root, joint, "limited") == "false":
        changes.append(set_attr(joint, "limited", "true", "false", label(joint)))
    return changes


def _check_range(op: ShiftOp) -> None:
    if not op.scale and op.values[0] > op.values[1]:
        raise DynshiftError(f"shift op {op.kind}: range lo must be <= hi, got {op.values}")


def _joint_pos(root: etree._Element, op: ShiftOp) -> list[Change]:
    joint = find_named(root, "joint", _target(op))
    return [set_attr(joint, "pos", join(op.values), effective(root, joint, "pos"), _target(op))]


def _damping(root: etree._Element, op: ShiftOp) -> list[Change]:
    joint = find_named(root, "joint", _target(op))
    old = effective(root, joint, "damping") or BUILTIN[("joint", "damping")]
    new = float(old) * op.values[0] if op.scale else op.values[0]
    return [set_attr(joint, "damping", format_number(new), old, _target(op))]


def _check_damping(op: ShiftOp) -> None:
    if not op.scale and op.values[0] < 0:
        raise DynshiftError(f"shift op {op.kind}: damping must be >= 0, got {op.values[0]}")


KINDS.add(
    "joint-range",
    ShiftKind(
        "joint-range",
        "joint",
        True,
        (2,),
        False,
        "joint limits lo,hi in XML units",
        _joint_range,
        check=_check_range,
    ),
)
KINDS.add(
    "joint-pos",
    ShiftKind(
        "joint-pos", "joint", False, (3,), False, "joint anchor x,y,z in the body frame", _joint_pos
    ),
)
KINDS.add(
    "damping",
    ShiftKind("damping", "joint", True, (1,), False, "joint damping", _damping, _check_damping),
)


# --- geometry -----------------------------------------------------------------------------


def _geom_size(root: etree._Element, op: ShiftOp) -> list[Change]:
    geom = find_named(root, "geom", _target(op))
    old = effective(root, geom, "size") or BUILTIN[("geom", "size")]
    current = floats(old)
    if op.scale:
        new = [v * op.values[0] for v in current]
    else:
        new = list(op.values) + current[len(op.values) :]
    return [set_attr(geom, "size", join(new), old, label(geom))]


def _geom_fromto(root: etree._Element, op: ShiftOp) -> list[Change]:
    geom = find_named(root, "geom", _target(op))
    name = label(geom)
    changes = []
    for attr in _ORIENTATION:
        if geom.get(attr) is not None:
            changes.append(Change("geom", name, attr, geom.attrib.pop(attr), "(removed)"))
    size = geom.get("size")
    if size is not None and len(size.split()) > 1 and geom.get("type") in ("capsule", "cylinder"):
        # With fromto, the length comes from the end points; only the radius is read.
        changes.append(set_attr(geom, "size", size.split()[0], size, name))
    changes.append(set_attr(geom, "fromto", join(op.values), geom.get("fromto"), name))
    return changes


def _body_pos(root: etree._Element, op: ShiftOp) -> list[Change]:
    body = find_named(root, "body", _target(op))
    return [set_attr(body, "pos", join(op.values), effective(root, body, "pos"), _target(op))]


KINDS.add(
    "geom-size",
    ShiftKind("geom-size", "geom", True, (1, 2, 3), True, "leading geom size values", _geom_size),
)
KINDS.add(
    "geom-fromto",
    ShiftKind(
        "geom-fromto", "geom", False, (6,), False, "capsule end points (replaces pos)", _geom_fromto
    ),
)
KINDS.add(
    "body-pos",
    ShiftKind(
        "body-pos", "body", False, (3,), False, "body origin x,y,z in the parent frame", _body_pos
    ),
)


# --- the whole model ----------------------------------------------------------------------


def _gravity(root: etree._Element, op: ShiftOp) -> list[Change]:
    option = root.find("option")
    if option is None:
        option = etree.SubElement(root, "option")
    old = effective(root, option, "gravity") or BUILTIN[("option", "gravity")]
    return [set_attr(option, "gravity", join(_scaled_or_absolute(old, op)), old, "option")]


def _friction(root: etree._Element, op: ShiftOp) -> list[Change]:
    factor = op.values[0]
    top = root.find("default")
    if top is None:
        top = etree.Element("default")
        root.insert(0, top)
    main_geom = top.find("geom")
    if main_geom is None:
        main_geom = etree.SubElement(top, "geom")
    if main_geom.get("friction") is None:
        main_geom.set("friction", BUILTIN[("geom", "friction")])
    targets = [g for g in root.iter("geom") if g.get("friction") is not None]
    targets += [p for p in root.iter("pair") if p.get("friction") is not None]
    changes = []
    for el in targets:
        old = el.get("friction")
        parent = el.getparent()
        name = label(el) if parent.tag != "default" else f"default {label(parent)}"
        changes.append(set_attr(el, "friction", join([v * factor for v in floats(old)]), old, name))
    return changes


MAX_ACTION_NOISE = 10.0  # half-widths; actions span [-1, 1], so 10 already drowns them


def _check_action_noise(op: ShiftOp) -> None:
    try:
        int(op.target or "")
    except ValueError:
        raise DynshiftError(
            f"shift op {op.kind}: target must be an integer index, got {op.target!r}"
        ) from None
    if any(v > MAX_ACTION_NOISE for v in op.values):
        raise DynshiftError(
            f"shift op {op.kind}: a noise half-width must be in (0, {MAX_ACTION_NOISE:g}] "
            f"(actions span [-1, 1]), got {op.values[0]:g}"
        )


KINDS.add(
    "gravity",
    ShiftKind(
        "gravity", None, True, (3,), False, "gravity vector x,y,z", _gravity, negative_scale=True
    ),
)
KINDS.add(
    "friction",
    ShiftKind("friction", None, True, (), True, "friction of every geom and the floor", _friction),
)
KINDS.add(
    "action-noise",
    ShiftKind(
        "action-noise",
        "action index",
        False,
        (1,),
        True,
        "uniform noise half-width",
        None,
        check=_check_action_noise,
    ),
)
