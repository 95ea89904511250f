"""`ShiftSpec`: an exact, portable description of how a source domain's dynamics differ.

A spec is a sequence of operations applied in order. Its string form is what users type and what
env specs and dataset metadata store, so it must round-trip exactly::

    mass:foot=0.5x;joint-range:foot_joint=-18,18;gravity=0.5x;action-noise:-1=0.05

Each operation is ``kind[:target]=value``. A value ending in ``x`` multiplies the model's current
value; otherwise it is absolute, in the units of the model's XML (Hopper and Walker2d give angles
in degrees, HalfCheetah in radians).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

from dynshift.errors import DynshiftError, choices


@dataclass(frozen=True)
class OpKind:
    """What one kind of operation accepts.

    Attributes:
        name: The spelling in a spec string.
        target: What the target names ("body", "joint", "geom", "action index") or None for an
            operation on the whole model.
        scale: Whether a multiplier (``2x``) is accepted.
        arity: The numbers of values an absolute value may have.
        positive: Whether absolute values (and multipliers) must be > 0.
        summary: One line for docs and error messages.
    """

    name: str
    target: str | None
    scale: bool
    arity: tuple[int, ...]
    positive: bool
    summary: str


OP_KINDS: dict[str, OpKind] = {
    k.name: k
    for k in (
        OpKind(
            "mass", "body", True, (1,), True, "body mass in kg (geometry kept, inertia follows)"
        ),
        OpKind("joint-range", "joint", True, (2,), False, "joint limits lo,hi in XML units"),
        OpKind("joint-pos", "joint", False, (3,), False, "joint anchor x,y,z in the body frame"),
        OpKind("geom-size", "geom", True, (1, 2, 3), True, "leading geom size values"),
        OpKind("geom-fromto", "geom", False, (6,), False, "capsule end points (replaces pos)"),
        OpKind("body-pos", "body", False, (3,), False, "body origin x,y,z in the parent frame"),
        OpKind("damping", "joint", True, (1,), False, "joint damping"),
        OpKind("gravity", None, True, (3,), False, "gravity vector x,y,z"),
        OpKind("friction", None, True, (), True, "friction of every geom and the floor"),
        OpKind("action-noise", "action index", False, (1,), True, "uniform noise half-width"),
    )
}


def format_number(x: float) -> str:
    """Shortest exact decimal form, so that ``float(format_number(x)) == x``."""
    text = repr(float(x))
    return text[:-2] if text.endswith(".0") else text


def _parse_number(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise DynshiftError(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise DynshiftError(f"{where}: {text!r} is not a finite number")
    return value


@dataclass(frozen=True)
class ShiftOp:
    """One operation of a spec.

    Attributes:
        kind: A key of `OP_KINDS`.
        target: Name of the body, joint or geom; the action index as text for action noise;
            None for whole-model operations.
        values: The absolute values, or the single multiplier when `scale` is True.
        scale: True when `values` holds a multiplier of the model's current value.
    """

    kind: str
    target: str | None
    values: tuple[float, ...]
    scale: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "values", tuple(float(v) for v in self.values))
        _validate(self)

    def __str__(self) -> str:
        head = self.kind if self.target is None else f"{self.kind}:{self.target}"
        body = ",".join(format_number(v) for v in self.values)
        return f"{head}={body}{'x' if self.scale else ''}"

    @property
    def action_index(self) -> int:
        """The action dimension of an action-noise op (negative indices count from the end)."""
        assert self.target is not None
        return int(self.target)

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "target": self.target,
            "values": list(self.values),
            "scale": self.scale,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ShiftOp:
        try:
            return cls(data["kind"], data.get("target"), tuple(data["values"]), data["scale"])
        except (KeyError, TypeError) as exc:
            raise DynshiftError(f"malformed shift op {data!r}: missing or bad {exc}") from None

    @classmethod
    def parse(cls, text: str) -> ShiftOp:
        where = f"shift op {text!r}"
        head, sep, value = text.partition("=")
        if not sep or not value.strip():
            raise DynshiftError(f"{where}: expected kind[:target]=value, e.g. mass:foot=0.5x")
        kind, _, target = head.strip().partition(":")
        value = value.strip()
        scale = value.lower().endswith("x")
        if scale:
            value = value[:-1]
        values = tuple(_parse_number(v.strip(), where) for v in value.split(","))
        return cls(kind.strip(), target.strip() or None, values, scale)


def _validate(op: ShiftOp) -> None:
    where = f"shift op {op.kind}"
    spec = OP_KINDS.get(op.kind)
    if spec is None:
        raise DynshiftError(f"unknown shift kind {op.kind!r}; valid kinds: {choices(OP_KINDS)}")
    if spec.target is None and op.target is not None:
        raise DynshiftError(f"{where} takes no target (write {op.kind}=...), got {op.target!r}")
    if spec.target is not None and not op.target:
        raise DynshiftError(f"{where} needs a {spec.target}: {op.kind}:NAME=...")
    if spec.target == "action index":
        try:
            int(op.target or "")
        except ValueError:
            raise DynshiftError(
                f"{where}: target must be an integer index, got {op.target!r}"
            ) from None
    if not all(math.isfinite(v) for v in op.values):
        raise DynshiftError(f"{where}: values must be finite, got {op.values}")
    if op.scale:
        if not spec.scale:
            raise DynshiftError(f"{where} does not take a multiplier ('x'); give absolute values")
        if len(op.values) != 1:
            raise DynshiftError(f"{where}: a multiplier is one number, got {len(op.values)}")
        if op.values[0] <= 0 and op.kind != "gravity":
            raise DynshiftError(f"{where}: the multiplier must be > 0, got {op.values[0]}")
        return
    if not spec.arity:
        raise DynshiftError(f"{where} only takes a multiplier, e.g. {op.kind}=2x")
    if len(op.values) not in spec.arity:
        expected = " or ".join(str(n) for n in spec.arity)
        raise DynshiftError(f"{where}: expected {expected} value(s), got {len(op.values)}")
    if spec.positive and any(v <= 0 for v in op.values):
        raise DynshiftError(f"{where}: values must be > 0, got {op.values}")
    if op.kind == "damping" and op.values[0] < 0:
        raise DynshiftError(f"{where}: damping must be >= 0, got {op.values[0]}")
    if op.kind == "joint-range" and op.values[0] > op.values[1]:
        raise DynshiftError(f"{where}: range lo must be <= hi, got {op.values}")


@dataclass(frozen=True)
class ShiftSpec:
    """An ordered, immutable list of operations; the empty spec is the stock model.

    Attributes:
        ops: Operations applied in order; later ones see the effect of earlier ones.
    """

    ops: tuple[ShiftOp, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        object.__setattr__(self, "ops", tuple(self.ops))

    def __str__(self) -> str:
        return ";".join(str(op) for op in self.ops)

    def __bool__(self) -> bool:
        return bool(self.ops)

    @property
    def xml_ops(self) -> tuple[ShiftOp, ...]:
        """The operations that change the MuJoCo model (everything but action noise)."""
        return tuple(op for op in self.ops if op.kind != "action-noise")

    @property
    def action_noise(self) -> tuple[ShiftOp, ...]:
        """The operations applied by the action-noise wrapper."""
        return tuple(op for op in self.ops if op.kind == "action-noise")

    @classmethod
    def parse(cls, text: str) -> ShiftSpec:
        """Parses the string form; an empty string is the empty spec."""
        parts = [p.strip() for p in text.split(";")]
        return cls(tuple(ShiftOp.parse(p) for p in parts if p))

    def to_dict(self) -> dict[str, Any]:
        return {"spec": str(self), "ops": [op.to_dict() for op in self.ops]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ShiftSpec:
        if not isinstance(data, dict) or not isinstance(data.get("ops"), list):
            raise DynshiftError("malformed shift JSON: expected an object with an 'ops' list")
        return cls(tuple(ShiftOp.from_dict(op) for op in data["ops"]))

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> ShiftSpec:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise DynshiftError(f"malformed shift JSON: {exc}") from None
        return cls.from_dict(data)


def as_spec(shift: ShiftSpec | str | None) -> ShiftSpec:
    """Accepts the forms users pass around: a spec, its string form, or None for no shift."""
    if shift is None:
        return ShiftSpec()
    if isinstance(shift, ShiftSpec):
        return shift
    if isinstance(shift, str):
        return ShiftSpec.parse(shift)
    raise DynshiftError(f"a shift must be a ShiftSpec or a spec string, got {type(shift).__name__}")
