"""Speed of each torch stage alone and beside a CPU-bound neighbour, old and new thread choice.

Stages: SB3 SAC on Hopper-v5 (environment steps/s once updates run), scorer fitting
(`model-domain`, updates/s), a stacked IQL update of 7 runs (what a grid unit trains; steps/s)
and scoring 2e5 rows (rows/s). Choices: ``old`` = torch's default (one thread per core, what
dynshift used before), ``new`` = dynshift's (`dynshift.core.threads`: the cores other
processes leave free, measured and rechecked). The neighbour is one process spinning on one
core. Each measurement runs in a fresh process after a warm-up; rounds alternate the choices.

    python benchmarks/bench_threads.py [--seconds 15] [--rounds 2] [--write docs/benchmarks.md]

Run on an otherwise idle machine (check /proc/stat): the "alone" rows are the baseline.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from datetime import date
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_envs import write_section

from dynshift.core.provenance import cpu_model

STAGES = ("sac", "scorer-fit", "iql-stack", "scoring")
UNITS = {"sac": "steps/s", "scorer-fit": "updates/s", "iql-stack": "steps/s", "scoring": "rows/s"}


def _data(n: int, obs: int = 11, act: int = 3):
    import numpy as np

    from dynshift.core.transitions import Transitions

    rng = np.random.default_rng(0)
    s = rng.standard_normal((n, obs)).astype(np.float32)
    return Transitions(
        s,
        rng.uniform(-1, 1, (n, act)).astype(np.float32),
        rng.standard_normal(n).astype(np.float32),
        s + 0.1 * rng.standard_normal((n, obs)).astype(np.float32),
        np.zeros(n, dtype=bool),
        np.zeros(n, dtype=bool),
    )


def _timed(step, seconds: float, warmup: int) -> float:
    """Calls of `step` per second over `seconds`, after `warmup` calls."""
    from dynshift.core.threads import GOVERNOR

    GOVERNOR.start()
    for _ in range(warmup):
        step()
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        GOVERNOR.tick()
        step()
        n += 1
    return n / (time.perf_counter() - start)


def stage_rate(stage: str, seconds: float) -> float:
    """One stage's rate in this process (the thread choice is set by the caller)."""
    import torch

    if stage == "sac":
        import gymnasium
        from stable_baselines3 import SAC

        model = SAC("MlpPolicy", gymnasium.make("Hopper-v5"), learning_starts=100, seed=0)
        model.learn(200)  # past learning_starts: every later step is one update
        return 200 * _timed(lambda: model.learn(200, reset_num_timesteps=False), seconds, 1)
    if stage == "scorer-fit":
        from dynshift.scoring import make_scorer

        target, source = _data(10_000), _data(100_000)
        per_fit = 300

        def fit() -> None:
            make_scorer("model-domain", overrides={"updates": str(per_fit)}).fit(target, source)

        return per_fit * _timed(fit, seconds, 1)
    if stage == "iql-stack":
        from dynshift.offline.iql import IQLConfig
        from dynshift.offline.stacked import StackedIQL

        model = StackedIQL([IQLConfig(steps=10**6, seed=k) for k in range(7)], 11, 3)
        k, b = 7, 256
        batch = {
            "s": torch.randn(k, b, 11),
            "a": torch.rand(k, b, 3) * 2 - 1,
            "r": torch.randn(k, b),
            "s_next": torch.randn(k, b, 11),
            "done": torch.zeros(k, b),
            "weight": torch.ones(k, b),
        }
        return _timed(lambda: model.update(batch), seconds, 20)
    if stage == "scoring":
        from dynshift.scoring import make_scorer

        target, source = _data(10_000), _data(200_000)
        scorer = make_scorer("model-domain", overrides={"updates": "50"})
        scorer.fit(target, source)
        return len(source) * _timed(lambda: scorer.score(source), seconds, 1)
    raise SystemExit(f"unknown stage {stage}")


def measure(stage: str, choice: str, loaded: bool, seconds: float) -> dict:
    """One measurement in a fresh process, beside a spinning neighbour when `loaded`."""
    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}
    neighbour = None
    if loaded:
        neighbour = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        time.sleep(0.5)
    try:
        out = subprocess.run(
            [sys.executable, __file__, "--child", stage, choice, str(seconds)],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    finally:
        if neighbour is not None:
            neighbour.kill()
            neighbour.wait()
    return json.loads(out.strip().splitlines()[-1])


def child(stage: str, choice: str, seconds: float) -> None:
    import torch

    from dynshift.core.threads import GOVERNOR

    if choice == "old":
        GOVERNOR.request(os.cpu_count() or 1)  # torch's default: one thread per core
    rate = stage_rate(stage, seconds)
    print(json.dumps({"rate": rate, "threads": torch.get_num_threads()}))


def render(results: dict, stages: list[str], seconds: float, rounds: int) -> str:
    lines = [
        "## Threads beside a busy core (bench_threads.py)",
        "",
        f"{date.today().isoformat()}, {platform.machine()}, {cpu_model()}, "
        f"{os.cpu_count()} cores. Command: `python "
        f"benchmarks/bench_threads.py --seconds {seconds:g} --rounds {rounds}`. Medians of "
        f"{rounds} rounds, each in a fresh process after a warm-up; the neighbour is one "
        "process spinning on one core. old = torch's default (a thread per core), new = "
        "dynshift's measured choice (threads at the end in brackets).",
        "",
        "| stage | unit | old alone | old beside | old kept | new alone | new beside "
        "| new kept | new alone / old alone |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for stage in stages:
        r = {k: statistics.median(v["rate"] for v in vs) for k, vs in results[stage].items()}
        t = {k: vs[-1]["threads"] for k, vs in results[stage].items()}
        lines.append(
            f"| {stage} | {UNITS[stage]} | {r['old', False]:.0f} ({t['old', False]}) "
            f"| {r['old', True]:.0f} ({t['old', True]}) | {r['old', True] / r['old', False]:.2f}x "
            f"| {r['new', False]:.0f} ({t['new', False]}) | {r['new', True]:.0f} "
            f"({t['new', True]}) | {r['new', True] / r['new', False]:.2f}x "
            f"| {r['new', False] / r['old', False]:.2f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2], sys.argv[3], float(sys.argv[4]))
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--stages", default=",".join(STAGES))
    parser.add_argument("--write", type=Path)
    args = parser.parse_args()
    stages = args.stages.split(",")
    results: dict = {s: {} for s in stages}
    for _ in range(args.rounds):
        for stage in stages:
            for loaded in (False, True):
                for choice in ("old", "new"):
                    row = measure(stage, choice, loaded, args.seconds)
                    results[stage].setdefault((choice, loaded), []).append(row)
                    print(stage, choice, "beside" if loaded else "alone", row, flush=True)
    text = render(results, stages, args.seconds, args.rounds)
    print(text)
    if args.write:
        write_section(args.write, text)


if __name__ == "__main__":
    main()
