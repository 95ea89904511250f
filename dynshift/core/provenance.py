"""Which code made an output, and on what: dynshift's git commit and the machine.

A package version alone (0.1.0 over many commits) does not say which code wrote a dataset or
trained a run; an editable install from a checkout can say exactly. An installed wheel has no
checkout, and then only the version is recorded.

The machine is recorded because the same seed gives the same numbers only on the same
arithmetic: SAC and IQL amplify a one-ulp difference into another dataset or curve, and such
differences come from a package release (MuJoCo 4.1.0 steps Hopper-v5 about 1e-14 away from
4.0.1) as well as from another CPU's kernels or thread count.
"""

from __future__ import annotations

import functools
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]  # the checkout, if dynshift runs from one


@functools.cache
def source_revision() -> str | None:
    """The checkout's commit, "+dirty" if tracked files differ from it; None without git.

    Read once, when this module is imported (below): an output written hours later, after
    the checkout moved on, names the commit its process started from, not the later one.
    """
    if not (ROOT / ".git").exists() or not (ROOT / "pyproject.toml").is_file():
        return None
    try:
        commit = _git("rev-parse", "HEAD")
        changed = _git("--no-optional-locks", "status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return None  # no git, or a checkout git refuses (another user's, say)
    return commit + ("+dirty" if changed else "")


def _git(*args: str) -> str:
    done = subprocess.run(
        ["git", "-C", str(ROOT), *args], capture_output=True, text=True, timeout=30, check=True
    )
    return done.stdout.strip()


source_revision()  # pinned at import (see its docstring)


def machine() -> dict[str, Any]:
    """The platform an output was computed on (see module doc), for its provenance."""
    import torch

    from dynshift.core.threads import GOVERNOR

    return {
        "python": platform.python_version(),
        "system": f"{platform.system()} {platform.release()}",
        "arch": platform.machine(),
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "threads_chosen_by": GOVERNOR.chooser(),
    }


@functools.cache
def cpu_model() -> str:
    """The CPU's model name (Linux's /proc/cpuinfo), else what `platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"
