"""The patch operations against the compiled model: what MuJoCo holds is what counts."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from dynshift import BASE_ENVS, DynshiftError, ShiftSpec
from dynshift.envs.mjcf import parse_mjcf
from dynshift.envs.patch import patch_base, patch_mjcf
from dynshift.envs.verify import verify_shift
from tests.helpers import stock_model


def compiled(text: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(text)


stock = stock_model


def patched(env: str, spec: str) -> mujoco.MjModel:
    return compiled(patch_base(BASE_ENVS[env], ShiftSpec.parse(spec)).text)


def test_halfcheetah_settotalmass_does_not_undo_a_mass_change() -> None:
    base, model = stock("halfcheetah"), patched("halfcheetah", "mass:bfoot=0.5x")
    bfoot = model.body("bfoot").id
    assert model.body_mass[bfoot] == pytest.approx(0.5 * base.body_mass[bfoot], rel=1e-12)
    others = np.arange(model.nbody) != bfoot
    np.testing.assert_allclose(model.body_mass[others], base.body_mass[others], rtol=1e-12)
    np.testing.assert_allclose(model.body_inertia[bfoot], 0.5 * base.body_inertia[bfoot], rtol=1e-9)


def test_absolute_mass_is_the_compiled_mass() -> None:
    assert patched("hopper", "mass:foot=2.5").body("foot").mass[0] == pytest.approx(2.5)
    assert patched("halfcheetah", "mass:bfoot=0.5").body("bfoot").mass[0] == pytest.approx(0.5)


def test_geometry_edits_keep_settotalmass_semantics() -> None:
    """Like the paper's v2 model, a reshaped cheetah is renormalised to 14 kg."""
    model = patched("halfcheetah", "geom-size:head=0.1")
    assert model.body_mass.sum() == pytest.approx(14.0)
    assert (
        "settotalmass"
        not in patch_base(BASE_ENVS["halfcheetah"], ShiftSpec.parse("geom-size:head=0.1")).text
    )


def test_friction_scales_every_geom_including_the_floor() -> None:
    for env in BASE_ENVS:
        base, model = stock(env), patched(env, "friction=0.5x")
        np.testing.assert_allclose(model.geom_friction, 0.5 * base.geom_friction, rtol=1e-12)
        floor = model.geom("floor").id
        assert model.geom_friction[floor, 0] < base.geom_friction[floor, 0]


def _robot_friction(value: str, path) -> str:
    root = parse_mjcf(BASE_ENVS["hopper"].xml_path.read_bytes())
    for geom in root.find("worldbody").iter("geom"):
        if geom.get("name") != "floor":
            geom.set("friction", value)
    path.write_text(patch_mjcf(root, ShiftSpec()).text)
    return str(path)


def test_friction_under_the_floor_value_is_a_noop_but_the_shift_is_not(tmp_path) -> None:
    """MuJoCo takes the larger of two geoms' friction: robot-only edits under the floor's 1.0
    change nothing, which is exactly the silent failure the friction shift must avoid."""
    hopper = BASE_ENVS["hopper"]
    base = _robot_friction("0.8", tmp_path / "base.xml")
    robot_only = _robot_friction("0.4", tmp_path / "robot_only.xml")
    naive = verify_shift(hopper, ShiftSpec(), n_states=200, target_xml=base, source_xml=robot_only)
    assert naive.is_noop
    spec = ShiftSpec.parse("friction=0.5x")
    ours = tmp_path / "ours.xml"
    ours.write_text(patch_mjcf(parse_mjcf(Path(base).read_bytes()), spec).text)
    shifted = verify_shift(hopper, spec, n_states=200, target_xml=base, source_xml=str(ours))
    assert shifted.mean_diff > 1e-3


def test_joint_range_in_xml_units() -> None:
    model = patched("walker2d", "joint-range:foot_joint=-0.45,0.45")
    np.testing.assert_allclose(model.joint("foot_joint").range, np.radians([-0.45, 0.45]))
    base, model = stock("halfcheetah"), patched("halfcheetah", "joint-range:bthigh=0.01x")
    np.testing.assert_allclose(model.joint("bthigh").range, 0.01 * base.joint("bthigh").range)


def test_inherited_values_are_resolved_from_default_classes() -> None:
    xml = """<mujoco><compiler angle="radian"/>
      <default><joint damping="0.5"/><default class="soft"><joint damping="2"/></default></default>
      <worldbody><body name="b"><joint name="j1" type="hinge"/><joint name="j2" class="soft"
      type="hinge" axis="1 0 0"/><geom name="g" size="0.1"/></body></worldbody></mujoco>"""
    text = patch_mjcf(parse_mjcf(xml), ShiftSpec.parse("damping:j1=3x;damping:j2=3x")).text
    model = compiled(text)
    np.testing.assert_allclose(model.dof_damping, [1.5, 6.0])


def test_geom_fromto_replaces_position_and_orientation() -> None:
    model = patched("hopper", "geom-fromto:thigh_geom=0,0,0,0,0,-0.1")
    assert model.geom("thigh_geom").size[1] == pytest.approx(0.05)  # half of 0.1


def test_unknown_names_list_the_valid_ones() -> None:
    with pytest.raises(DynshiftError, match=r"unknown joint 'knee'.*foot_joint, leg_joint"):
        patched("hopper", "joint-range:knee=0.5x")
    with pytest.raises(DynshiftError, match="valid geoms: floor, foot_geom"):
        patched("hopper", "geom-size:head=0.1")


def test_external_entities_never_resolve(tmp_path) -> None:
    secret = tmp_path / "secret.txt"
    secret.write_text("TOP-SECRET-CONTENT")
    doctype = f'<?xml version="1.0"?><!DOCTYPE m [<!ENTITY x SYSTEM "file://{secret}">]>'
    for body in ('<geom name="a" size="&x;"/>', "<!-- &x; --><geom name='&x;'/>", "&x;"):
        xml = f"{doctype}<mujoco><worldbody>{body}</worldbody></mujoco>"
        with pytest.raises(DynshiftError, match=r"DOCTYPE|external entity") as info:
            parse_mjcf(xml)
        assert "TOP-SECRET" not in str(info.value)


@pytest.mark.parametrize(
    ("xml", "message"),
    [
        ("<mujoco><worldbody>", "not well-formed"),
        ("<robot/>", "root is <robot>"),
        ("<mujoco/>", "no <worldbody>"),
        ('<mujoco><include file="other.xml"/><worldbody/></mujoco>', "external files"),
        (
            '<mujoco><asset><texture type="cube" fileright="/etc/passwd"/></asset>'
            "<worldbody/></mujoco>",
            "fileright",
        ),
        ('<mujoco><compiler meshdir="/etc"/><worldbody/></mujoco>', "meshdir"),
        ('<mujoco><compiler assetdir="/"/><worldbody/></mujoco>', "assetdir"),
    ],
)
def test_bad_models_are_refused(xml: str, message: str) -> None:
    with pytest.raises(DynshiftError, match=message):
        parse_mjcf(xml)


def test_a_base_xml_is_read_only_up_to_its_size_cap(tmp_path: Path) -> None:
    from dynshift.envs.mjcf import MAX_XML_BYTES, read_mjcf

    with pytest.raises(DynshiftError, match="larger than 16 MB"):
        read_mjcf("/dev/zero")
    big = tmp_path / "big.xml"
    big.write_bytes(b" " * (MAX_XML_BYTES + 1))
    with pytest.raises(DynshiftError, match="larger than"):
        read_mjcf(big)
