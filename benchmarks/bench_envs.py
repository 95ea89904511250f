"""Steps/s of every paper preset against the stock v5 env, measured side by side.

Each round steps the stock env and then each shifted env for the same number of steps with the
same pre-drawn actions, so machine noise hits both alike; the reported ratio is the median over
rounds. Also times `make-env` (patch + compile + verification) per preset.

    python benchmarks/bench_envs.py [--steps 5000] [--rounds 5] [--write docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import platform
import re
import statistics
import time
from datetime import date
from pathlib import Path

import gymnasium
import numpy as np

from dynshift import BASE_ENVS, PRESETS
from dynshift.envs.variants import build_variant

SECTION = "## Shifted environments (bench_envs.py)"


def steps_per_second(env: gymnasium.Env, actions: np.ndarray) -> tuple[float, float]:
    """(env steps/s, fraction of the time spent in MuJoCo's own `do_simulation`)."""
    raw = env.unwrapped
    simulate = raw.do_simulation
    physics = 0.0

    def timed(ctrl: np.ndarray, n_frames: int) -> None:
        nonlocal physics
        t = time.perf_counter()
        simulate(ctrl, n_frames)
        physics += time.perf_counter() - t

    raw.do_simulation = timed
    env.reset(seed=0)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    total = time.perf_counter() - start
    raw.do_simulation = simulate
    return len(actions) / total, physics / total


Row = tuple[str, float, float, float, float]


def bench_env(env_name: str, steps: int, rounds: int) -> list[Row]:
    base = BASE_ENVS[env_name]
    stock = gymnasium.make(base.gym_id)
    presets = [p for p in PRESETS.values() if p.paper and p.env == env_name]
    shifted = {p.name: gymnasium.make(p.gym_id) for p in presets}
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, stock.action_space.shape[0]))
    names = [base.gym_id, *shifted]
    ratios: dict[str, list[float]] = {name: [] for name in names}
    rest_ratios: dict[str, list[float]] = {name: [] for name in names}
    speeds: dict[str, list[float]] = {name: [] for name in names}
    for _ in range(rounds):
        for name, env in shifted.items():
            ref, ref_physics = steps_per_second(stock, actions)
            sps, physics = steps_per_second(env, actions)
            speeds[base.gym_id].append(ref)
            speeds[name].append(sps)
            ratios[name].append(sps / ref)
            # Time per step outside MuJoCo's simulation: what dynshift itself could add.
            rest_ratios[name].append((1 - ref_physics) / ref / ((1 - physics) / sps))
    rows = [(base.gym_id, statistics.median(speeds[base.gym_id]), 1.0, 1.0, float("nan"))]
    for p in presets:
        start = time.perf_counter()
        build_variant(base, p.shift, preset=p)
        make_env_s = time.perf_counter() - start
        rows.append(
            (
                p.name,
                statistics.median(speeds[p.name]),
                statistics.median(ratios[p.name]),
                statistics.median(rest_ratios[p.name]),
                make_env_s,
            )
        )
    return rows


def render(rows: list[Row], steps: int, rounds: int) -> str:
    lines = [
        SECTION,
        "",
        f"{date.today()}, {platform.machine()}, {platform.processor() or 'cpu'}, "
        f"Python {platform.python_version()}; {steps} random-action steps per env per round, "
        f"{rounds} rounds, each shifted env measured right after the stock one; median ratio.",
        "Command: `python benchmarks/bench_envs.py`. Goal: ratio >= 0.95 except action noise.",
        "*Outside-physics ratio*: the stock env's time per step outside MuJoCo's `do_simulation`",
        "over the shifted env's, i.e. what dynshift's env adds (1.0 = nothing). Where the total",
        "ratio is lower, the shifted physics itself costs more (e.g. joints held at their limits).",
        "",
        "| env | steps/s | ratio to stock | outside-physics ratio | make-env wall (s) |",
        "|---|---|---|---|---|",
    ]
    for name, sps, ratio, rest, make_s in rows:
        wall = "" if np.isnan(make_s) else f"{make_s:.2f}"
        lines.append(f"| {name} | {sps:,.0f} | {ratio:.3f} | {rest:.3f} | {wall} |")
    return "\n".join(lines) + "\n"


def write_section(path: Path, text: str) -> None:
    """Replaces the section of the results page whose header is `text`'s first line (or
    appends it), keeping every other section as it is."""
    header = text.splitlines()[0]
    old = path.read_text() if path.exists() else "# Benchmarks\n\n"
    sections = [sec.rstrip("\n") + "\n\n" for sec in re.split(r"(?m)^(?=## )", old) if sec]
    block = text.rstrip("\n") + "\n\n"
    if any(sec.splitlines()[0] == header for sec in sections):
        sections = [block if sec.splitlines()[0] == header else sec for sec in sections]
    else:
        sections.append(block)
    path.write_text("".join(sections).rstrip("\n") + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--write", type=Path, default=None)
    args = parser.parse_args()
    rows = [row for env in BASE_ENVS for row in bench_env(env, args.steps, args.rounds)]
    text = render(rows, args.steps, args.rounds)
    print(text)
    if args.write:
        write_section(args.write, text)


if __name__ == "__main__":
    main()
