"""How well each scorer finds target-dynamics transitions in a mixed Hopper source.

One behaviour policy (a short SB3 SAC run on the stock Hopper, sampled stochastically) collects
the target data in Hopper-v5 and a source made of half stock-dynamics and half shifted-dynamics
transitions, for three shifts (big head, broken joints, foot mass). Ground truth is which half
a source transition came from. Reported: precision at xi = 0.5 (the fraction of kept
transitions that are stock) and ROC AUC of the scores, for igdf, igdf-binary, dara and random,
all with their default settings (7000 updates).

    python benchmarks/bench_filter_quality.py [--sac-steps 20000] [--n 20000] [--write FILE]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_envs import write_section

import dynshift
from dynshift.core.transitions import concatenate
from dynshift.data.rollouts import rollout
from dynshift.data.sac import SACConfig, SACRun, sampling
from dynshift.filtering.select import roc_auc, select_top
from dynshift.scoring import SCORERS, make_scorer

SECTION = "## Filter quality on mixed Hopper sources (bench_filter_quality.py)"
SHIFTS = ("hopper-morph", "hopper-broken", "hopper-mass")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sac-steps", type=int, default=20000)
    parser.add_argument("--n", type=int, default=20000, help="transitions per part")
    parser.add_argument("--workdir", type=Path, default=Path("bench-work"))
    parser.add_argument("--write", type=Path, default=None)
    args = parser.parse_args()
    sac = SACConfig(
        total_steps=args.sac_steps,
        learning_starts=args.sac_steps // 4,
        eval_every=args.sac_steps // 4,
        eval_episodes=3,
    )
    run = SACRun(args.workdir / "sac", "hopper", "", 0, sac)
    state = run.train()
    actor = run.load_policy(state.steps)
    target = rollout(dynshift.make_env("hopper"), sampling(actor, 1), args.n, seed=1)
    rows = []
    for shift in SHIFTS:
        same = rollout(dynshift.make_env("hopper"), sampling(actor, 2), args.n, seed=2)
        other = rollout(dynshift.make_env(shift), sampling(actor, 3), args.n, seed=3)
        source = concatenate([same, other])
        truth = np.r_[np.ones(len(same), dtype=bool), np.zeros(len(other), dtype=bool)]
        for name in SCORERS:
            scorer = make_scorer(name)
            start = time.perf_counter()
            scorer.fit(target, source)
            scores = scorer.score(source)
            keep, _ = select_top(scores, 0.5)
            rows.append(
                (
                    shift,
                    name,
                    float((keep & truth).mean() / keep.mean()),
                    roc_auc(scores[truth], scores[~truth]),
                    time.perf_counter() - start,
                )
            )
            print(rows[-1], file=sys.stderr)
    text = render(rows, args, state.evals[-1]["return"])
    print(text)
    if args.write:
        write_section(args.write, text)


def render(rows: list[tuple], args: argparse.Namespace, policy_return: float) -> str:
    lines = [
        SECTION,
        "",
        f"{date.today()}, {platform.machine()}, {os.cpu_count()} cores. Command: "
        "`python benchmarks/bench_filter_quality.py`. Behaviour policy: SB3 SAC after "
        f"{args.sac_steps} steps on Hopper-v5 (evaluation return {policy_return:.0f}), sampled; "
        f"target {args.n} transitions; source {args.n} stock + {args.n} shifted transitions.",
        "",
        "| source shift | scorer | precision at xi = 0.5 | ROC AUC | fit + score (s) |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {shift} | {name} | {prec:.3f} | {auc:.3f} | {secs:.0f} |"
        for shift, name, prec, auc, secs in rows
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
