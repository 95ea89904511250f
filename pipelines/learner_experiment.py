"""The collapse experiment's dynshift runs: IQL (and bc) on one dataset, in units that land.

Every run of one call is one stack (a learner setting, several methods and seeds) trained on
the same rows to ``--budget`` steps of a ``--horizon``-step schedule (the grid's: 3e5, stopped
at 1.5e5), evaluated every ``--eval-every`` steps. What lands in
``RESULTS/VARIANT/METHOD-sSEED/`` is the run's record (run.json: config, the data's content
hash, the reward factor, versions) and its metrics.csv; the checkpoints stay in ``--work``,
so the same call again resumes a killed stack, and a later ``--budget`` continues it.

    python pipelines/learner_experiment.py --dataset dynshift-grid/hopper-target/n1000000-s0-v0 \
        --variant original --methods target-only,bc --seeds 0,1 --work /work/learner-work
    python pipelines/learner_experiment.py ... --variant as-before \
        --iql reward_scaling=none --iql log_std_min=-20

The d3rlpy runs of the same experiment: pipelines/learner_d3rlpy.py; the report:
pipelines/learner_report.py.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

from dynshift.core.overrides import key_values, with_settings
from dynshift.offline.iql import IQLConfig
from dynshift.offline.runner import partial_folder, train_runs
from dynshift.offline.train import TrainConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--variant", required=True, help="the learner setting's folder name")
    parser.add_argument("--methods", default="target-only,bc")
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--iql", action="append", default=[], help="IQL setting key=value")
    parser.add_argument("--budget", type=int, default=150_000)
    parser.add_argument("--horizon", type=int, default=300_000)
    parser.add_argument("--eval-every", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--results", type=Path, default=Path("docs/results/learner"))
    args = parser.parse_args()

    settings = key_values(args.iql, "--iql")
    configs, names = [], []
    for method in args.methods.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            iql = with_settings(IQLConfig(steps=args.horizon, seed=seed), settings, "IQL")
            configs.append(
                TrainConfig(
                    target=args.dataset,
                    method=method,
                    eval_every=args.eval_every,
                    eval_episodes=args.eval_episodes,
                    iql=iql,
                )
            )
            names.append(f"{method}-s{seed}")
    outs = [args.work / args.variant / name for name in names]
    began = time.perf_counter()

    def progress(step: int, total: int, score: float | None) -> None:
        if step % 5000 == 0:
            rate = step / (time.perf_counter() - began)
            print(f"step {step}/{total} ({rate:.1f} steps/s since start), last {score}", flush=True)

    records = train_runs(configs, outs, until=min(args.budget, args.horizon), progress=progress)
    for name, out, record in zip(names, outs, records, strict=True):
        landed = args.results / args.variant / name
        landed.mkdir(parents=True, exist_ok=True)
        built = out if out.exists() else partial_folder(out)
        shutil.copyfile(built / "metrics.csv", landed / "metrics.csv")
        record["variant"] = {"name": args.variant, "iql_settings": settings}
        (landed / "run.json").write_text(json.dumps(record, indent=2, default=str) + "\n")
        print(f"landed {landed}: final {record['final_normalised_score']:.1f}")


if __name__ == "__main__":
    main()
