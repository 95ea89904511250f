"""HDF5 files from users (imports, dataset folders), checked before a byte of data is read.

`core.documents` bounds what a YAML or JSON file can make a parser do; this module does the
same for HDF5, whose header can promise far more than the file holds. Three things in a small
file can crash or exhaust a naive reader: a dataset that declares more rows than it stores (a
2.9 KB file declaring 1e10 rows of fill values makes `dset[()]` allocate 410 GiB), links (a
soft link that points at itself loops; an external link or external raw storage reads another
file of the machine), and dtypes that are not plain numbers (complex, strings, compounds),
which would travel on into datasets as they are. So every array is checked from its header:
reached through hard links only, stored in this file, of a real float, integer or bool dtype,
and declaring no more bytes than its stored chunks can expand to and than memory can hold.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from dynshift.core.errors import DynshiftError

REAL_KINDS = "biuf"  # bool, signed and unsigned integers, floats
MAX_EXPANSION = 1100  # deflate, HDF5's usual filter, expands at most about 1032 times
SMALL_BYTES = 2**20  # below this, a declared size is never refused for its storage
MEMORY_FRACTION = 0.5  # of the memory the machine has free when the file is read


def memory_budget() -> int:
    """Bytes one file's arrays may take once read: half of what the machine has free."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(int(line.split()[1]) * 1024 * MEMORY_FRACTION)
    except OSError:
        pass
    pages = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    return int(pages * MEMORY_FRACTION)


def checked_array(f: h5py.File, name: str, where: str) -> h5py.Dataset:
    """The array at `name`, refused (one line, naming `where`) unless it is safe to read.

    The checks read headers only, so they cost microseconds however large the array is.
    """
    node: h5py.Group | h5py.Dataset = f
    for part in name.strip("/").split("/"):
        link = node.get(part, getlink=True) if isinstance(node, h5py.Group) else None
        if link is None:
            raise DynshiftError(f"{where}: it has no {name}")
        if not isinstance(link, h5py.HardLink):
            kind = "an external link" if isinstance(link, h5py.ExternalLink) else "a soft link"
            raise DynshiftError(
                f"{where}: {name} is {kind}; dynshift reads only arrays stored in the file"
            )
        node = node[part]
    if not isinstance(node, h5py.Dataset):
        raise DynshiftError(f"{where}: {name} is a group where an array belongs")
    check_stored(node.id, name, where)
    return node


def refuse_links(f: h5py.File, where: str) -> None:
    """Refuses a file with any soft or external link (one walk of its link table: 0.3 s for
    the 22,592 links of a 1e6-step dataset)."""
    hard = h5py.h5l.TYPE_HARD

    def visit(name: bytes, info: h5py.h5l.LinkInfo) -> bytes | None:
        return name if info.type != hard else None

    found = f.id.links.visit(visit, info=True)
    if found is not None:
        raise DynshiftError(
            f"{where}: {found.decode(errors='replace')} is a link; dynshift reads only arrays "
            "stored in the file"
        )


def check_stored(array: h5py.h5d.DatasetID, name: str, where: str) -> tuple[Any, np.dtype]:
    """Refuses an array that is not a plain real number array stored in this file, or that
    declares more than its storage can hold; returns its shape and dtype (which the caller
    allocates with). From its header only: about 40 microseconds, most of it the shape and
    dtype a reader needs anyway."""
    shape, dtype = array.shape, array.dtype
    if dtype.kind not in REAL_KINDS:
        raise DynshiftError(
            f"{where}: {name} holds {dtype} values; valid: real floats, integers, bools"
        )
    if array.get_offset() is None:  # not one block in this file: chunked, compact, elsewhere
        plist = array.get_create_plist()
        if plist.get_layout() == h5py.h5d.VIRTUAL or plist.get_external_count():
            raise DynshiftError(
                f"{where}: {name} keeps its data in other files; dynshift reads only arrays "
                "stored in the file"
            )
    declared = math.prod(shape) * dtype.itemsize
    stored = array.get_storage_size()
    if declared > max(SMALL_BYTES, MAX_EXPANSION * stored):
        raise DynshiftError(
            f"{where}: {name} declares {shape} ({_size(declared)}) but stores "
            f"{_size(stored)}: a damaged or hostile header"
        )
    return shape, dtype


def check_fits(arrays: Iterable[h5py.Dataset], where: str) -> None:
    """Refuses arrays that together would take more than the memory budget."""
    total = sum(a.size * a.dtype.itemsize for a in arrays)
    budget = memory_budget()
    if total > budget:
        raise DynshiftError(
            f"{where}: its arrays take {_size(total)} once read; this machine can spare "
            f"{_size(budget)} (half of its free memory)"
        )


def _size(n: int) -> str:
    value = float(n)
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if value < 1024:
            return f"{n} bytes" if unit == "bytes" else f"{value:.1f} {unit}"
        value /= 1024
    return f"{value:.1f} TiB"
