"""How much two trained IGDF scorers agree on which source transitions to keep.

The reduced reproduction trains one scorer per seed (and one in its filter stage). When a
scorer separates the domains completely its source scores pile up at the floor of h = exp(cos),
e^-1, and the top-xi ranking inside the source is decided by differences near float noise; the
overlap of two scorers' kept sets then falls towards xi (what two random choices share).

    python pipelines/scorer-agreement.py SOURCE_ID SCORER_DIR SCORER_DIR... [--xi 0.25]
"""

from __future__ import annotations

import argparse
import itertools
import math

import numpy as np

from dynshift import data as datasets
from dynshift.filtering.select import select_top
from dynshift.scoring import load_scorer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source")
    parser.add_argument("scorers", nargs="+")
    parser.add_argument("--xi", type=float, default=0.25)
    args = parser.parse_args()
    source = datasets.read_transitions(datasets.load(args.source))
    kept = {}
    for path in args.scorers:
        scores = load_scorer(path).score(source)
        near_floor = float(np.mean(scores < math.exp(-1) * 1.001))
        kept[path] = select_top(scores, args.xi)[0]
        print(
            f"{path}: median {np.median(scores):.6f}, {near_floor:.1%} within 0.1% of e^-1, "
            f"{np.mean(scores > 1):.2%} above 1"
        )
    for a, b in itertools.combinations(args.scorers, 2):
        shared = (kept[a] & kept[b]).sum() / kept[a].sum()
        print(f"kept by both {a} and {b}: {shared:.1%} (random choices: {args.xi:.0%})")


if __name__ == "__main__":
    main()
