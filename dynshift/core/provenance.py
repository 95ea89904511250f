"""Which code made an output: dynshift's git commit, when it runs from a checkout.

A package version alone (0.1.0 over many commits) does not say which code wrote a dataset or
trained a run; an editable install from a checkout can say exactly. An installed wheel has no
checkout, and then only the version is recorded.
"""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]  # the checkout, if dynshift runs from one


@functools.cache
def source_revision() -> str | None:
    """The checkout's commit, "+dirty" if tracked files differ from it; None without git."""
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
