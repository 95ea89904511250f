"""What a lost machine costs an expert's SAC run: a warm restart against the run that went on.

An expert unit lands its SB3 checkpoint (weights and optimisers, no replay buffer); a unit on
a machine without the work folder warm-restarts from it (`SACRun.warm_start`: the buffer
refills with `learning_starts` random steps, then training goes on). This benchmark takes a
run that kept its work folder, warm-restarts a copy of it from its checkpoint at `--from`
in a fresh folder, trains the copy to `--to`, and sets the copy's evaluations beside the
original's at the same steps (same settings, same seeds per chunk, so the two differ by the
lost buffer alone).

    python benchmarks/bench_warm_restart.py --run workdir/experts/hopper-seed0-DIGEST \\
        --from 150000 --to 200000 [--write docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_envs import write_section

from dynshift.data.experts import ExpertUnit, scored
from dynshift.data.sac import SACRun

SECTION = "## Expert SAC: a warm restart after a lost machine (bench_warm_restart.py)"


def went_on(run: Path, stop: int, patience: float = 3600.0) -> dict[int, dict[str, float]]:
    """The original run's evaluations once it has reached `stop` (it may still be training
    beside this benchmark: waited for, up to `patience` seconds)."""
    deadline = time.monotonic() + patience
    while True:
        evals = {int(e["step"]): e for e in json.loads((run / "run.json").read_text())["evals"]}
        if stop in evals:
            return evals
        if time.monotonic() > deadline:
            raise SystemExit(f"{run} has no evaluation at step {stop}")
        time.sleep(30)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--run", type=Path, required=True, help="a SAC run folder that went on")
    parser.add_argument("--from", dest="start", type=int, required=True)
    parser.add_argument("--to", dest="stop", type=int, required=True)
    parser.add_argument("--write", type=Path, default=None)
    args = parser.parse_args()
    record = json.loads((args.run / "run.json").read_text())
    env = record["env"]
    sac = ExpertUnit(env=env, seed=record["seed"]).sac()
    with tempfile.TemporaryDirectory() as tmp:
        copy = SACRun(Path(tmp), env, "", record["seed"], sac)
        if copy.folder.name != args.run.name:
            raise SystemExit(f"{args.run} is not an expert run of RL Zoo's settings")
        before = [e for e in record["evals"] if e["step"] <= args.start]
        copy.warm_start(args.run / "checkpoints" / f"step_{args.start}.zip", before)
        began = time.perf_counter()
        state = copy.train(until=args.stop)
        seconds = time.perf_counter() - began
    original = went_on(args.run, args.stop)
    warm = {int(e["step"]): e for e in state.evals if e["step"] > args.start}
    steps = sorted(warm)
    rows = [(s, scored(env, [original[s]])[0], scored(env, [warm[s]])[0]) for s in steps]
    kept = statistics.mean(o["d4rl_score"] for _, o, _ in rows)
    restarted = statistics.mean(w["d4rl_score"] for _, _, w in rows)
    at_start = scored(env, [original[args.start]])[0]["d4rl_score"]
    lines = [
        SECTION,
        "",
        f"{date.today()}, {platform.machine()}, {os.cpu_count()} cores. Command: `python "
        f"benchmarks/bench_warm_restart.py --run {args.run.name} --from {args.start} --to "
        f"{args.stop}` ({env}, RL Zoo's settings, 10-episode evaluations).",
        "",
        "| step | the run that went on: return (D4RL) | warm-restarted at "
        f"{args.start}: return (D4RL) |",
        "|---|---|---|",
        *(
            f"| {s} | {o['return']:.0f} ({o['d4rl_score']:.1f}) | "
            f"{w['return']:.0f} ({w['d4rl_score']:.1f}) |"
            for s, o, w in rows
        ),
        "",
        f"At step {args.start} the run scored {at_start:.1f}. Over the next "
        f"{args.stop - args.start} steps the run that kept its buffer averages "
        f"{kept:.1f}, the warm restart {restarted:.1f} ({restarted - kept:+.1f}); the "
        f"restart's first {sac.learning_starts} steps refill the buffer with random actions "
        f"(its {args.stop - args.start} steps took {seconds / 60:.0f} min). One seed and "
        "consecutive evaluations of a noisy env: a difference within the run's own "
        "evaluation-to-evaluation spread is no cost measured.",
    ]
    text = "\n".join(lines)
    print(text)
    if args.write:
        write_section(args.write, text)


if __name__ == "__main__":
    main()
