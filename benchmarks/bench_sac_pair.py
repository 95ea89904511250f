"""Expert SAC runs on a 2-core machine: one at a time, or two side by side (one thread each)?

An expert is 1e6 SAC steps per env (docs/collect.md, "Experts"), so what decides the plan is
SAC steps per hour of the machine. Each measurement is a real `dynshift expert-unit` process
(1 torch thread) in a fresh work folder, timed from the first update to the end of the unit
by the steps its run.json records: alone, then two at once. Rounds alternate; medians.

Run it on an otherwise idle machine (check /proc/stat): a third process on a core is what
collapses torch.

    python benchmarks/bench_sac_pair.py [--steps 6000] [--rounds 2] [--write docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_envs import write_section

SECTION = "## Expert SAC: one run at a time or two side by side (bench_sac_pair.py)"
LEARNING_STARTS = 1000


def unit(env: str, steps: int, folder: Path) -> subprocess.Popen[bytes]:
    """One expert unit to `steps` (an even count past the random steps) of a short schedule,
    as a process of one thread."""
    every = (steps - LEARNING_STARTS) // 2
    settings = {
        "total_steps": steps,
        "learning_starts": LEARNING_STARTS,
        "eval_every": every,
        "eval_episodes": 1,
    }
    args = [sys.executable, "-m", "dynshift.cli", "--threads", "1", "expert-unit"]
    args += ["--env", env, "--milestone", str(settings["total_steps"])]
    for key, value in settings.items():
        args += ["--sac", f"{key}={value}"]
    args += ["--workdir", str(folder / "work"), "--results", str(folder / "results")]
    environment = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(args, env=environment, stdout=subprocess.DEVNULL)


def rate(env: str, steps: int, together: int) -> float:
    """SAC steps per second of the machine with `together` units running at once."""
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        procs = [unit(env, steps, Path(tmp) / str(i)) for i in range(together)]
        for proc in procs:
            if proc.wait() != 0:
                raise SystemExit(f"an expert unit failed (exit {proc.returncode})")
        return together * steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--write", type=Path, default=None)
    args = parser.parse_args()
    if args.steps <= LEARNING_STARTS or (args.steps - LEARNING_STARTS) % 2:
        parser.error(f"--steps must be {LEARNING_STARTS} plus an even number of updates")
    alone, pair = [], []
    for _ in range(args.rounds):
        alone.append(rate(args.env, args.steps, 1))
        pair.append(rate(args.env, args.steps, 2))
    solo, both = statistics.median(alone), statistics.median(pair)
    text = "\n".join(
        [
            SECTION,
            "",
            f"{date.today()}, {platform.machine()}, Python {platform.python_version()}, "
            f"{os.cpu_count()} cores, idle. Command: `python benchmarks/bench_sac_pair.py "
            f"--env {args.env} --steps {args.steps} --rounds {args.rounds}`.",
            "",
            "| SAC runs at once (1 thread each) | machine's SAC steps/s | per hour | ratio |",
            "|---|---|---|---|",
            f"| one | {solo:.1f} | {solo * 3600:,.0f} | 1.00 |",
            f"| two side by side | {both:.1f} | {both * 3600:,.0f} | {both / solo:.2f} |",
            "",
            f"Each unit is {args.steps} steps of {args.env} (the first {LEARNING_STARTS} random, "
            "then one update per step, RL Zoo's settings, 1-episode evaluations), timed as "
            "whole processes (start-up included); medians of "
            f"{args.rounds} alternating rounds. The expert units run "
            + ("two at a time" if both > 1.1 * solo else "one at a time")
            + " on this machine.",
        ]
    )
    print(text)
    if args.write:
        write_section(args.write, text)


if __name__ == "__main__":
    main()
