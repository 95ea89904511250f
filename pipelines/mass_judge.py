"""Registered scorers, with settings, on `mass_error.py`'s data as the board judges them.

The target is the study's first `--target-size` rows (the board's 1e4), the source its
labelled source; each scorer fits with seeds 0 and 1 and is judged at xi = 0.25 against the
labels (precision, Spearman). One row per scorer and seed is appended to `--out`. With
`--case` (a board case, e.g. hopper/mixture-morph) the data is that case's as the full board
records it (seed 0's draw), and the rows name the case.

    python pipelines/mass_judge.py --study docs/results/mass-error \\
        model-delta "model-shared-gap:lr=3e-3;lr_schedule=cosine;updates=15000"
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from dynshift.data.minari_io import load, read_transitions
from dynshift.leaderboard.judge import judged, with_spelled_settings
from dynshift.leaderboard.suite import PAPER, SUITES, env_cases, read_case, record_case
from dynshift.scoring import make_scorer


def case_data(name: str) -> tuple[dict[str, Any], Any, Any]:
    """A full-board case's ids, target and source (recorded unless they exist)."""
    cases = {c.name: c for env in PAPER for c in env_cases(env)}
    if name not in cases:
        raise SystemExit(f"unknown case {name!r}; valid: {', '.join(cases)}")
    ids = record_case(cases[name], SUITES["full"][1], 0)
    target, source = read_case(ids)
    return {"target": {"id": ids[0]}, "source": {"ids": ids[1:]}}, target, source


def append_row(path: Path, row: dict[str, Any]) -> None:
    """One JSON row appended to a rows file (the studies' results, resumable by hand)."""
    with path.open("a") as f:
        f.write(json.dumps(row) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("specs", nargs="+", help="NAME or NAME:key=value;key=value")
    parser.add_argument("--study", type=Path, required=True, help="mass_error.py's --out")
    parser.add_argument("--case", help="a board case instead of the study's data")
    parser.add_argument("--target-size", type=int, default=10_000)
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--out", type=Path, help="rows file (default: STUDY/judged.jsonl)")
    args = parser.parse_args()
    if args.case:
        data, target, source = case_data(args.case)
    else:
        data = json.loads((args.study / "study.json").read_text())["data"]
        target = read_transitions(load(data["target"]["id"])).take(np.arange(args.target_size))
        source = read_transitions(load(data["source"]["id"]))
    out = args.out or args.study / "judged.jsonl"
    for spec in args.specs:
        name, settings = with_spelled_settings(spec) or (spec, {})
        for seed in (int(s) for s in args.seeds.split(",")):
            measured = judged(make_scorer(name, seed, settings), name, target, source, 0.25)
            row = {
                "scorer": name, "settings": settings, "seed": seed, "config": measured["config"],
                **{k: measured[k] for k in ("precision", "spearman", "seconds")},
                "target": data["target"], "target_rows": len(target), "source": data["source"],
                **({"case": args.case} if args.case else {}),
            }  # fmt: skip
            append_row(out, row)
            print(f"{spec} seed {seed}: precision {row['precision']:.3f}", flush=True)


if __name__ == "__main__":
    main()
