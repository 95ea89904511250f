"""Speed and memory of `dynshift filter` at Hopper sizes: 1e6 source, 1e5 target transitions.

Prepares (once, cached in --workdir) a 1e5-transition target dataset of Hopper-v5 and a
1e6-transition source dataset of the mass-shifted Hopper, both from a small-noise policy
(actions in [-0.1, 0.1]; episodes of about 75 steps). Then, in a fresh child process per
measurement:

* the whole filter (read both datasets, 7000 updates, score 1e6, select, write): wall time and
  peak RSS (against the child's RSS after imports, and against the raw arrays' size);
* scoring alone, in transitions/s, beside this machine's plain matmul throughput for the same
  layer sizes (the ceiling for two 2 x 256 MLPs), measured in the same process.

* with ``--fits``: every registered scorer's fit with its default settings (and its scoring
  of the 1e6 source rows) in a child process of one torch thread each, rounds in alternating
  order (``--rounds``, 2 by default), beside `igdf`'s (the goal: a new scorer fits within 2x
  of it), with the CPU time other processes took during the measurement (from /proc/stat).
  OTDF's scoring is one batch of its transport problems, extrapolated to the 1e6 rows (it
  holds a batch x target cost matrix in float64).

    python benchmarks/bench_filter.py [--workdir bench-work] [--fits] [--write docs/benchmarks.md]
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

SECTION = "## Filtering speed and memory (bench_filter.py)"
FITS_SECTION = "## Scorer fit times (bench_filter.py --fits)"
TARGET, SOURCE = "bench/hopper/small-noise-v0", "bench/hopper-mass/small-noise-v0"

CHILD = r"""
import json, resource, sys, time
import numpy as np, torch
import dynshift
from dynshift import data as datasets
from dynshift.core.transitions import FIELDS
from dynshift.filtering.filter import FilterConfig, filter_datasets
from dynshift.scoring import make_scorer

def rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

mode = sys.argv[1]
base = rss_mb()
if mode == "filter":
    start = time.perf_counter()
    request = FilterConfig(source=sys.argv[2], target=sys.argv[3], output="bench/curated-v0")
    out = filter_datasets(request, force=True)
    wall = time.perf_counter() - start
    print(json.dumps({"wall": wall, "phases": out.metadata["seconds"],
                      "peak_mb": rss_mb(), "base_mb": base, "kept": out.metadata["kept"],
                      "episodes": out.dataset.total_episodes,
                      "source_episodes": len(out.source.episode_bounds())}))
else:
    source = datasets.read_transitions(datasets.load(sys.argv[2]))
    target = datasets.read_transitions(datasets.load(sys.argv[3]))
    raw = sum(getattr(d, f).nbytes for d in (source, target) for f in FIELDS)
    scorer = make_scorer("igdf", overrides={"updates": "10"})
    scorer.fit(target, source)
    scorer.score(source.take(slice(0, 100000)))
    start = time.perf_counter()
    scorer.score(source)
    score_s = time.perf_counter() - start
    # The same matmuls without the rest: phi (14->256->256->16) and psi (11->256->256->16).
    n, batch = len(source), scorer.config.score_batch
    shapes = [(14, 256), (256, 256), (256, 16), (11, 256), (256, 256), (256, 16)]
    weights = [torch.randn(a, b) for a, b in shapes]
    inputs = {a: torch.randn(batch, a) for a, _ in shapes}
    with torch.inference_mode():
        for w in weights:
            inputs[w.shape[0]] @ w
        start = time.perf_counter()
        for _ in range(n // batch):
            for w in weights:
                inputs[w.shape[0]] @ w
        matmul_s = (time.perf_counter() - start) * n / (batch * (n // batch))
    flops = 2 * sum(a * b for a, b in shapes)
    print(json.dumps({"score_per_s": n / score_s, "matmul_per_s": n / matmul_s,
                      "gflops": flops * n / matmul_s / 1e9, "raw_mb": raw / 2**20,
                      "threads": torch.get_num_threads()}))
"""


FIT_CHILD = r"""
import json, sys, time
import torch
torch.set_num_threads(1)
from dynshift import data as datasets
from dynshift.leaderboard.judge import with_spelled_settings
from dynshift.scoring import make_scorer

name = sys.argv[1]
source = datasets.read_transitions(datasets.load(sys.argv[2]))
target = datasets.read_transitions(datasets.load(sys.argv[3]))
base, settings = with_spelled_settings(name) or (name, {})
scorer = make_scorer(base, overrides=settings)
start = time.perf_counter()
scorer.fit(target, source)
fit = time.perf_counter() - start
rows = source
if name == "otdf":  # one transport problem's rows, extrapolated
    rows = source.take(slice(0, round(scorer.config.batch_fraction * len(target))))
start = time.perf_counter()
scorer.score(rows)
score = (time.perf_counter() - start) * len(source) / len(rows)
print(json.dumps({"fit": fit, "score": score}))
"""


def busy_jiffies() -> tuple[int, int]:
    """(busy, total) CPU jiffies of the whole machine, from /proc/stat."""
    fields = [int(x) for x in Path("/proc/stat").read_text().split("\n")[0].split()[1:]]
    idle = fields[3] + fields[4]
    return sum(fields) - idle, sum(fields)


def fit_times(workdir: Path, rounds: int = 2, only: tuple[str, ...] = ()) -> list[dict]:
    """Every trained scorer's (or `only` and `igdf`'s) fit and score seconds, the median over
    rounds, alternating the order."""
    from dynshift.scoring import SCORERS

    names = [n for n in SCORERS if SCORERS.get(n).trains and (not only or n in {*only, "igdf"})]
    names += [n for n in only if n not in SCORERS]  # NAME:key=value, as on the leaderboard
    env = {**os.environ, "MINARI_DATASETS_PATH": str(workdir / "minari"), "OMP_NUM_THREADS": "1"}
    times: dict[str, list[dict]] = {n: [] for n in names}
    busy0, total0 = busy_jiffies()
    for r in range(rounds):
        for name in names if r % 2 == 0 else names[::-1]:
            out = subprocess.run(
                [sys.executable, "-c", FIT_CHILD, name, SOURCE, TARGET],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            times[name].append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(name, times[name][-1], file=sys.stderr, flush=True)
    busy1, total1 = busy_jiffies()
    cores = os.cpu_count() or 1
    load = (busy1 - busy0) / (total1 - total0) * cores  # cores kept busy on average
    rows = []
    for name in names:
        fit = statistics.median(t["fit"] for t in times[name])
        score = statistics.median(t["score"] for t in times[name])
        rows.append({"scorer": name, "fit": fit, "score": score, "cores_busy": load})
    return rows


def render_fits(rows: list[dict], rounds: int) -> str:
    from dynshift.core.provenance import machine

    igdf = next(r["fit"] for r in rows if r["scorer"] == "igdf")
    lines = [
        FITS_SECTION,
        "",
        f"{date.today()}, {machine()['cpu']} ({platform.machine()}), {os.cpu_count()} cores, "
        "one torch thread per scorer. Command: `python benchmarks/bench_filter.py --fits` "
        "(`--scorer NAME` for some only). The data above (1e5 target, 1e6 source rows), "
        f"default settings, median of {rounds} round(s) in alternating order; on average "
        f"{rows[0]['cores_busy']:.2f} cores were busy during the measurement (this benchmark "
        "itself keeps one busy).",
        "",
        "| scorer | fit (s) | fit / igdf's | scoring 1e6 rows (s) | goal |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| `{r['scorer']}` | {r['fit']:.1f} | {r['fit'] / igdf:.2f} | {r['score']:.1f} | "
            "fit <= 2x igdf's |"
        )
    return "\n".join(lines) + "\n"


def small_noise(seed: int):
    """Actions in [-0.1, 0.1]: a fixed, cheap behaviour policy (episodes of about 75 steps)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    return lambda _obs: rng.uniform(-0.1, 0.1, 3).astype(np.float32)


def prepare(workdir: Path) -> None:
    import gymnasium

    import dynshift
    from dynshift import data as datasets
    from dynshift.data.rollouts import rollout

    os.environ["MINARI_DATASETS_PATH"] = str(workdir / "minari")
    for env_name, dataset_id, n, seed in (
        ("hopper", TARGET, 100_000, 0),
        ("hopper-mass", SOURCE, 1_000_000, 1),
    ):
        if datasets.dataset_exists(dataset_id):
            continue
        env = dynshift.make_env(env_name)
        data = rollout(env, small_noise(seed), n, seed)
        info = datasets.DatasetInfo(
            env.spec,
            gymnasium.make("Hopper-v5").spec,
            0.0,
            1.0,
            "benchmark data",
            {},
            algorithm_name="small-noise",
        )
        datasets.write_dataset(dataset_id, data, info)


def child(mode: str, workdir: Path) -> dict:
    env = {**os.environ, "MINARI_DATASETS_PATH": str(workdir / "minari")}
    out = subprocess.run(
        [sys.executable, "-c", CHILD, mode, SOURCE, TARGET],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def render(f: dict, s: dict) -> str:
    return "\n".join(
        [
            SECTION,
            "",
            f"{date.today()}, {platform.machine()}, {os.cpu_count()} cores, Python "
            f"{platform.python_version()}. Command: `python benchmarks/bench_filter.py`. Source: "
            f"1e6 transitions of hopper-mass in {f['source_episodes']} episodes, target: 1e5 of "
            "Hopper-v5, both from a small-noise policy.",
            "",
            "| measurement | value | goal |",
            "|---|---|---|",
            f"| whole `dynshift filter` (read, 7000 updates, score, select, write) | "
            f"{f['wall']:.1f} s: "
            + ", ".join(f"{k} {v:.1f} s" for k, v in f["phases"].items())
            + " | <= 90 s |",
            f"| scoring phi(s,a)^T psi(s') | {s['score_per_s'] / 1e6:.2f}M transitions/s "
            f"({s['threads']} threads) | >= 0.3M/s |",
            f"| same layer sizes as plain matmuls, same batch | {s['matmul_per_s'] / 1e6:.2f}M/s "
            f"({s['gflops']:.0f} GFLOP/s): scoring runs at "
            f"{s['score_per_s'] / s['matmul_per_s']:.0%} of it | |",
            f"| peak RSS of the filter process | {f['peak_mb']:.0f} MB; "
            f"{f['base_mb']:.0f} MB after imports, so "
            f"{f['peak_mb'] - f['base_mb']:.0f} MB for the work = "
            f"{(f['peak_mb'] - f['base_mb']) / s['raw_mb']:.2f}x the {s['raw_mb']:.0f} MB of raw "
            "arrays | <= 3x |",
            f"| curated output | {f['kept']} transitions in {f['episodes']} episodes | |",
            "",
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--workdir", type=Path, default=Path("bench-work"))
    parser.add_argument("--write", type=Path, default=None)
    parser.add_argument("--fits", action="store_true", help="Every scorer's fit time instead.")
    parser.add_argument("--rounds", type=int, default=2, help="Rounds of --fits (median).")
    parser.add_argument(
        "--scorer",
        action="append",
        default=[],
        help="With --fits: only these (and igdf); NAME:key=value sets a setting.",
    )
    args = parser.parse_args()
    from dynshift import DynshiftError
    from dynshift.leaderboard.judge import with_spelled_settings
    from dynshift.scoring import SCORERS

    try:
        unknown = [n for n in args.scorer if n not in SCORERS and not with_spelled_settings(n)]
    except DynshiftError as exc:
        parser.error(str(exc))
    if unknown:
        parser.error(f"unknown scorer(s) {', '.join(unknown)}; valid: {', '.join(SCORERS)}")
    start = time.perf_counter()
    prepare(args.workdir)
    print(f"data ready in {time.perf_counter() - start:.0f} s", file=sys.stderr)
    if args.fits:
        text = render_fits(fit_times(args.workdir, args.rounds, tuple(args.scorer)), args.rounds)
        print(text)
        if args.write:
            write_section(args.write, text)
        return
    text = render(child("filter", args.workdir), child("score", args.workdir))
    print(text)
    if args.write:
        write_section(args.write, text)


if __name__ == "__main__":
    main()
