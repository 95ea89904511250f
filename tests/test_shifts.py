from __future__ import annotations

import math
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dynshift import DynshiftError, ShiftOp, ShiftSpec
from dynshift.envs.kinds import KINDS, MAX_ACTION_NOISE

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
positive = st.floats(min_value=1e-6, max_value=1e6, allow_nan=False, allow_infinity=False)
names = st.builds(
    str.__add__,
    st.sampled_from("abfjtz"),
    st.text(alphabet="abcdefghijklmnopqrstuvwxyz_019", max_size=10),
)


@st.composite
def ops(draw: st.DrawFn) -> ShiftOp:
    kind = KINDS.get(draw(st.sampled_from(sorted(KINDS))))
    if kind.target is None:
        target = None
    elif kind.target == "action index":
        target = str(draw(st.integers(-6, 5)))
    else:
        target = draw(names)
    if kind.scale and (not kind.arity or draw(st.booleans())):
        return ShiftOp(kind.name, target, (draw(positive),), scale=True)
    n = draw(st.sampled_from(kind.arity))
    values = draw(st.lists(positive if kind.positive else finite, min_size=n, max_size=n))
    if kind.name == "joint-range":
        values = sorted(values)
    if kind.name == "damping":
        values = [abs(v) for v in values]
    if kind.name == "action-noise":  # a half-width of the actions' [-1, 1] scale
        values = [min(v, MAX_ACTION_NOISE) for v in values]
    return ShiftOp(kind.name, target, tuple(values))


@given(st.lists(ops(), max_size=5))
def test_string_form_round_trips_exactly(op_list: list[ShiftOp]) -> None:
    spec = ShiftSpec(tuple(op_list))
    assert ShiftSpec.parse(str(spec)) == spec


@given(st.lists(ops(), max_size=5))
def test_json_round_trips_and_specs_hash(op_list: list[ShiftOp]) -> None:
    spec = ShiftSpec(tuple(op_list))
    again = ShiftSpec.from_json(spec.to_json())
    assert again == spec
    assert hash(again) == hash(spec)


def test_parse_examples_from_the_docs() -> None:
    spec = ShiftSpec.parse(
        "mass:foot=0.5x; mass:foot=2.5;joint-range:foot_joint=-18,18;"
        "geom-fromto:bthigh=0,0,0,-0.0001,0,-0.0001;gravity=0.5x;action-noise:-1=0.05"
    )
    assert [op.kind for op in spec.ops] == [
        "mass",
        "mass",
        "joint-range",
        "geom-fromto",
        "gravity",
        "action-noise",
    ]
    assert spec.ops[0].scale and spec.ops[0].values == (0.5,)
    assert not spec.ops[1].scale and spec.ops[1].values == (2.5,)
    assert spec.ops[3].values[3] == -0.0001
    assert spec.ops[5].action_index == -1
    assert [op.kind for op in spec.xml_ops][-1] == "gravity"
    assert str(spec).startswith("mass:foot=0.5x;mass:foot=2.5;joint-range:foot_joint=-18,18")


def test_empty_spec_is_falsy_and_prints_empty() -> None:
    assert not ShiftSpec.parse("")
    assert str(ShiftSpec()) == ""


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("mass:foot", "expected kind[:target]=value"),
        ("mass:foot=", "expected kind[:target]=value"),
        ("weight:foot=2", "unknown shift kind 'weight'; valid kinds:"),
        ("mass:foot=nan", "not a finite number"),
        ("mass:foot=inf", "not a finite number"),
        ("mass:foot=abc", "not a number"),
        ("mass:foot=0", "must be > 0"),
        ("mass:foot=-2.5", "must be > 0"),
        ("mass:foot=-0.5x", "multiplier must be > 0"),
        ("mass=2", "needs a body"),
        ("gravity:torso=2x", "takes no target"),
        ("joint-range:thigh_joint=1,2,3", "expected 2 value(s)"),
        ("joint-range:thigh_joint=5,-5", "lo must be <= hi"),
        ("body-pos:leg=1x", "does not take a multiplier"),
        ("friction=0.5", "only takes a multiplier"),
        ("action-noise:last=0.05", "integer index"),
        ("damping:bthigh=-1", "must be >= 0"),
    ],
)
def test_malformed_specs_fail_with_a_clear_message(text: str, message: str) -> None:
    with pytest.raises(DynshiftError, match=re.escape(message)):
        ShiftSpec.parse(text)


def test_malformed_json_is_a_clear_error() -> None:
    with pytest.raises(DynshiftError, match="malformed shift JSON"):
        ShiftSpec.from_json("{not json")
    with pytest.raises(DynshiftError, match="'ops' list"):
        ShiftSpec.from_json('{"spec": "mass:foot=0.5x"}')


def test_numbers_print_in_shortest_exact_form() -> None:
    op = ShiftOp("geom-size", "torso_geom", (0.1 + 0.2,))
    assert float(str(op).split("=")[1]) == 0.1 + 0.2
    assert str(ShiftOp("joint-range", "j", (-18.0, 18.0))) == "joint-range:j=-18,18"
    assert math.isclose(ShiftSpec.parse("gravity=1e-05x").ops[0].values[0], 1e-5)
