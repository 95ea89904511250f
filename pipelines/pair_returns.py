"""The shipped pairs measured as a user's data sees them: `collect --policy-file` rollouts.

An expert unit confirms its candidates on fresh deterministic episodes, but the data every
user records with a shipped policy samples its actions (`collect`, as D4RL recorded its
datasets), and on HalfCheetah sampling costs the expert about 7% of its return. The experts
issue's bar (70 on D4RL's scale, a medium at a quarter to a half of its expert) is on these
rollouts, so this script records them: for each shipped policy, `collect --policy-file` with
`--size` transitions and `--seed` into a temporary Minari folder, then `info`'s return
statistics (whole episodes only) and D4RL score. The output names each policy by its sha256,
and tests/test_policy_files.py holds the shipped files to it.

    python pipelines/pair_returns.py --out docs/results/experts/collect-returns.json
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from dynshift.core.files import atomic_write_text
from dynshift.core.provenance import machine, source_revision
from dynshift.data.collect import CollectConfig, collect
from dynshift.data.minari_io import summary, versions
from dynshift.data.policy_file import read_policy, shipped_policies


def measure(name: str, size: int, seed: int, workdir: Path) -> dict[str, Any]:
    """One shipped policy's `collect --policy-file` rollouts, as `dynshift info` reports them."""
    policy = read_policy(name)
    env, quality = policy.record["env"], policy.record["quality"]
    dataset_id = f"dynshift-pairs/{name}-v0"
    started = time.perf_counter()
    config = CollectConfig(env=env, quality=quality, policy_file=name, size=size, seed=seed)
    collect(config, dataset_id, workdir)
    result = summary(dataset_id)
    return {
        "policy": name,
        "sha256": policy.sha256,
        "env": env,
        "quality": quality,
        "episodes": result["total_episodes"],
        "return": result["return"],
        "d4rl_score": result["d4rl_score"],
        "seconds": round(time.perf_counter() - started, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--size", type=int, default=50_000, help="transitions per policy")
    parser.add_argument("--seed", type=int, default=11)
    args = parser.parse_args()
    if not args.out.parent.is_dir():  # before a minute of rollouts, not after
        parser.error(f"--out {args.out}: no folder {args.out.parent}")
    if args.size < 2:
        parser.error(f"--size must be >= 2, got {args.size}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["MINARI_DATASETS_PATH"] = tmp
        for name in shipped_policies():
            row = measure(name, args.size, args.seed, Path(tmp) / "work")
            rows.append(row)
            print(f"{name}: return {row['return']['mean']:.1f} over {row['episodes']} episodes, "
                  f"D4RL {row['d4rl_score']['mean']:.1f} ({row['seconds']} s)")  # fmt: skip
    record = {
        "command": f"dynshift collect --policy-file NAME --size {args.size} --seed {args.seed}, "
        "then dynshift info",
        "size": args.size,
        "seed": args.seed,
        "policies": rows,
        "source_revision": source_revision(),
        "versions": versions(),
        "machine": machine(),
        "date": time.strftime("%Y-%m-%d"),
    }
    atomic_write_text(args.out, json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
