"""Atomic writes: every file and folder dynshift makes appears whole or not at all.

Each writer builds its output under a temp name in the destination's own folder (same file
system, so the final rename is atomic) and renames it into place; a failure or a kill leaves
the previous output, never half of the new one.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from dynshift.core.errors import DynshiftError


def atomic_file(path: Path, write: Callable[[Path], None]) -> None:
    """Calls `write(tmp)` for a temp path beside `path`, then renames the result onto `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Writes `text` to `path` atomically (see `atomic_file`)."""

    def write(tmp: Path) -> None:
        tmp.write_text(text)

    atomic_file(path, write)


def swap_dir(new: Path, final: Path, trash: Path) -> None:
    """Moves the finished folder `new` to `final`; an old `final` goes to `trash` first."""
    final.parent.mkdir(parents=True, exist_ok=True)
    if final.exists():
        final.rename(trash)
    new.rename(final)


def atomic_dir(out: Path, fill: Callable[[Path], None], replace: bool) -> None:
    """Builds a directory with `fill(tmp)` beside `out`, then renames it into place.

    `fill` receives a path that does not exist yet and must create it.

    Raises:
        DynshiftError: if `out` exists and `replace` is False (checked before any work).
    """
    out = Path(out)
    if out.exists() and not replace:
        raise DynshiftError(f"{out} exists; pass --force to replace it")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.tmp-"))
    try:
        fill(tmp / "new")
        swap_dir(tmp / "new", out, tmp / "old")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def check_new_path(path: Path, force: bool) -> None:
    """Fails before any work when `path` exists and `force` was not given."""
    if Path(path).exists() and not force:
        raise DynshiftError(f"{path} exists; pass --force to replace it")


def read_bounded(path: Path, limit: int, what: str) -> bytes:
    """A user-given file's bytes, refused past `limit` without reading further (a device such
    as /dev/zero, or a huge file, stops here), OS errors as one line."""
    try:
        with Path(path).open("rb") as f:
            data = f.read(limit + 1)
    except OSError as exc:
        raise DynshiftError(f"cannot read {what} {path}: {exc.strerror}") from None
    if len(data) > limit:
        raise DynshiftError(f"{what} {path} is larger than {limit // 2**20} MB")
    return data
