"""A publishable bundle of one dataset: Minari's layout, a dataset card, checksums, weights.

    DIR/
      README.md                    the dataset card (Hugging Face front matter)
      SHA256SUMS                   sha256sum's format, every other file
      datasets/<id>/...            the dataset in Minari's layout (a Minari datasets root)
      scores.png                   curated data: the source's scores and the kept set's
      scorer/model.safetensors     curated data: the scorer's weights, when it was saved
      scorer/config.json

The bundle is written to a temp folder and renamed into place. `verify` recomputes every
checksum and names what changed, went missing or was added.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dynshift.core.errors import DynshiftError
from dynshift.core.files import (
    MARKER,
    atomic_dir,
    check_replaceable,
    check_writable_dir,
    read_marker,
    sha256_of,
)
from dynshift.data.minari_io import (
    datasets_root,
    get_dataset_path,
    load,
    read_step_info,
    summary,
)
from dynshift.envs.build import get_base_env
from dynshift.envs.spec import ShiftSpec
from dynshift.envs.variants import Variant, VariantConfig, build_variant
from dynshift.publishing.card import CardInputs, render

SUMS = "SHA256SUMS"
BUNDLE_KIND = "bundle"


@dataclass(frozen=True)
class PublishConfig:
    """What to publish.

    Attributes:
        dataset_id: The local dataset (collected, imported or curated).
        license: The license the card declares (an SPDX id, e.g. cc-by-4.0).
    """

    dataset_id: str
    license: str = "cc-by-4.0"

    def __post_init__(self) -> None:
        check_license(self.license)


def check_license(license_id: str) -> None:
    """Refuses anything but one SPDX license id (the card's front matter holds it as it is,
    so a value with a newline would write its own metadata). The list is packaging's, which
    follows SPDX's releases."""
    from packaging.licenses import InvalidLicenseExpression, canonicalize_license_expression

    try:
        canonical = str(canonicalize_license_expression(license_id))
    except InvalidLicenseExpression:
        canonical = ""
    if not canonical or " " in canonical:
        raise DynshiftError(
            f"--license {license_id!r} is not an SPDX license id (e.g. cc-by-4.0, mit, "
            "apache-2.0; https://spdx.org/licenses/)"
        )


def bundle_files(folder: Path) -> list[Path]:
    """The files the checksums cover: every regular file but SHA256SUMS and the marker."""
    return sorted(
        p.relative_to(folder)
        for p in folder.rglob("*")
        if (p.is_file() and p.name not in (SUMS, MARKER)) or p.is_symlink()
    )


def write_sums(folder: Path) -> None:
    lines = [f"{sha256_of(folder / rel)}  {rel.as_posix()}" for rel in bundle_files(folder)]
    (folder / SUMS).write_text("\n".join(lines) + "\n")


def variant_of(info: dict[str, Any]) -> Variant | None:
    """The dataset's env rebuilt from its env spec and verified; None for stock dynamics."""
    if not info["shift"]:
        return None
    base = get_base_env(info["env_kwargs"]["base_env"])
    return build_variant(base, ShiftSpec.parse(info["shift"]), config=VariantConfig())


def scorer_weights(model_path: str | None, out: Path) -> str | None:
    """The filter's saved scorer as safetensors (tensors only); None when it was not saved."""
    if not model_path or not (Path(model_path) / "weights.pt").is_file():
        return None  # not saved, or not on this machine
    from safetensors.torch import save_file

    from dynshift.scoring.base import read_tensors

    folder = out / "scorer"
    folder.mkdir()
    save_file(read_tensors(Path(model_path)), str(folder / "model.safetensors"))
    shutil.copyfile(Path(model_path) / "config.json", folder / "config.json")
    return "scorer/model.safetensors"


def score_histogram(dataset_id: str, info: dict[str, Any], out: Path) -> str | None:
    """A histogram of the kept transitions' scores (they are stored per step), if any."""
    from dynshift.filtering.layouts import KEEP_KEY, SCORE_KEY

    f = info["provenance"].get("filter")
    dataset = load(dataset_id)
    scores = read_step_info(dataset, SCORE_KEY) if f else None
    if scores is None:
        return None
    keep = read_step_info(dataset, KEEP_KEY)
    kept = scores[keep.astype(bool)] if keep is not None else scores
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    bins = np.histogram_bin_edges(scores[np.isfinite(scores)], bins=60).tolist()
    if len(kept) < len(scores):  # the annotate layout holds the whole source
        ax.hist(scores, bins=bins, color="tab:gray", alpha=0.5, label="source")
    ax.hist(kept, bins=bins, color="tab:blue", label="kept")
    ax.axvline(f["threshold"], color="black", linestyle=":", label="threshold")
    ax.set_xlabel(f"{f['scorer']['scorer']} score")
    ax.set_ylabel("transitions")
    ax.set_title(f"kept {f['kept']} of {f['source_transitions']} (xi = {f['xi']:g})")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "scores.png", dpi=100)
    plt.close(fig)
    return "scores.png"


def publish(config: PublishConfig, out: Path, force: bool = False) -> Path:
    """Writes the bundle of `config.dataset_id` as the folder `out` (atomically)."""
    check_replaceable(out, force)
    check_writable_dir(out)
    dataset = load(config.dataset_id)
    info = summary(config.dataset_id)
    info["env_kwargs"] = dataset.spec.env_spec.kwargs if dataset.spec.env_spec else {}
    variant = variant_of(info)

    def fill(folder: Path) -> None:
        target = folder / "datasets" / config.dataset_id
        shutil.copytree(get_dataset_path() / config.dataset_id, target)
        histogram = score_histogram(config.dataset_id, info, folder)
        weights = scorer_weights((info["provenance"].get("filter") or {}).get("model"), folder)
        card = CardInputs(info, variant, config.license, histogram, weights)
        description = dataset.storage.metadata.get("description") or ""
        (folder / "README.md").write_text(render(card, description))
        write_sums(folder)

    atomic_dir(out, fill, replace=force, kind=BUNDLE_KIND)
    return out


@dataclass(frozen=True)
class Verdict:
    """What `verify` found."""

    checked: int
    changed: tuple[str, ...]
    missing: tuple[str, ...]
    extra: tuple[str, ...]
    not_regular: tuple[str, ...] = ()  # links, devices, pipes: what a checksum cannot vouch for
    marked: bool = True  # the folder carries the marker dynshift writes with every bundle

    @property
    def ok(self) -> bool:
        return self.marked and not (self.changed or self.missing or self.extra or self.not_regular)


def verify(folder: Path) -> Verdict:
    """Recomputes every checksum of a bundle against its SHA256SUMS."""
    folder = Path(folder)
    try:
        lines = (folder / SUMS).read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise DynshiftError(
            f"{folder} is not a dynshift bundle: cannot read {SUMS} ({exc})"
        ) from None
    expected: dict[str, str] = {}
    for line in lines:
        digest, sep, name = line.partition("  ")
        if not sep or len(digest) != 64:
            raise DynshiftError(f"{folder / SUMS}: malformed line {line!r}")
        expected[name] = digest
    present = {p.as_posix() for p in bundle_files(folder)}
    irregular = tuple(
        sorted(
            p.relative_to(folder).as_posix()
            for p in folder.rglob("*")
            if p.is_symlink() or not (p.is_file() or p.is_dir())
        )
    )
    changed = tuple(
        name
        for name in sorted(expected)
        if name in present and name not in irregular and sha256_of(folder / name) != expected[name]
    )
    return Verdict(
        len(expected),
        changed,
        tuple(sorted(set(expected) - present)),
        tuple(sorted(present - set(expected) - set(irregular))),
        irregular,
        read_marker(folder) == BUNDLE_KIND,
    )


def describe(verdict: Verdict, folder: Path) -> str:
    """One line for the CLI."""
    if verdict.ok:
        return f"{folder}: all {verdict.checked} files match {SUMS}"
    parts = [
        f"{label} {', '.join(names)}"
        for label, names in (
            ("changed:", verdict.changed),
            ("missing:", verdict.missing),
            ("not listed:", verdict.extra),
            ("not regular files:", verdict.not_regular),
        )
        if names
    ]
    if not verdict.marked:
        parts.append(f"no dynshift marker ({MARKER}): not a bundle dynshift wrote")
    return f"{folder} does not match {SUMS}: " + "; ".join(parts)


def check_remote(remote: str) -> None:
    """Minari's remotes are ``hf://ORG`` (Hugging Face) or ``gcp://BUCKET``; dynshift hands
    bundles to the Hugging Face one."""
    org = remote.removeprefix("hf://")
    if not remote.startswith("hf://") or not org or "/" in org:
        raise DynshiftError(f"--to must be hf://ORG (a Hugging Face organisation), got {remote!r}")


def upload(folder: Path, remote: str, token: str) -> list[str]:
    """Hands a verified bundle's datasets to Minari's own upload (`minari.upload_dataset`).

    Minari reads the dataset from `MINARI_DATASETS_PATH` and the remote from `MINARI_REMOTE`
    (``hf://ORG``); both are set to the bundle and `remote` for the call. Needs the network.
    """
    import minari

    check_remote(remote)
    verdict = verify(folder)
    if not verdict.ok:
        raise DynshiftError(describe(verdict, folder))
    root = Path(folder) / "datasets"
    ids = sorted(
        p.parent.parent.relative_to(root).as_posix() for p in root.rglob("data/metadata.json")
    )
    with datasets_root(root, remote=remote):
        for dataset_id in ids:
            minari.upload_dataset(dataset_id, token)
    return ids
