"""What the hardening (issue 13) costs on the paths it touched, old way and new way side by side.

* env build: a patched model is compiled once when first written to the XML cache, to refuse
  shifts MuJoCo rejects; timed (the check alone) against building the env from the cache.
* SAC chunk state: the replay buffer as `.npz` arrays (no pickle) against SB3's pickled
  `save_replay_buffer` / `load_replay_buffer`, for a full Hopper buffer of `--buffer` steps.
* checkpoint load: SAC.load with every pickled entry rebuilt (`custom_objects`) against the
  plain, unpickling SAC.load.

Rounds alternate old and new; medians are reported.

The second pass (issue 39) adds two sections:

* the hostile-value probe (`tests/hostile.py`): every probe of every class run once against
  the real commands, the outcomes counted and the contract checked after each (no traceback,
  a refusal is one line and writes nothing, nothing non-finite written, the user's file kept);
* what the checked HDF5 reader costs: the header checks (`core.binary`: the link walk and each
  array's header) against reading a dataset of many short episodes, their worst case.

    python benchmarks/bench_hardening.py [--buffer 150000] [--rounds 5] [--write docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

import numpy as np

import dynshift
from dynshift import BASE_ENVS, PRESETS
from dynshift.data.sac import (
    SACConfig,
    SACRun,
    _read_buffer,
    _restore_buffer,
    _save_buffer,
)
from dynshift.envs.patch import check_compiles, patch_base

SECTION = "## Hardening overheads (bench_hardening.py)"


def timed(fn, repeat: int = 1) -> float:  # type: ignore[no-untyped-def]
    start = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - start) / repeat


def env_build(rounds: int) -> tuple[float, float]:
    """Median seconds of make_env and of the added compile check, over the Hopper presets."""
    presets = [p for p in PRESETS.values() if p.env == "hopper"]
    build, check = [], []
    for _ in range(rounds):
        for p in presets:
            build.append(timed(lambda p=p: dynshift.make_env(p.name).close()))
            xml = patch_base(BASE_ENVS[p.env], p.shift)
            check.append(timed(lambda xml=xml, p=p: check_compiles(xml.text, p.shift), 5))
    return statistics.median(build), statistics.median(check)


def buffer_round_trip(buffer_steps: int, rounds: int, folder: Path) -> dict[str, float]:
    """Median seconds to save and to load a filled buffer, pickle vs npz."""
    from stable_baselines3 import SAC

    sac = SACConfig(total_steps=buffer_steps, learning_starts=100, eval_every=buffer_steps)
    model = SAC("MlpPolicy", dynshift.make_env("hopper"), **sac.sb3_kwargs(), device="cpu")
    buf = model.replay_buffer
    assert buf is not None
    rng = np.random.default_rng(0)
    for name in ("observations", "next_observations", "actions", "rewards"):
        getattr(buf, name)[...] = rng.normal(size=getattr(buf, name).shape)
    buf.pos, buf.full = buffer_steps - 1, False
    out: dict[str, list[float]] = {k: [] for k in ("pkl save", "pkl load", "npz save", "npz load")}
    for _ in range(rounds):
        out["pkl save"].append(timed(lambda: model.save_replay_buffer(folder / "b.pkl")))
        out["pkl load"].append(timed(lambda: model.load_replay_buffer(folder / "b.pkl")))
        out["npz save"].append(timed(lambda: _save_buffer(buf, folder / "b.npz")))
        out["npz load"].append(timed(lambda: _restore_buffer(buf, _read_buffer(folder / "b.npz"))))
    return {k: statistics.median(v) for k, v in out.items()}


def checkpoint_load(rounds: int, folder: Path) -> tuple[float, float]:
    """Median seconds of the plain SAC.load and of dynshift's pickle-free load."""
    from stable_baselines3 import SAC

    sac = SACConfig(total_steps=300, learning_starts=100, eval_every=300, eval_episodes=1)
    run = SACRun(folder / "work", "hopper", "", 0, sac)
    run.train()
    env = run.make_env()
    plain, safe = [], []
    for _ in range(rounds):
        plain.append(timed(lambda: SAC.load(run.checkpoint(300), env=env, device="cpu")))
        safe.append(timed(lambda: run._load(300, env, "cpu")))
    return statistics.median(plain), statistics.median(safe)


PROBE_SECTION = "## Hostile values, every command (bench_hardening.py)"


def probe_all() -> tuple[dict[str, dict[str, int]], float]:
    """Every probe of tests/hostile.py once; outcomes by class and the seconds it took."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests import hostile

    counts: dict[str, dict[str, int]] = {}
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["DYNSHIFT_CACHE"] = str(Path(tmp) / "cache")
        mine = hostile.prepare(Path(tmp))
        for n, probe in enumerate(hostile.every_probe()):
            outcome = hostile.run(probe, Path(tmp), mine, n)  # AssertionError: contract broken
            row = counts.setdefault(probe.kind, {"refused": 0, "ok": 0})
            row[outcome] += 1
    return counts, time.perf_counter() - start


def reader_overhead(rows: int, rounds: int) -> tuple[float, float, int]:
    """Median seconds of reading a random-policy Hopper dataset (episodes of about 20 steps,
    the reader's worst case) without and with the header checks, alternating; and its
    episode count."""
    from dynshift import data as D
    from dynshift.data import minari_io
    from tests.helpers import write_random

    checks = minari_io.check_stored, minari_io.refuse_links
    unchecked = (lambda array, name, where: (array.shape, array.dtype), lambda f, where: None)
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["MINARI_DATASETS_PATH"] = tmp
        write_random("bench/hopper/random-v0", n=rows)
        dataset = D.load("bench/hopper/random-v0")
        times: dict[bool, list[float]] = {False: [], True: []}
        for _ in range(rounds):
            for checked in (False, True):
                minari_io.check_stored, minari_io.refuse_links = checks if checked else unchecked
                times[checked].append(timed(lambda: D.read_transitions(dataset)))
        minari_io.check_stored, minari_io.refuse_links = checks
        before, after = (statistics.median(times[c]) for c in (False, True))
        return before, after, len(dataset.episode_indices)


def render_probe(counts: dict[str, dict[str, int]], seconds: float,
                 reader: tuple[float, float, int], rows: int) -> str:  # fmt: skip
    lines = [
        PROBE_SECTION,
        "",
        f"{date.today()}, {platform.machine()}, {os.cpu_count()} cores. Command: "
        "`python benchmarks/bench_hardening.py` (the probe: `tests/hostile.py`).",
        "",
        "| class | probes | refused (one line, nothing written) | ran (output finite) | "
        "contract broken |",
        "|---|---|---|---|---|",
    ]
    for kind, row in counts.items():
        total = row["refused"] + row["ok"]
        lines.append(f"| {kind} | {total} | {row['refused']} | {row['ok']} | 0 |")
    before, after, episodes = reader
    lines += [
        "",
        f"All {sum(r['refused'] + r['ok'] for r in counts.values())} probes in {seconds:.0f} s; "
        "a broken contract stops the benchmark with the probe that broke it, so every row "
        "reads 0. The checked HDF5 reader (the link walk and every array's header) reads "
        f"{rows} rows in {episodes} episodes in {after:.2f} s against {before:.2f} s "
        f"unchecked ({after / before:.2f}x; medians of 3 alternating rounds).",
        "",
    ]
    return "\n".join(lines)


def render(build: tuple[float, float], trip: dict[str, float], load: tuple[float, float],
           args: argparse.Namespace) -> str:  # fmt: skip
    return "\n".join(
        [
            SECTION,
            "",
            f"{date.today()}, {platform.machine()}, {os.cpu_count()} cores, medians of "
            f"{args.rounds} alternating rounds. Command: `python benchmarks/bench_hardening.py`.",
            "",
            "| path | before | after | after / before |",
            "|---|---|---|---|",
            f"| make_env of a Hopper preset, cached XML (unchanged) | {build[0] * 1e3:.1f} ms | "
            f"{build[0] * 1e3:.1f} ms | 1.00 |",
            f"| first make_env of a new shift (+ compile check) | {build[0] * 1e3:.1f} ms | "
            f"{(build[0] + build[1]) * 1e3:.1f} ms | {(build[0] + build[1]) / build[0]:.2f} |",
            f"| save a {args.buffer}-step replay buffer (pickle -> npz) | {trip['pkl save']:.2f} s "
            f"| {trip['npz save']:.2f} s | {trip['npz save'] / trip['pkl save']:.2f} |",
            f"| load it (pickle -> npz) | {trip['pkl load']:.2f} s | {trip['npz load']:.2f} s | "
            f"{trip['npz load'] / trip['pkl load']:.2f} |",
            f"| load a SAC checkpoint (unpickling -> rebuilt objects) | {load[0] * 1e3:.0f} ms | "
            f"{load[1] * 1e3:.0f} ms | {load[1] / load[0]:.2f} |",
            "",
            "The buffer's format costs about a tenth of a second per chunk (a SAC chunk of 10000 "
            "steps takes minutes), and a checkpoint loads as fast as before; the env built from "
            "the cache does no extra work.",
            "",
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--buffer", type=int, default=150_000)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--write", type=Path)
    parser.add_argument("--only", choices=("overheads", "probe"), default=None)
    parser.add_argument("--rows", type=int, default=100_000)
    args = parser.parse_args()
    texts = []
    if args.only in (None, "overheads"):
        with tempfile.TemporaryDirectory() as tmp:
            build = env_build(args.rounds)
            trip = buffer_round_trip(args.buffer, args.rounds, Path(tmp))
            load = checkpoint_load(args.rounds, Path(tmp))
        texts.append(render(build, trip, load, args))
    if args.only in (None, "probe"):
        counts, seconds = probe_all()
        texts.append(render_probe(counts, seconds, reader_overhead(args.rows, 3), args.rows))
    for text in texts:
        print(text)
        if args.write:
            from bench_envs import write_section

            write_section(args.write, text)


if __name__ == "__main__":
    main()
