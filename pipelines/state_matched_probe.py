"""Do the scorers see dynamics when the states match? A counterfactual probe of the gap sweep.

The gap sweep's sources are one policy in a shifted body, so they differ from the target twice:
in their dynamics and in the states the policy visits there. This probe removes the second
difference. Its source is the target's own recorded transitions (rows the 10% target does not
hold), each re-stepped from its recorded simulator state with its recorded action in the
shifted env: the target's (s, a), the shifted env's s'. Labels are exact: the gap between that
s' and the target's recorded s'. Every scorer is trained against the 10% target and judged
against them as in `gap_sweep.py`, so a precision above random here and below random in the
sweep says the sweep's failure comes from where the source's states are, not from what its
dynamics do. Rows carry terminals and rewards as recorded (the scorers read s, a, s').

    python pipelines/state_matched_probe.py --target TARGET_ID --full FULL_ID \
        --level foot-mass:0.5:mass:foot=0.5x --level head:0.075:geom-size:torso_geom=0.075 \
        --results docs/results/matched/probe/probe.json --table docs/results/matched/probe/probe.md
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from dynshift import data as datasets
from dynshift.core.transitions import Transitions
from dynshift.data.labels import gap, target_next_observations
from dynshift.data.minari_io import read_sim_states
from dynshift.envs.build import make_env

sys.path.insert(0, str(Path(__file__).parent))
from gap_sweep import SCORERS, made_with, measure, missing, record, table  # a sibling script


def state_matched_source(full_id: str, env: str, shift: str, rows: slice) -> Transitions:
    """`rows` of the full target dataset, their s' replaced by the shifted env's, labelled."""
    full = datasets.load(full_id)
    everything = datasets.read_transitions(full)
    data = everything.take(np.arange(len(everything))[rows])
    states = read_sim_states(full).before[rows]
    shifted_next = target_next_observations(make_env(env, shift), states, data.actions)
    std = data.next_observations.std(axis=0)
    return Transitions(
        data.observations,
        data.actions,
        data.rewards,
        shifted_next,
        data.terminals,
        data.timeouts,
        gaps=gap(shifted_next, data.next_observations, std),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--target", required=True, help="the 10% target the scorers train on")
    parser.add_argument("--full", required=True, help="the target dataset it is the start of")
    parser.add_argument("--level", action="append", required=True, help="FAMILY:LEVEL:SHIFT")
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--size", type=int, default=100_000)
    parser.add_argument("--scorers", default=",".join(SCORERS))
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--xi", type=float, default=0.25)
    parser.add_argument("--results", type=Path, required=True)
    parser.add_argument("--table", type=Path)
    args = parser.parse_args()
    args.results.parent.mkdir(parents=True, exist_ok=True)
    target = datasets.read_transitions(datasets.load(args.target))
    rows = slice(len(target), len(target) + args.size)  # the rows after the target's own
    done = json.loads(args.results.read_text()) if args.results.exists() else []
    have = {(r["family"], r["level"], r["scorer"], r["seed"]) for r in done}
    for text in args.level:
        family, level, shift = text.split(":", 2)
        todo = missing(have, family, float(level), args.scorers.split(","), args.seeds)
        if not todo:
            continue
        source = state_matched_source(args.full, args.env, shift, rows)
        assert source.gaps is not None
        origin = made_with(target, source)
        for name, seed in todo:
            row = {"family": family, "level": float(level)}
            row |= {"source": f"{args.full}[{rows.start}:{rows.stop}]"}
            row |= {"shift": shift, "scorer": name, "seed": seed, "xi": args.xi}
            row |= {"n_source": len(source), "mean_gap": float(source.gaps.mean())}
            row |= measure(name, target, source, args.xi, seed) | {"made_with": origin}
            record(row, done, args.results)
    text = table(done, args.scorers.split(","))
    print(text)
    if args.table:
        args.table.write_text(text)


if __name__ == "__main__":
    main()
