"""IQL gradient steps/s: dynshift's against d3rlpy's, stacked runs, the IGDF sampler's overhead.

d3rlpy lives in the benchmark's own virtual environment (it is not a dynshift dependency):

    python3 -m venv bench-work/d3rlpy-venv
    bench-work/d3rlpy-venv/bin/pip install torch==2.13.0
    bench-work/d3rlpy-venv/bin/pip install d3rlpy
    python benchmarks/bench_iql.py [--steps 1500] [--write docs/benchmarks.md]

Both train on the same Hopper-shaped data (1e5 target, 1e6 source transitions, saved to an
.npz) with batch 256, 2 x 256 MLPs and the same thread count, alternating, two rounds each;
steps/s counts sampling plus the update, after a short warm-up. The sampler overhead compares
dynshift's `igdf` method (B/(2 xi) source draws, top-xi selection, weights) with `mix`.

Stacks (`StackedIQL`, what `dynshift train` runs, one run being a stack of one): per-run
steps/s of one run, and aggregate steps/s of 6 runs (3 seeds x mix, igdf) in one process,
against the layout of the reduced reproduction before stacks: two single-threaded processes
side by side, each training one run with the reference `IQL`. The matmul ceiling is plain
`torch.mm` over the same layer shapes and batch (about 0.53 GFLOP per IQL step).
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
from dynshift.offline.stacked import StackedIQL

FLOP_PER_STEP = 0.53e9  # forward + backward of IQL's five 2 x 256 MLP passes at batch 256
KEYS = ("s", "a", "r", "s_next", "done", "weight")

SOLO_PROCESS = r"""
import sys, time, torch
sys.path.insert(0, sys.argv[2])
torch.set_num_threads(1)
from bench_iql import hopper_like, solo_steps
print(solo_steps(int(sys.argv[1])))
"""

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


def data_arrays() -> tuple[Arrays, Arrays, np.ndarray]:
    target, source = hopper_like(100_000, 0), hopper_like(1_000_000, 1)
    mean, std = np.zeros(11), np.ones(11)
    scores = np.random.default_rng(2).random(len(source))
    return Arrays.of(target, mean, std), Arrays.of(source, mean, std), scores


def solo_steps(steps: int) -> float:
    """One reference `IQL` run's steps/s (what a process of the old layout trained)."""
    target, source, scores = data_arrays()
    return ours("mix", target, source, scores, steps)


def stacked(members: list[tuple[str, int]], target, source, scores, steps: int) -> float:
    """Steps/s of a stack of (method, seed) runs (each step advances every run)."""
    samplers = [Sampler(m, target, source, 256, seed, scores=scores) for m, seed in members]
    model = StackedIQL([IQLConfig(steps=steps + 50, seed=seed) for _, seed in members], 11, 3)

    def step() -> None:
        batches = [s.sample() for s in samplers]
        model.update({k: torch.stack([b[k] for b in batches]) for k in KEYS})

    for _ in range(50):
        step()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return steps / (time.perf_counter() - start)


def two_processes(steps: int) -> float:
    """Aggregate steps/s of two single-threaded solo processes running side by side."""
    here = str(Path(__file__).parent)
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", SOLO_PROCESS, str(steps), here],
            stdout=subprocess.PIPE,
            text=True,
            env={**os.environ, "OMP_NUM_THREADS": "1"},
        )
        for _ in range(2)
    ]
    return sum(float(p.communicate()[0].strip().splitlines()[-1]) for p in procs)


def matmul_ceiling(repeats: int = 200) -> float:
    """GFLOP/s of plain torch.mm over IQL's layer shapes at batch 256."""
    shapes = [(256, 14, 256), (256, 256, 256), (256, 256, 1), (256, 11, 256), (256, 256, 3)]
    mats = [(torch.randn(b, i), torch.randn(i, o)) for b, i, o in shapes]
    for x, w in mats:
        x @ w
    start = time.perf_counter()
    for _ in range(repeats):
        for x, w in mats:
            x @ w
    flop = repeats * sum(2 * b * i * o for b, i, o in shapes)
    return flop / (time.perf_counter() - start) / 1e9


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
    arrays_t, arrays_s, scores = data_arrays()
    data = Path("bench-work/iql-data.npz")
    data.parent.mkdir(parents=True, exist_ok=True)
    mixed = [
        np.concatenate([getattr(target, f), getattr(source, f)])
        for f in ("observations", "actions", "rewards", "terminals", "timeouts")
    ]
    np.savez(data, s=mixed[0], a=mixed[1], r=mixed[2], done=mixed[3], timeout=mixed[4])
    six = [(m, seed) for seed in (0, 1, 2) for m in ("mix", "igdf")]
    runs: dict[str, list[float]] = {
        k: [] for k in ("mix", "igdf", "d3rlpy", "stack1", "stack6", "two_procs")
    }
    info = {}
    for _ in range(2):
        runs["mix"].append(ours("mix", arrays_t, arrays_s, scores, args.steps))
        runs["igdf"].append(ours("igdf", arrays_t, arrays_s, scores, args.steps))
        runs["stack1"].append(stacked([("mix", 0)], arrays_t, arrays_s, scores, args.steps))
        runs["stack6"].append(6 * stacked(six, arrays_t, arrays_s, scores, args.steps // 3))
        runs["two_procs"].append(two_processes(args.steps))
        info = d3rlpy_steps(args.d3rlpy_python, data, args.steps)
        runs["d3rlpy"].append(info["steps_per_s"])
    med = {k: statistics.median(v) for k, v in runs.items()}
    ceiling = matmul_ceiling()

    def share(steps_per_s: float) -> str:
        return f"{100 * steps_per_s * FLOP_PER_STEP / 1e9 / ceiling:.0f}%"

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
            f"| dynshift `train`, one run (a stack of 1, `mix`) | {med['stack1']:.0f} | "
            f"{med['stack1'] / med['d3rlpy']:.2f} | >= 2.0 |",
            "",
            "| layout (2 cores) | aggregate gradient steps/s | ratio | share of the matmul "
            "ceiling | goal |",
            "|---|---|---|---|---|",
            f"| before stacks: 2 single-threaded processes x 1 run | {med['two_procs']:.0f} | "
            f"1.00 | {share(med['two_procs'])} | |",
            f"| a stack of 6 runs (3 seeds x mix, igdf), one process, 2 threads | "
            f"{med['stack6']:.0f} | {med['stack6'] / med['two_procs']:.2f} | "
            f"{share(med['stack6'])} | >= 2.0 |",
            "",
            f"Matmul ceiling: {ceiling:.0f} GFLOP/s (plain `torch.mm` over the layer shapes at "
            f"batch 256, {torch.get_num_threads()} threads); an IQL step is about "
            f"{FLOP_PER_STEP / 1e9:.2f} GFLOP.",
            "",
        ]
    )
    print(text)
    if args.write:
        write_section(args.write, text)


if __name__ == "__main__":
    main()
