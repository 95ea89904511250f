"""Safe MJCF parsing and the patch operations of a `ShiftSpec`.

Every operation writes explicit attribute values, resolving what the element would otherwise
inherit from `<default>` classes or MuJoCo's built-in defaults, so the patched file says exactly
what the model is. Two MuJoCo semantics need care:

* Mass: with ``inertiafromgeom`` a body's mass is the sum of its geoms' masses, so a mass change
  scales those geoms' density (or explicit mass); inertia follows, as for a body of the same
  shape made of another material. ``<compiler settotalmass>`` rescales every body after that and
  would undo the change, so it is first baked into the densities and removed.
* Friction: MuJoCo combines two touching geoms' friction by taking the larger, so scaling only the
  robot below the floor's value changes nothing. The friction shift scales every geom, the floor
  included, and every default class, so each contact's friction scales by exactly the factor.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

from lxml import etree

from dynshift.errors import DynshiftError, choices
from dynshift.shifts import ShiftOp, ShiftSpec, format_number

# MuJoCo's built-in values for the attributes the operations read (MJCF reference).
_BUILTIN = {
    ("geom", "friction"): "1 0.005 0.0001",
    ("geom", "density"): "1000",
    ("joint", "damping"): "0",
    ("joint", "range"): "0 0",
    ("joint", "pos"): "0 0 0",
    ("joint", "limited"): "auto",
    ("geom", "size"): "0 0 0",
    ("body", "pos"): "0 0 0",
    ("option", "gravity"): "0 0 -9.81",
}
_ORIENTATION = ("pos", "quat", "axisangle", "euler", "xyaxes", "zaxis")
_FILE_ELEMENTS = ("include", "mesh", "hfield", "texture", "skin", "model", "plugin")


@dataclass(frozen=True)
class Change:
    """One attribute that a patch changed, for diffs, catalogues and provenance."""

    element: str
    name: str
    attribute: str
    old: str
    new: str

    def __str__(self) -> str:
        return f"{self.element} {self.name!r} {self.attribute}: {self.old} -> {self.new}"


@dataclass(frozen=True)
class PatchedXml:
    """The patched model text and the changes that made it."""

    text: str
    changes: tuple[Change, ...]


def parse_mjcf(text: str | bytes, source: str = "XML") -> etree._Element:
    """Parses MJCF with entity resolution, DTD loading and network access off.

    A DOCTYPE is refused outright: MJCF never needs one, and refusing it means an external
    entity in a user's file can never pull another file's content into our output.

    Raises:
        DynshiftError: for malformed XML, a DOCTYPE, a root that is not <mujoco>, or references
            to external files (which would not resolve once the model is written elsewhere).
    """
    data = text.encode() if isinstance(text, str) else text
    parser = etree.XMLParser(
        resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False
    )
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as exc:
        raise DynshiftError(f"{source} is not well-formed XML: {exc}") from None
    tree = root.getroottree()
    if tree.docinfo.doctype or tree.docinfo.internalDTD is not None:
        raise DynshiftError(f"{source} declares a DOCTYPE; MJCF needs none, refused for safety")
    if root.tag != "mujoco":
        raise DynshiftError(f"{source} is not an MJCF model: root is <{root.tag}>, not <mujoco>")
    if root.find("worldbody") is None:
        raise DynshiftError(f"{source} has no <worldbody>")
    for el in root.iter(*_FILE_ELEMENTS):
        if el.tag == "include" or el.get("file"):
            raise DynshiftError(
                f"{source} references external files (<{el.tag}>); flatten it into one file first"
            )
    return root


def read_mjcf(path: str | Path) -> etree._Element:
    """Reads and safely parses an MJCF file (see `parse_mjcf`)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise DynshiftError(f"cannot read base XML {path}: {exc.strerror}") from None
    return parse_mjcf(data, source=str(path))


def to_text(root: etree._Element) -> str:
    """The whole document of `root`, each leading comment on its own line."""
    prolog = []
    for node in root.itersiblings(preceding=True):
        prolog.insert(0, etree.tostring(node, encoding="unicode", with_tail=False))
    body = etree.tostring(root, encoding="unicode", with_tail=False)
    return "\n".join([*prolog, body]) + "\n"


def names(root: etree._Element, tag: str) -> list[str]:
    """Names of the bodies, joints or geoms of the model, in document order."""
    return [el.get("name") for el in root.find("worldbody").iter(tag) if el.get("name")]


def find_named(root: etree._Element, tag: str, name: str) -> etree._Element:
    """The element `<tag name=name>` of the worldbody, or an error listing the valid names."""
    for el in root.find("worldbody").iter(tag):
        if el.get("name") == name:
            return el
    valid = choices(names(root, tag)) or "(none)"
    plural = {"body": "bodies"}.get(tag, tag + "s")
    raise DynshiftError(f"unknown {tag} {name!r} in this model; valid {plural}: {valid}")


# --- default-class resolution -------------------------------------------------------------


def _default_class(el: etree._Element) -> str:
    if el.get("class"):
        return el.get("class")
    for anc in el.iterancestors():
        if anc.get("childclass"):
            return anc.get("childclass")
    return "main"


def _default_element(root: etree._Element, cls: str) -> etree._Element | None:
    top = root.find("default")
    if top is None:
        return None
    if cls == "main":
        return top
    for d in top.iter("default"):
        if d.get("class") == cls:
            return d
    raise DynshiftError(f"element uses default class {cls!r}, which the model does not define")


def effective(root: etree._Element, el: etree._Element, attr: str) -> str | None:
    """The value MuJoCo uses for `attr` of `el`: its own, a default class's, or the built-in."""
    if el.get(attr) is not None:
        return el.get(attr)
    d = _default_element(root, _default_class(el)) if el.tag in ("geom", "joint") else None
    while d is not None and d.tag == "default":
        child = d.find(el.tag)
        if child is not None and child.get(attr) is not None:
            return child.get(attr)
        d = d.getparent()
    return _BUILTIN.get((el.tag, attr))


def _floats(text: str) -> list[float]:
    return [float(v) for v in text.split()]


def _join(values: list[float] | tuple[float, ...]) -> str:
    return " ".join(format_number(v) for v in values)


def _set(el: etree._Element, attr: str, new: str, old: str | None, label: str) -> Change:
    el.set(attr, new)
    return Change(el.tag, label, attr, old if old is not None else "(unset)", new)


def _label(el: etree._Element) -> str:
    return el.get("name") or el.get("class") or f"<{el.tag}>"


# --- operations ---------------------------------------------------------------------------


def scale_body_mass(root: etree._Element, body: etree._Element, factor: float) -> list[Change]:
    """Scales a body's mass (and inertia) by `factor` through its own geoms and <inertial>."""
    changes = []
    geoms = [g for g in body if g.tag == "geom"]
    for geom in geoms:
        mass = effective(root, geom, "mass")
        if mass is not None:
            new = format_number(float(mass) * factor)
            changes.append(_set(geom, "mass", new, mass, _label(geom)))
        else:
            density = effective(root, geom, "density")
            new = format_number(float(density) * factor)
            changes.append(_set(geom, "density", new, density, _label(geom)))
    inertial = body.find("inertial")
    if inertial is not None:
        for attr in ("mass", "diaginertia", "fullinertia"):
            if inertial.get(attr) is not None:
                old = inertial.get(attr)
                new = _join([v * factor for v in _floats(old)])
                changes.append(_set(inertial, attr, new, old, _label(body)))
    if not changes:
        raise DynshiftError(f"body {body.get('name')!r} has no geom or <inertial> to change")
    return changes


def bake_total_mass(root: etree._Element, factor: float) -> list[Change]:
    """Replaces `<compiler settotalmass>` by the density scaling it implies (see module doc)."""
    compiler = root.find("compiler")
    old = compiler.attrib.pop("settotalmass")
    for body in root.find("worldbody").iter("body"):
        if body.find("geom") is not None or body.find("inertial") is not None:
            scale_body_mass(root, body, factor)
    baked = f"(removed: every body's density x{factor:.9g}, the same masses)"
    return [Change("compiler", "compiler", "settotalmass", old, baked)]


def _joint_range(root: etree._Element, joint: etree._Element, op: ShiftOp) -> list[Change]:
    old = effective(root, joint, "range")
    lo_hi = [v * op.values[0] for v in _floats(old)] if op.scale else list(op.values)
    changes = [_set(joint, "range", _join(lo_hi), old, _label(joint))]
    if effective(root, joint, "limited") == "false":
        changes.append(_set(joint, "limited", "true", "false", _label(joint)))
    return changes


def _geom_size(root: etree._Element, geom: etree._Element, op: ShiftOp) -> list[Change]:
    old = effective(root, geom, "size")
    current = _floats(old)
    if op.scale:
        new = [v * op.values[0] for v in current]
    else:
        new = list(op.values) + current[len(op.values) :]
    return [_set(geom, "size", _join(new), old, _label(geom))]


def _geom_fromto(geom: etree._Element, op: ShiftOp) -> list[Change]:
    label = _label(geom)
    changes = []
    for attr in _ORIENTATION:
        if geom.get(attr) is not None:
            changes.append(Change("geom", label, attr, geom.attrib.pop(attr), "(removed)"))
    size = geom.get("size")
    if size is not None and len(size.split()) > 1 and geom.get("type") in ("capsule", "cylinder"):
        # With fromto, the length comes from the end points; only the radius is read.
        changes.append(_set(geom, "size", size.split()[0], size, label))
    changes.append(_set(geom, "fromto", _join(op.values), geom.get("fromto"), label))
    return changes


def _gravity(root: etree._Element, op: ShiftOp) -> list[Change]:
    option = root.find("option")
    if option is None:
        option = etree.SubElement(root, "option")
    old = effective(root, option, "gravity")
    new = [v * op.values[0] for v in _floats(old)] if op.scale else list(op.values)
    return [_set(option, "gravity", _join(new), old, "option")]


def _friction(root: etree._Element, factor: float) -> list[Change]:
    changes = []
    top = root.find("default")
    if top is None:
        top = etree.Element("default")
        root.insert(0, top)
    main_geom = top.find("geom")
    if main_geom is None:
        main_geom = etree.SubElement(top, "geom")
    if main_geom.get("friction") is None:
        main_geom.set("friction", _BUILTIN[("geom", "friction")])
    targets = [g for g in root.iter("geom") if g.get("friction") is not None]
    targets += [p for p in root.iter("pair") if p.get("friction") is not None]
    for el in targets:
        old = el.get("friction")
        label = (
            _label(el) if el.getparent().tag != "default" else f"default {_label(el.getparent())}"
        )
        changes.append(_set(el, "friction", _join([v * factor for v in _floats(old)]), old, label))
    return changes


def apply_op(root: etree._Element, op: ShiftOp, current_mass: float | None = None) -> list[Change]:
    """Applies one XML operation in place and returns what it changed.

    Args:
        root: The <mujoco> element.
        op: Any operation but action noise (which is not a model change).
        current_mass: The compiled mass of the op's body, needed only for an absolute mass.
    """
    kind, values = op.kind, op.values
    if kind == "mass":
        body = find_named(root, "body", op.target)
        factor = values[0] if op.scale else values[0] / current_mass
        return scale_body_mass(root, body, factor)
    if kind == "joint-range":
        return _joint_range(root, find_named(root, "joint", op.target), op)
    if kind == "joint-pos":
        joint = find_named(root, "joint", op.target)
        return [_set(joint, "pos", _join(values), effective(root, joint, "pos"), op.target)]
    if kind == "damping":
        joint = find_named(root, "joint", op.target)
        old = effective(root, joint, "damping")
        new = float(old) * values[0] if op.scale else values[0]
        return [_set(joint, "damping", format_number(new), old, op.target)]
    if kind == "geom-size":
        return _geom_size(root, find_named(root, "geom", op.target), op)
    if kind == "geom-fromto":
        return _geom_fromto(find_named(root, "geom", op.target), op)
    if kind == "body-pos":
        body = find_named(root, "body", op.target)
        return [_set(body, "pos", _join(values), effective(root, body, "pos"), op.target)]
    if kind == "gravity":
        return _gravity(root, op)
    if kind == "friction":
        return _friction(root, values[0])
    raise DynshiftError(f"{kind} is not an XML operation")


def patch_mjcf(root: etree._Element, spec: ShiftSpec, source: str = "model") -> PatchedXml:
    """Applies every XML operation of `spec` in order to a copy of `root`.

    MuJoCo is imported here only to read compiled masses: for an absolute mass target and for
    baking `settotalmass`, the mass a body really gets can only be known by compiling.
    """
    root = copy.deepcopy(root.getroottree()).getroot()  # keeps the file's leading comments
    changes: list[Change] = []
    for op in spec.xml_ops:
        current_mass = None
        if op.kind == "mass":
            find_named(root, "body", op.target)
            changes += _bake_settotalmass_if_set(root)
            if not op.scale:
                current_mass = compiled_body_mass(root, op.target)
        changes += apply_op(root, op, current_mass)
    if spec.xml_ops:
        # MuJoCo 4 deprecates settotalmass; bake it (same masses and inertias) once all geometry
        # edits are in, so they are renormalised exactly as the stock attribute would do.
        changes += _bake_settotalmass_if_set(root)
    note = etree.Comment(f" dynshift: {source} patched with shift {str(spec)!r} ")
    note.tail, root.text = root.text, root.text
    root.insert(0, note)
    return PatchedXml(to_text(root), tuple(changes))


def _bake_settotalmass_if_set(root: etree._Element) -> list[Change]:
    compiler = root.find("compiler")
    if compiler is None or compiler.get("settotalmass") is None:
        return []
    import mujoco

    total = float(compiler.get("settotalmass"))
    unscaled = etree.fromstring(etree.tostring(root))
    del unscaled.find("compiler").attrib["settotalmass"]
    raw = mujoco.MjModel.from_xml_string(to_text(unscaled)).body_mass.sum()
    return bake_total_mass(root, total / raw)


def compiled_body_mass(root: etree._Element, body: str) -> float:
    import mujoco

    model = mujoco.MjModel.from_xml_string(to_text(root))
    return float(model.body_mass[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)])
