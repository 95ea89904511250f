"""IQL gradient steps/s: dynshift's against d3rlpy's, and the IGDF sampler's overhead.

d3rlpy lives in the benchmark's own virtual environment (it is not a dynshift dependency):

    python3 -m venv bench-work/d3rlpy-venv
    bench-work/d3rlpy-venv/bin/pip install torch==2.13.0
    bench-work/d3rlpy-venv/bin/pip install d3rlpy
    python benchmarks/bench_iql.py [--steps 1500] [--write docs/benchmarks.md]

Both train on the same Hopper-shaped data (1e5 target, 1e6 source transitions, saved to an
.npz) with batch 256, 2 x 256 MLPs and the same thread count, alternating, two rounds each;
steps/s counts sampling plus the update, after a short warm-up. The sampler overhead compares
dynshift's `igdf` method (B/(2 xi) source draws, top-xi selection, weights) with `mix`.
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

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from bench_envs import write_section

from dynshift.core.transitions import Transitions
from dynshift.offline.iql import IQL, IQLConfig
from dynshift.offline.methods import Arrays, Sampler

SECTION = "## Offline RL speed (bench_iql.py)"

D3RLPY = r"""
import json, sys, time
import numpy as np, torch
import d3rlpy
from d3rlpy.logging import NoopAdapterFactory
data = np.load(sys.argv[1])
steps = int(sys.argv[2])
dataset = d3rlpy.dataset.MDPDataset(data["s"], data["a"], data["r"], data["done"],
                                    timeouts=data["timeout"])
iql = d3rlpy.algos.IQLConfig(batch_size=256).create(device="cpu:0")
iql.build_with_dataset(dataset)
kwargs = dict(show_progress=False, logger_adapter=NoopAdapterFactory(), save_interval=10**9)
iql.fit(dataset, n_steps=50, n_steps_per_epoch=50, **kwargs)
start = time.perf_counter()
iql.fit(dataset, n_steps=steps, n_steps_per_epoch=steps, **kwargs)
print(json.dumps({"steps_per_s": steps / (time.perf_counter() - start),
                  "version": d3rlpy.__version__, "threads": torch.get_num_threads()}))
"""


def hopper_like(n: int, seed: int) -> Transitions:
    r = np.random.default_rng(seed)
    timeouts = np.zeros(n, dtype=bool)
    timeouts[999::1000] = True
    return Transitions(
        r.normal(size=(n, 11)),
        r.uniform(-1, 1, (n, 3)).astype(np.float32),
        r.normal(size=n),
        r.normal(size=(n, 11)),
        np.zeros(n, dtype=bool),
        timeouts,
    )


def ours(method: str, target: Arrays, source: Arrays, scores: np.ndarray, steps: int) -> float:
    sampler = Sampler(method, target, source, 256, 0, scores=scores)
    model = IQL(IQLConfig(steps=steps + 50), 11, 3)
    for _ in range(50):
        model.update(sampler.sample())
    start = time.perf_counter()
    for _ in range(steps):
        model.update(sampler.sample())
    return steps / (time.perf_counter() - start)


def d3rlpy_steps(python: Path, data: Path, steps: int) -> dict:
    out = subprocess.run(
        [str(python), "-c", D3RLPY, str(data), str(steps)],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument(
        "--d3rlpy-python", type=Path, default=Path("bench-work/d3rlpy-venv/bin/python")
    )
    parser.add_argument("--write", type=Path, default=None)
    args = parser.parse_args()
    target, source = hopper_like(100_000, 0), hopper_like(1_000_000, 1)
    mean, std = np.zeros(11), np.ones(11)
    arrays_t, arrays_s = Arrays.of(target, mean, std), Arrays.of(source, mean, std)
    scores = np.random.default_rng(2).random(len(source))
    data = Path("bench-work/iql-data.npz")
    data.parent.mkdir(parents=True, exist_ok=True)
    mixed = [
        np.concatenate([getattr(target, f), getattr(source, f)])
        for f in ("observations", "actions", "rewards", "terminals", "timeouts")
    ]
    np.savez(data, s=mixed[0], a=mixed[1], r=mixed[2], done=mixed[3], timeout=mixed[4])
    runs: dict[str, list[float]] = {"mix": [], "igdf": [], "d3rlpy": []}
    info = {}
    for _ in range(2):
        runs["mix"].append(ours("mix", arrays_t, arrays_s, scores, args.steps))
        runs["igdf"].append(ours("igdf", arrays_t, arrays_s, scores, args.steps))
        info = d3rlpy_steps(args.d3rlpy_python, data, args.steps)
        runs["d3rlpy"].append(info["steps_per_s"])
    med = {k: statistics.median(v) for k, v in runs.items()}
    text = "\n".join(
        [
            SECTION,
            "",
            f"{date.today()}, {platform.machine()}, {os.cpu_count()} cores, torch "
            f"{torch.__version__} with {torch.get_num_threads()} threads (d3rlpy "
            f"{info['version']}: {info['threads']}). Command: `python benchmarks/bench_iql.py`. "
            f"{args.steps} steps per run after a warm-up, batch 256, 2 x 256 MLPs, median of 2.",
            "",
            "| trainer | gradient steps/s | ratio | goal |",
            "|---|---|---|---|",
            f"| d3rlpy IQL (`fit`, no logging) | {med['d3rlpy']:.0f} | 1.00 | |",
            f"| dynshift IQL, `mix` | {med['mix']:.0f} | "
            f"{med['mix'] / med['d3rlpy']:.2f} | >= 1.0 |",
            f"| dynshift IQL, `igdf` (xi = 0.25) | {med['igdf']:.0f} | "
            f"{med['igdf'] / med['d3rlpy']:.2f} | |",
            f"| IGDF sampler overhead over `mix` | "
            f"{100 * (med['mix'] / med['igdf'] - 1):+.1f}% | | "
            "<= +15% |",
            "",
        ]
    )
    print(text)
    if args.write:
        write_section(args.write, text)


if __name__ == "__main__":
    main()
