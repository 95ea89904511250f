"""`dynshift compare`: the paper-style table of run folders, task x method over seeds."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from dynshift.core.errors import DynshiftError
from dynshift.offline.methods import METHODS


def run_folders(paths: list[Path]) -> list[Path]:
    """Run folders, a folder of runs (what `train` with several runs writes) expanded."""
    out = []
    for folder in map(Path, paths):
        if (folder / "run.json").exists():
            out.append(folder)
            continue
        inner = sorted(p.parent for p in folder.glob("*/run.json"))
        if not inner:
            raise DynshiftError(f"{folder} is not a run folder, nor a folder of runs (no run.json)")
        out += inner
    return out


def compare(run_dirs: list[Path], baseline: str | None = None) -> str:
    """The paper-style table: task x method, mean +- std over seeds, change against `baseline`.

    A folder of runs (the --out of a stacked `train`) counts as all the runs in it.
    """
    results: dict[tuple[str, str], list[float]] = defaultdict(list)
    for folder in run_folders(run_dirs):
        run = json.loads((folder / "run.json").read_text())
        results[(run["task"], run["method"])].append(run["final_normalised_score"])
    methods = [m for m in METHODS if any(k[1] == m for k in results)]
    methods += sorted({k[1] for k in results} - set(methods))  # runs of unregistered methods
    if baseline is not None and baseline not in methods:
        raise DynshiftError(f"baseline {baseline!r} has no runs; methods: {', '.join(methods)}")
    lines = ["| task | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    for task in sorted({k[0] for k in results}):
        cells = []
        base = results.get((task, baseline)) if baseline else None
        for m in methods:
            scores = results.get((task, m))
            if not scores:
                cells.append("")
                continue
            cell = f"{np.mean(scores):.1f} +- {np.std(scores):.1f} (n={len(scores)})"
            if base and m != baseline:
                cell += f", {np.mean(scores) - np.mean(base):+.1f} vs {baseline}"
            cells.append(cell)
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
