"""Safe MJCF parsing, default-class resolution and the attribute edits shift kinds build on.

Every edit writes explicit attribute values, resolving what the element would otherwise inherit
from `<default>` classes or MuJoCo's built-in defaults, so the patched file says exactly what the
model is. Mass needs care: with ``inertiafromgeom`` a body's mass is the sum of its geoms'
masses, so a mass change scales those geoms' density (or explicit mass); inertia follows, as for
a body of the same shape made of another material. ``<compiler settotalmass>`` rescales every
body after that and would undo the change, so it is first baked into the densities and removed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lxml import etree

from dynshift.core.errors import DynshiftError, choices
from dynshift.core.files import read_bounded
from dynshift.core.text import format_number

# MuJoCo's built-in values for the attributes the operations read (MJCF reference).
BUILTIN = {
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
# MJCF attributes that make MuJoCo open a path: `file` and a cube texture's six `file<side>`
# (every attribute starting with "file"), and the compiler's directory settings.
_DIRECTORY_ATTRIBUTES = ("meshdir", "texturedir", "assetdir")
MAX_XML_BYTES = 16 * 2**20  # a base model larger than this is refused unread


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
    for el in root.iter():
        names = [a for a in el.attrib if a.startswith("file") or a in _DIRECTORY_ATTRIBUTES]
        if el.tag == "include" or names:
            what = f"<{el.tag} {names[0]}=...>" if names else f"<{el.tag}>"
            raise DynshiftError(
                f"{source} references external files ({what}); flatten it into one file first"
            )
    return root


def read_mjcf(path: str | Path) -> etree._Element:
    """Reads and safely parses an MJCF file (see `parse_mjcf`)."""
    data = read_bounded(Path(path), MAX_XML_BYTES, "base XML")
    return parse_mjcf(data, source=str(path))


def to_text(root: etree._Element) -> str:
    """The whole document of `root`, each leading comment on its own line."""
    prolog: list[str] = []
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
    return BUILTIN.get((el.tag, attr))


def floats(text: str) -> list[float]:
    return [float(v) for v in text.split()]


def join(values: list[float] | tuple[float, ...]) -> str:
    return " ".join(format_number(v) for v in values)


def set_attr(el: etree._Element, attr: str, new: str, old: str | None, name: str) -> Change:
    """Sets `attr` and records the change under the element's display `name`."""
    el.set(attr, new)
    return Change(el.tag, name, attr, old if old is not None else "(unset)", new)


def label(el: etree._Element) -> str:
    return el.get("name") or el.get("class") or f"<{el.tag}>"


# --- mass ---------------------------------------------------------------------------------


def scale_body_mass(root: etree._Element, body: etree._Element, factor: float) -> list[Change]:
    """Scales a body's mass (and inertia) by `factor` through its own geoms and <inertial>."""
    changes = []
    geoms = [g for g in body if g.tag == "geom"]
    for geom in geoms:
        mass = effective(root, geom, "mass")
        if mass is not None:
            new = format_number(float(mass) * factor)
            changes.append(set_attr(geom, "mass", new, mass, label(geom)))
        else:
            density = effective(root, geom, "density") or BUILTIN[("geom", "density")]
            new = format_number(float(density) * factor)
            changes.append(set_attr(geom, "density", new, density, label(geom)))
    inertial = body.find("inertial")
    if inertial is not None:
        for attr in ("mass", "diaginertia", "fullinertia"):
            if inertial.get(attr) is not None:
                old = inertial.get(attr)
                new = join([v * factor for v in floats(old)])
                changes.append(set_attr(inertial, attr, new, old, label(body)))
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


def bake_settotalmass_if_set(root: etree._Element) -> list[Change]:
    """Bakes `<compiler settotalmass>` into densities when the model has it (else no change)."""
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
    """The mass MuJoCo compiles for `body` (what an absolute mass target is relative to)."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(to_text(root))
    return float(model.body_mass[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)])
