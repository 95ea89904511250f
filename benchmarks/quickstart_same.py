"""Whether the quickstart runs in WORK/a, WORK/b, ... made the same outputs.

Datasets by the content hash of their transitions, IQL runs by their metrics (step, score) and
final score, bundles file by file (metadata records timings and the absolute workdir, so those
files differ between folders by design).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path

import minari

from dynshift.data.minari_io import read_transitions

IDS = (
    "quick/hopper/medium-v0",
    "quick/hopper-morph/replay-v0",
    "quick/hopper-morph/replay-igdf-v0",
)
RUNS = ("mix-s0", "igdf-s0")


def digest(workdir: Path) -> dict[str, str]:
    os.environ["MINARI_DATASETS_PATH"] = str(workdir / "minari")
    out = {i: read_transitions(minari.load_dataset(i)).content_hash()[:16] for i in IDS}
    for run in RUNS:
        rows = [
            ",".join(r.split(",")[:2])
            for r in (workdir / "runs" / run / "metrics.csv").read_text().splitlines()
        ]
        out[f"{run} curve"] = hashlib.sha256("\n".join(rows).encode()).hexdigest()[:16]
        record = json.loads((workdir / "runs" / run / "run.json").read_text())
        out[f"{run} final"] = f"{record['final_normalised_score']:.4f}"
    return out


def bundle_files(workdir: Path) -> dict[str, str]:
    lines = (workdir / "bundle" / "SHA256SUMS").read_text().splitlines()
    return {name: digest for digest, name in (line.split("  ", 1) for line in lines)}


def main(work: Path, names: list[str]) -> None:
    folders = {n: work / n / "workdir" / "quickstart" for n in names}
    rows = {n: digest(f) for n, f in folders.items()}
    for key in rows[names[0]]:
        values = [rows[n][key] for n in names]
        print(f"{key:36s} {'same' if len(set(values)) == 1 else 'DIFFERENT'}  {values[0]}")
    first = bundle_files(folders[names[0]])
    for n in names[1:]:
        other = bundle_files(folders[n])
        differing = [f for f in first if first[f] != other.get(f)]
        print(f"bundle {n} vs {names[0]}: differing files {differing}")


if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2:])
