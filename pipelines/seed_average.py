"""How much of a scorer's miss on a board case is its fit's variance: the scores of K fits that
differ only in their seed, averaged.

Each fit's own error moves with its seed (initial weights, batches, the hold-out split); the
gap it reads does not. Averaging the scores of K fits (all in the labels' units, so a plain
mean) cuts the first and keeps the second, at K times the fit's cost. Where the average keeps
much more than one fit, variance is what holds the scorer back; where it keeps about as much,
the error is one every seed shares. On seed 0's draw of the case (as `mass_judge.py --case`
records it), one row is appended to `--out` with each fit's precision at xi = 0.25 and that
of the mean of each consecutive 2 and of all K.

    python pipelines/seed_average.py --case walker2d/mass-paper --fits 4 \\
        --out docs/results/mass-error-v2/seed-average.jsonl
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from map_variants import judged
from mass_judge import append_row, case_data

from dynshift.leaderboard.judge import with_spelled_settings
from dynshift.scoring import DEFAULT_SCORER, make_scorer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--case", required=True, help="a full-board case, e.g. hopper/mass-paper")
    parser.add_argument("--scorer", default=DEFAULT_SCORER, help="NAME or NAME:key=value;...")
    parser.add_argument("--fits", type=int, default=4, help="fits, seeds 0 to K - 1")
    parser.add_argument("--out", type=Path, required=True, help="rows file (appended)")
    args = parser.parse_args()
    if args.fits < 2:
        parser.error(f"--fits must be at least 2 to average, got {args.fits}")
    data, target, source = case_data(args.case)
    name, settings = with_spelled_settings(args.scorer) or (args.scorer, {})
    scores = []
    for seed in range(args.fits):
        scorer = make_scorer(name, seed, settings)
        scorer.fit(target, source)
        scores.append(np.asarray(scorer.score(source), dtype=np.float64))
        print(f"{args.case} seed {seed}: {judged(scores[-1], source.gaps):.3f}", flush=True)
    pairs = [np.mean(scores[k : k + 2], axis=0) for k in range(0, args.fits - 1, 2)]
    row = {
        "case": args.case, "scorer": name, "settings": settings, "seeds": list(range(args.fits)),
        "precision": [judged(s, source.gaps) for s in scores],
        "mean_of_2": [judged(s, source.gaps) for s in pairs],
        "mean_of_all": judged(np.mean(scores, axis=0), source.gaps),
        "target": data["target"], "source": data["source"],
    }  # fmt: skip
    append_row(args.out, row)
    print(f"mean of 2: {row['mean_of_2']}, of all {args.fits}: {row['mean_of_all']:.3f}")


if __name__ == "__main__":
    main()
