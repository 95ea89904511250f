"""How much the target's data holds a scorer back on a board case: labelled target rows on the
source's own states.

The labels give every source row its target next state s'_T, from the same simulator state and
action. A seeded draw of `--sizes` source rows with s'_T in place of s' is a target
dataset that covers exactly the states the source visits; the scorer fits on it and on the
other source rows, and is judged on those against their labels, as the board judges it. With
the board's 1e4 rows this moves only where the target's rows are; with more it also moves how
many there are. Where it keeps much more than the board's fit, the target's data is what holds
the scorer back; where it keeps about as much, the model is. One row per size is appended to
`--out`.

    python pipelines/target_ceiling.py --case walker2d/mass-paper --sizes 10000,50000 \\
        --out docs/results/mass-error-v2/target-ceiling.jsonl
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from map_variants import target_next
from mass_judge import append_row, case_data

from dynshift.leaderboard.judge import judged, with_spelled_settings
from dynshift.scoring import DEFAULT_SCORER, make_scorer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--case", required=True, help="a full-board case, e.g. hopper/mass-paper")
    parser.add_argument("--sizes", default="10000,50000", help="target rows, comma-separated")
    parser.add_argument("--scorer", default=DEFAULT_SCORER, help="NAME or NAME:key=value;...")
    parser.add_argument("--seed", type=int, default=0, help="the draw of rows and the scorer's")
    parser.add_argument("--out", type=Path, required=True, help="rows file (appended)")
    args = parser.parse_args()
    ids, _, source = case_data(args.case)
    relabelled = dataclasses.replace(source, next_observations=target_next(ids))
    name, settings = with_spelled_settings(args.scorer) or (args.scorer, {})
    order = np.random.default_rng(args.seed).permutation(len(source))
    for size in (int(n) for n in args.sizes.split(",")):
        pick = np.sort(order[:size])
        rest = np.sort(order[size:])
        target, judged_on = relabelled.take(pick), source.take(rest)
        scorer = make_scorer(name, args.seed, settings)
        measured = judged(scorer, args.scorer, target, judged_on, 0.25)
        row = {"case": args.case, "seed": args.seed, "scorer": args.scorer,
               "target_rows": size, "source_rows": len(rest),
               **{k: measured[k] for k in ("precision", "spearman", "seconds")},
               "config": measured["config"], "source": ids["source"]}  # fmt: skip
        append_row(args.out, row)
        print(f"{args.case} {size} target rows: precision {row['precision']:.3f}", flush=True)


if __name__ == "__main__":
    main()
