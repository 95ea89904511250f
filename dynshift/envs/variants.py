"""`dynshift make-env`: a patched model written to disk with its spec, edits and verification.

A variant directory holds ``model.xml`` (the patched MJCF) and ``shift.json`` (spec, the
edits, their compiled consequences, the one-step verification and provenance). Directories are
written to a temp folder beside the destination and renamed into place, so a failure never
leaves half a variant behind.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path
from typing import Any

from dynshift.core.errors import DynshiftError
from dynshift.core.files import atomic_dir, check_replaceable, check_writable_dir, read_marker
from dynshift.core.ranges import MAX_COUNT, SEED, Range
from dynshift.envs.base import BASE_ENVS, ENV_TITLES, BaseEnv
from dynshift.envs.mjcf import PatchedXml
from dynshift.envs.patch import check_compiles, patch_base
from dynshift.envs.presets import PRESETS, Preset
from dynshift.envs.spec import ShiftSpec
from dynshift.envs.verify import NOOP_TOLERANCE, Verification, compiled_model_changes, verify_shift

INDEX = "INDEX.json"


@dataclass(frozen=True)
class VariantConfig:
    """How a shift is checked before it is written.

    Attributes:
        n_states: States for the verification (at least 2).
        seed: Seed of the verification states.
        allow_noop: Write a shift even if it changes nothing.
    """

    n_states: int = field(default=500, metadata={"range": Range(2, MAX_COUNT)})
    seed: int = field(default=0, metadata={"range": SEED})
    allow_noop: bool = False

    def __post_init__(self) -> None:
        if self.n_states < 2:
            raise DynshiftError(f"--n-states must be >= 2, got {self.n_states}")


@dataclass(frozen=True)
class Variant:
    """A shifted model with everything needed to trust it."""

    base: BaseEnv
    spec: ShiftSpec
    preset: Preset | None
    xml: PatchedXml
    compiled: tuple[str, ...]
    verification: Verification
    base_xml_name: str
    base_xml_sha256: str

    @property
    def name(self) -> str:
        """The preset's name, or ``<env>-custom``."""
        return self.preset.name if self.preset else f"{self.base.name}-custom"

    def record(self) -> dict[str, Any]:
        """The content of shift.json."""
        gym_id = self.preset.gym_id if self.preset else f"dynshift/{ENV_TITLES[self.base.name]}-v0"
        return {
            "env": self.base.name,
            "target_env": self.base.gym_id,
            "preset": self.preset.name if self.preset else None,
            "gym_id": gym_id,
            "gym_kwargs": {"base_env": self.base.name, "shift": str(self.spec)},
            "shift": self.spec.to_dict(),
            "base_xml": {"name": self.base_xml_name, "sha256": self.base_xml_sha256},
            "xml_changes": [vars(c) for c in self.xml.changes],
            "compiled_changes": list(self.compiled),
            "verification": self.verification.to_dict(),
            "versions": {p: version(p) for p in ("dynshift", "mujoco", "gymnasium")},
        }


def build_variant(
    base: BaseEnv,
    spec: ShiftSpec,
    preset: Preset | None = None,
    base_xml: str | Path | None = None,
    config: VariantConfig = VariantConfig(),
) -> Variant:
    """Patches, compiles and verifies a shift.

    Raises:
        DynshiftError: when the shift has no measurable effect and `allow_noop` is False, so
            that a silent no-op (the classic friction or settotalmass trap) cannot pass.
    """
    xml = patch_base(base, spec, base_xml)
    check_compiles(xml.text, spec)
    base_path = Path(base_xml) if base_xml is not None else base.xml_path
    with tempfile.TemporaryDirectory(prefix="dynshift-verify-") as tmp:
        source_xml = Path(tmp) / "model.xml"
        source_xml.write_text(xml.text)
        verification = verify_shift(
            base,
            spec,
            n_states=config.n_states,
            seed=config.seed,
            target_xml=str(base_path) if base_xml is not None else None,
            source_xml=str(source_xml),
        )
    if verification.is_noop and not config.allow_noop:
        raise DynshiftError(
            f"shift {str(spec)!r} has no measurable effect on the dynamics (mean one-step "
            f"difference {verification.mean_diff:.3g} std < {NOOP_TOLERANCE:g}); "
            "pass --allow-noop to write it anyway"
        )
    return Variant(
        base=base,
        spec=spec,
        preset=preset,
        xml=xml,
        compiled=tuple(compiled_model_changes(base, xml.text, str(base_path))),
        verification=verification,
        base_xml_name=base_path.name,
        base_xml_sha256=hashlib.sha256(base_path.read_bytes()).hexdigest(),
    )


def _write_files(variant: Variant, folder: Path) -> None:
    folder.mkdir(parents=True)
    (folder / "model.xml").write_text(variant.xml.text)
    (folder / "shift.json").write_text(json.dumps(variant.record(), indent=2) + "\n")


def write_variant(variant: Variant, out: Path, force: bool = False) -> Path:
    """Writes `variant` as the folder `out` (model.xml, shift.json), atomically."""
    atomic_dir(out, lambda folder: _write_files(variant, folder), replace=force, kind="variant")
    return out


def check_writable(out: Path, force: bool, all_presets: bool = False) -> None:
    """Fails early, before patching or verifying, when `out` may not be written."""
    if all_presets and read_marker(out) == "variants":
        return  # a folder of generated variants: regenerating it is what --all is for
    check_replaceable(out, force)
    check_writable_dir(out)


def build_all(config: VariantConfig = VariantConfig()) -> list[Variant]:
    """Every preset, built and verified (none may be a no-op)."""
    strict = VariantConfig(config.n_states, config.seed, allow_noop=False)
    return [
        build_variant(BASE_ENVS[p.env], p.shift, preset=p, config=strict) for p in PRESETS.values()
    ]


def write_all(variants: list[Variant], out: Path) -> Path:
    """Writes one folder per preset plus an index, replacing `out` as a whole."""

    def fill(folder: Path) -> None:
        folder.mkdir(parents=True)
        for v in variants:
            _write_files(v, folder / v.name)
        index = {v.name: {"env": v.base.name, "shift": str(v.spec)} for v in variants}
        (folder / INDEX).write_text(json.dumps(index, indent=2) + "\n")

    atomic_dir(out, fill, replace=True, kind="variants")
    return out
