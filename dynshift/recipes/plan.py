"""What a recipe would cost: the step count and CPU-hours from step rates measured here.

The rates are this project's measurements on a 2-core x86_64 machine (docs/benchmarks.md,
2026-12-13/14), per CPU core; a step's estimate is its work divided by the rate. SAC is counted
once per run (collect steps that share env, shift, seed and SAC settings share the run), and not
for behaviour-matched or random collection, which train nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

from dynshift.recipes.recipe import Recipe, Step

SAC_STEPS_PER_S = 40.0  # one process, one thread (30-80 on this machine)
ROLLOUT_STEPS_PER_S = 5600.0  # recording Hopper-v5 with a SAC actor (bench_collect.py)
LABEL_COST = 1.2  # labelled / unlabelled recording (bench_collect.py --only labels)
SCORER_UPDATES_PER_S = 260.0  # 7000 IGDF updates in 27 s (docs/results.md)
IQL_RUN_STEPS_PER_S = 83.0  # a 15-run stack: 166 run-steps/s on 2 cores (bench_iql.py)
SMALL_STEP_S = 10.0  # subset, import, make-env, publish, compare: seconds, not hours


@dataclass(frozen=True)
class Estimate:
    """One step's estimated cost."""

    step: Step
    cpu_seconds: float
    note: str


def _int(step: Step, key: str, default: int) -> int:
    value = step.options.get(key, default)
    return int(value) if not isinstance(value, str) or not value.startswith("@") else default


def estimate(recipe: Recipe) -> list[Estimate]:
    """Every step's CPU time, in run order."""
    sac_runs: set[tuple[str, ...]] = set()
    out = []
    for step in recipe.steps:
        o = step.options
        if step.run == "collect":
            replay = str(o.get("quality", "")).endswith("replay")
            size = _int(step, "sac-steps", 1_000_000) if replay else _int(step, "size", 1_000_000)
            seconds = size / ROLLOUT_STEPS_PER_S * (LABEL_COST if o.get("label-target") else 1)
            note = f"{size} transitions"
            trains = o.get("quality") != "random" and not o.get("behaviour-from")
            key = tuple(str(o.get(k, "")) for k in ("env", "shift", "seed", "sac", "sac-steps"))
            if trains and key not in sac_runs:
                sac_runs.add(key)
                sac_steps = _int(step, "sac-steps", 1_000_000)
                seconds += sac_steps / SAC_STEPS_PER_S
                note += f" + SAC {sac_steps} steps"
        elif step.run == "filter":
            sets = o.get("set", [])
            given = [v for v in (sets if isinstance(sets, list) else [sets]) if "updates=" in v]
            updates = int(given[-1].split("=")[1]) if given else 7000
            seconds, note = updates / SCORER_UPDATES_PER_S + 30, f"{updates} scorer updates"
        elif step.run == "train":
            methods = o.get("method", [])
            runs = len(methods if isinstance(methods, list) else [methods])
            seeds = str(o.get("seeds", "")).split(",") if o.get("seeds") else ["0"]
            steps = _int(step, "steps", 0) * runs * len(seeds)
            seconds, note = steps / IQL_RUN_STEPS_PER_S, f"{runs * len(seeds)} runs"
        elif step.run == "label":
            seconds, note = 1_000_000 / ROLLOUT_STEPS_PER_S, "replay of the dataset"
        else:
            seconds, note = SMALL_STEP_S, ""
        out.append(Estimate(step, seconds, note))
    return out
