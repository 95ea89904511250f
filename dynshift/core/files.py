"""Atomic writes: every file and folder dynshift makes appears whole or not at all.

Each writer builds its output under a temp name in the destination's own folder (same file
system, so the final rename is atomic) and renames it into place; a failure or a kill leaves
the previous output, never half of the new one.

Every folder dynshift writes carries a marker file (`MARKER`, a small JSON naming its kind), and
`--force` replaces only a folder with that marker, or an empty one (`check_replaceable`): a
mistyped `--out ~ --force` refuses, naming the folder, instead of deleting it.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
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


def sha256_of(path: Path) -> str:
    """A file's content hash, read in 1 MiB blocks (bundles hold files of gigabytes)."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def atomic_copy(source: Path, path: Path) -> None:
    """Copies `source` onto `path` atomically (a reader never sees half a file)."""

    def write(tmp: Path) -> None:
        shutil.copyfile(source, tmp)

    atomic_file(Path(path), write)


def atomic_write_text(path: Path, text: str) -> None:
    """Writes `text` to `path` atomically (see `atomic_file`)."""

    def write(tmp: Path) -> None:
        tmp.write_text(text)

    atomic_file(path, write)


MARKER = ".dynshift"
MARKER_FORMAT = 1


def write_marker(folder: Path, kind: str, manifest: bool = True) -> None:
    """Marks `folder` as dynshift's own output of `kind` (a variant, a run, a dataset...).

    With `manifest` (a folder complete when it is marked), the marker lists every file in it,
    so `--force` can tell what dynshift wrote from what a user put there since.
    """
    folder.mkdir(parents=True, exist_ok=True)
    record: dict[str, object] = {"kind": kind, "format": MARKER_FORMAT}
    if manifest:
        record["files"] = sorted(_files(folder) - {MARKER})
    (folder / MARKER).write_text(json.dumps(record) + "\n")


def _files(folder: Path) -> set[str]:
    """Every file and link under `folder`, as paths relative to it."""
    return {
        str((Path(root) / name).relative_to(folder))
        for root, dirs, names in os.walk(folder)
        for name in [*names, *(d for d in dirs if (Path(root) / d).is_symlink())]
    }


def foreign_files(folder: Path) -> list[str]:
    """The files in a marked folder that its marker's manifest does not list (none without a
    manifest: a folder marked before it was complete, or by an older dynshift)."""
    try:
        listed = json.loads((Path(folder) / MARKER).read_bytes()[:1_000_000]).get("files")
    except (OSError, ValueError, AttributeError, RecursionError):
        return []
    if not isinstance(listed, list):
        return []
    return sorted(_files(Path(folder)) - set(map(str, listed)) - {MARKER})


def read_marker(folder: Path) -> str | None:
    """The kind the folder's marker names; None without a readable marker."""
    path = Path(folder) / MARKER
    if path.is_symlink() or not path.is_file():
        return None
    try:
        kind = json.loads(path.read_bytes()[:4096]).get("kind")
    except (OSError, ValueError, AttributeError, RecursionError):  # a hostile marker too
        return None
    return kind if isinstance(kind, str) else None


def check_replaceable(path: Path, force: bool) -> None:
    """Fails before any work unless `path` may be (re)written.

    Free: it does not exist. With `force`: an empty folder, or a folder carrying dynshift's
    marker and nothing its manifest does not list. Anything else (a file, a link, a device, a
    folder dynshift did not write, files a user added to one it did) is left alone, with its
    name in the error.
    """
    path = Path(path)
    check_path_fits(path, f"cannot write {clipped(str(path))}")  # before exists(), which raises
    if not path.exists() and not path.is_symlink():
        return
    if not force:
        raise DynshiftError(f"{path} exists; pass --force to replace it")
    if path.is_symlink() or not path.is_dir():
        what = "a link" if path.is_symlink() else "not a folder"
        raise DynshiftError(f"{path} is {what}; --force replaces only folders dynshift wrote")
    if read_marker(path) is None and any(path.iterdir()):
        raise DynshiftError(
            f"{path} is not a folder dynshift wrote (no {MARKER} marker), so --force leaves it "
            "alone; remove it yourself or choose another path"
        )
    added = foreign_files(path)
    if added:
        more = f" and {len(added) - 3} more" if len(added) > 3 else ""
        raise DynshiftError(
            f"{path} holds files dynshift did not write ({', '.join(added[:3])}{more}); "
            "--force would delete them: move them out first"
        )


TEMP_NAME_ROOM = 32  # what a temp name adds to a name (".<name>.tmp-XXXXXXXX"), with room


def check_path_fits(path: Path, what: str, extra: str = "") -> None:
    """Fails before any work when `path` (plus the `extra` tail its writer adds inside it)
    breaks the file system's name or path length, the limits named in the message.

    Each name keeps `TEMP_NAME_ROOM` bytes spare, as the atomic writers put a temp name beside
    it; without this check the OS error comes at the end of the work, naming a temp path.
    """
    full = Path(path).absolute()
    anchor = next(p for p in (full, *full.parents) if os.path.exists(p))  # never raises
    try:
        name_max = os.pathconf(anchor, "PC_NAME_MAX")
        path_max = os.pathconf(anchor, "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = 255, 4096
    longest = max((name for name in full.parts), key=lambda n: len(n.encode()))
    if len(longest.encode()) > name_max - TEMP_NAME_ROOM:
        raise DynshiftError(
            f"{what}: the name {clipped(longest)} is {len(longest.encode())} bytes; this file "
            f"system allows {name_max} a name, {name_max - TEMP_NAME_ROOM} with room for "
            "dynshift's temp name"
        )
    length = len(str(full).encode()) + len(extra.encode()) + TEMP_NAME_ROOM
    if length > path_max:
        raise DynshiftError(
            f"{what}: its path would be {length} bytes with the files written inside it; this "
            f"file system allows {path_max}"
        )


def clipped(name: str, keep: int = 24) -> str:
    """A name or path for an error line, quoted: each long part cut in its middle and a path of
    many parts shortened to its ends, so the folder it lies in stays readable."""
    parts = [p if len(p) <= 2 * keep else f"{p[:keep]}...{p[-keep:]}" for p in name.split("/")]
    if len(parts) > 8:
        parts = [*parts[:5], f"...({len(parts) - 7} more)...", *parts[-2:]]
    return repr("/".join(parts))


def check_writable_dir(path: Path) -> None:
    """Fails before any work when `path` could not be created (an OS error as one line)."""
    check_path_fits(path, f"cannot write {clipped(str(path))}")
    parent = Path(path).absolute().parent
    while not parent.exists():
        parent = parent.parent
    try:
        Path(tempfile.mkdtemp(dir=parent, prefix=".dynshift-probe-")).rmdir()
    except OSError as exc:
        raise DynshiftError(f"cannot write {path}: {exc.strerror} ({parent})") from None


def swap_dir(new: Path, final: Path, trash: Path) -> None:
    """Moves the finished folder `new` to `final`; an old `final` goes to `trash` first."""
    final.parent.mkdir(parents=True, exist_ok=True)
    if final.exists():
        final.rename(trash)
    new.rename(final)


def atomic_dir(out: Path, fill: Callable[[Path], None], replace: bool, kind: str) -> None:
    """Builds a directory with `fill(tmp)` beside `out`, marks it, then renames it into place.

    `fill` receives a path that does not exist yet and must create it.

    Raises:
        DynshiftError: if `out` may not be replaced (`check_replaceable`, before any work).
    """
    out = Path(out)
    check_replaceable(out, replace)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.tmp-"))
    except OSError as exc:
        raise DynshiftError(f"cannot write {out}: {exc.strerror}") from None
    try:
        fill(tmp / "new")
        write_marker(tmp / "new", kind)
        swap_dir(tmp / "new", out, tmp / "old")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextmanager
def exclusive_lock(path: Path) -> Iterator[None]:
    """Holds an exclusive advisory lock on `path` (made if missing) for the block.

    Why: two processes (recipe steps side by side, Ray tasks on one shared disk) may ask for the
    same resumable run; the second waits for the first and then finds the work done, instead of
    both writing the same chunk. The lock dies with its process, so a killed run never leaves a
    stale lock behind.
    """
    import fcntl

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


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
