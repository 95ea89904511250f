"""A `ShiftSpec` applied to MJCF: every model edit of the spec in order, by its kind's entry."""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np
from lxml import etree

from dynshift.core.errors import DynshiftError
from dynshift.envs.base import BaseEnv
from dynshift.envs.kinds import KINDS
from dynshift.envs.mjcf import PatchedXml, bake_settotalmass_if_set, read_mjcf, to_text
from dynshift.envs.spec import ShiftSpec


def patch_mjcf(root: etree._Element, spec: ShiftSpec, source: str = "model") -> PatchedXml:
    """Applies every XML operation of `spec` in order to a copy of `root`.

    The patched document starts with a comment naming the source file and the spec, so a
    model file found on its own still says where it came from.
    """
    root = copy.deepcopy(root.getroottree()).getroot()  # keeps the file's leading comments
    changes = []
    for op in spec.xml_ops:
        apply = KINDS.get(op.kind).apply
        assert apply is not None  # xml_ops holds only model edits
        changes += apply(root, op)
    if spec.xml_ops:
        # MuJoCo 4 deprecates settotalmass; bake it (same masses and inertias) once all geometry
        # edits are in, so they are renormalised exactly as the stock attribute would do.
        changes += bake_settotalmass_if_set(root)
    note = etree.Comment(f" dynshift: {source} patched with shift {str(spec)!r} ")
    note.tail, root.text = root.text, root.text
    root.insert(0, note)
    return PatchedXml(to_text(root), tuple(changes))


def check_compiles(xml_text: str, spec: ShiftSpec) -> None:
    """Fails with MuJoCo's reason when the patched model does not compile.

    Values the spec grammar accepts can still break the physics (a mass of 1e-300x falls
    below MuJoCo's mjMINVAL, 1e308x overflows the inertia). Checked where a patched model is
    first written (`make-env`, the XML cache), so every command reports it as one line and an
    env built from the cache pays nothing.
    """
    try:
        with quiet_warnings():  # a model this broken warns as it compiles: the error says it
            model = mujoco.MjModel.from_xml_string(xml_text)
    except ValueError as exc:
        reason = " ".join(str(exc).replace("Error: ", "").split())
        raise DynshiftError(f"shift {str(spec)!r} gives a model MuJoCo rejects: {reason}") from None
    broken = [name for name in PHYSICS if not np.isfinite(getattr_path(model, name)).all()]
    if broken:
        raise DynshiftError(
            f"shift {str(spec)!r} gives a model with non-finite {', '.join(broken)} "
            "(a factor too large for float64)"
        )


@contextlib.contextmanager
def quiet_warnings() -> Iterator[None]:
    """MuJoCo's warnings unprinted: those that matter are counted in ``data.warning`` and
    become one line (`check_compiles`, `verify.check_stable`)."""
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda _text: None)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


# The compiled quantities a shift reaches; each must stay finite (MuJoCo compiles 1e308x
# gravity or damping without complaint, to infinities that make every step NaN).
PHYSICS = (
    "opt.gravity", "opt.timestep", "body_mass", "body_inertia", "body_pos", "body_quat",
    "dof_damping", "dof_armature", "dof_frictionloss", "jnt_range", "jnt_stiffness",
    "geom_size", "geom_pos", "geom_friction", "actuator_gear", "actuator_ctrlrange",
)  # fmt: skip


def getattr_path(obj: object, path: str) -> np.ndarray:
    for name in path.split("."):
        obj = getattr(obj, name)
    return np.asarray(obj)


def patch_base(base: BaseEnv, spec: ShiftSpec, base_xml: str | Path | None = None) -> PatchedXml:
    """The patched XML of `base` (or of a user's own model file) under `spec`."""
    if base_xml is None:
        root, source = read_mjcf(base.xml_path), base.xml
    else:
        root, source = read_mjcf(base_xml), Path(base_xml).name
    return patch_mjcf(root, spec, source=source)
