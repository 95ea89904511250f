"""Registered scorers, with settings, on `mass_error.py`'s data as the board judges them.

The target is the study's first `--target-size` rows (the board's 1e4), the source its
labelled source; each scorer fits with seeds 0 and 1 and is judged at xi = 0.25 against the
labels (precision, Spearman). One row per scorer and seed is appended to `--out`.

    python pipelines/mass_judge.py --study docs/results/mass-error \\
        model-delta "model-shared-gap:lr=3e-3;lr_schedule=cosine;updates=15000"
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from dynshift.data.minari_io import load, read_transitions
from dynshift.filtering.select import label_agreement, select_top
from dynshift.scoring import make_scorer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("specs", nargs="+", help="NAME or NAME:key=value;key=value")
    parser.add_argument("--study", type=Path, required=True, help="mass_error.py's --out")
    parser.add_argument("--target-size", type=int, default=10_000)
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--out", type=Path, help="rows file (default: STUDY/judged.jsonl)")
    args = parser.parse_args()
    data = json.loads((args.study / "study.json").read_text())["data"]
    target = read_transitions(load(data["target"]["id"])).take(np.arange(args.target_size))
    source = read_transitions(load(data["source"]["id"]))
    out = args.out or args.study / "judged.jsonl"
    for spec in args.specs:
        name, _, text = spec.partition(":")
        settings = dict(item.split("=", 1) for item in text.split(";")) if text else {}
        for seed in (int(s) for s in args.seeds.split(",")):
            start = time.perf_counter()
            scorer = make_scorer(name, seed, settings)
            scorer.fit(target, source)
            scores = scorer.score(source)
            keep, _ = select_top(scores, 0.25)
            agree = label_agreement(scores, np.asarray(source.gaps), keep)
            row = {
                "scorer": name, "settings": settings, "seed": seed,
                "config": scorer.config_dict(), "precision": agree["precision"],
                "spearman": agree["spearman_score_vs_negative_gap"],
                "seconds": time.perf_counter() - start,
                "target": data["target"], "target_rows": args.target_size, "source": data["source"],
            }  # fmt: skip
            with out.open("a") as f:
                f.write(json.dumps(row) + "\n")
            print(f"{spec} seed {seed}: precision {row['precision']:.3f}", flush=True)


if __name__ == "__main__":
    main()
