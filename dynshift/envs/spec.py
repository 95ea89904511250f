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

from dynshift.core.errors import DynshiftError
from dynshift.core.text import format_number
from dynshift.envs.kinds import KINDS, validate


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
        kind: A name in `dynshift.envs.kinds.KINDS`.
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
        validate(self)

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
        """The JSON form stored in shift.json and provenance."""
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
        """Parses ``kind[:target]=value`` (a trailing ``x`` makes the value a multiplier)."""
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
        return tuple(op for op in self.ops if KINDS.get(op.kind).apply is not None)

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
