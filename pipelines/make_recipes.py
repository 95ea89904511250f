"""Writes the shipped grid recipes (the paper's two grids, the gap sweep, the reduced reproduction,
the scorer leaderboard).

The paper's grids are the same few steps repeated over envs, shifts and qualities; writing them
out by hand would be hundreds of lines to keep consistent, so this script generates them and a
test checks the files are what it writes (`python pipelines/make_recipes.py` regenerates).

Paper grid, per env x shift x quality: the stock env's dataset of that quality (shared by the
shifts), its 10% target (D4RL-style: the first 10%; for medium-expert the first and last 5%),
the shifted env's dataset, IQL with target-only / mix / dara / igdf over 5 seeds at 1e6 steps,
and one `compare` table at the end. SAC runs 1e6 steps per env and shift, as in the paper.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import yaml

HERE = Path(__file__).resolve().parent
ENVS = ("halfcheetah", "hopper", "walker2d")
QUALITIES = ("medium", "medium-replay", "medium-expert")
METHODS = ["target-only", "mix", "dara", "igdf"]
SAC_STEPS, SIZE, IQL_STEPS = 1_000_000, 1_000_000, 1_000_000
HEAD_LEVELS = ("0.0625", "0.075", "0.1", "0.125", "0.15")
# `pipeline run FILE --budget smoke`: every step on real, tiny data (the test of the shipped
# recipes); the SAC settings keep three checkpoints, so every quality has its medium and expert
SMOKE_SAC = ["learning_starts=200", "eval_every=200", "eval_episodes=1"]
SMOKE_TRAIN = {"steps": 40, "eval-every": 40, "eval-episodes": 1, "seeds": "0"}
SMOKE = {
    "collect": {"sac-steps": 600, "size": 1000, "sac": SMOKE_SAC},
    "filter": {"set": ["updates=200"]},
    "train": {**SMOKE_TRAIN, "scorer-set": ["updates=200"]},
}


def paper(name: str, shifts: tuple[str, ...], description: str) -> dict[str, Any]:
    steps: list[dict[str, Any]] = []
    runs = []
    for env in ENVS:
        for quality in QUALITIES:
            q = quality.replace("-", "_")
            target = f"{env}_{q}"
            steps.append(_collect(target, env, quality, f"paper/{env}/{quality}-v0"))
            if quality == "medium-expert":  # 5% of each end: the medium and the expert part
                subset = {"fraction": 0.05, "head-tail": True}
            else:
                subset = {"fraction": 0.1}
            steps.append(
                {
                    "id": f"{target}_10pct",
                    "run": "subset",
                    "args": [f"@{target}"],
                    "with": {**subset, "dataset-id": f"paper/{env}/{quality}-10pct-v0"},
                }
            )
            for shift in shifts:
                source = f"{env}_{shift.replace('-', '_')}_{q}"
                preset = f"{env}-{shift}"
                steps.append(_collect(source, preset, quality, f"paper/{preset}/{quality}-v0"))
                steps.append(
                    {
                        "id": f"iql_{source}",
                        "run": "train",
                        "with": {
                            "target": f"@{target}_10pct",
                            "source": f"@{source}",
                            "method": METHODS,
                            "seeds": "0,1,2,3,4",
                            "steps": IQL_STEPS,
                            "eval-every": 10_000,
                            "out": f"runs/{source}",
                        },
                    }
                )
                runs.append(f"@iql_{source}")
    steps.append({"id": "table", "run": "compare", "args": runs, "with": {"baseline": "mix"}})
    return {
        "name": name,
        "description": description,
        "workdir": f"workdir/{name}",
        "budgets": {"smoke": SMOKE},
        "steps": steps,
    }


def _collect(step_id: str, env: str, quality: str, dataset_id: str) -> dict[str, Any]:
    return {
        "id": step_id,
        "run": "collect",
        "with": {
            "env": env,
            "quality": quality,
            "size": SIZE,
            "sac-steps": SAC_STEPS,
            "workdir": "sac",
            "dataset-id": dataset_id,
        },
    }


def gap_sweep() -> dict[str, Any]:
    """Big-head levels: behaviour-matched labelled sources, each filtered (judged by labels)."""
    steps: list[dict[str, Any]] = [
        {
            "id": "target",
            "run": "collect",
            "with": {
                "env": "hopper",
                "quality": "medium",
                "medium-return": 1078,
                "size": 1_000_000,
                "sac-steps": 150_000,
                "workdir": "sac",
                "sac": ["eval_episodes=10"],
                "dataset-id": "sweep/hopper/medium-v0",
            },
        },
        {
            "id": "target_10pct",
            "run": "subset",
            "args": ["@target"],
            "with": {"fraction": 0.1, "dataset-id": "sweep/hopper/medium-10pct-v0"},
        },
    ]
    for level in HEAD_LEVELS:
        tag = level.replace(".", "")
        steps.append(
            {
                "id": f"head_{tag}",
                "run": "collect",
                "with": {
                    "env": "hopper",
                    "shift": f"geom-size:torso_geom={level}",
                    "quality": "medium",
                    "size": 100_000,
                    "behaviour-from": "@target",
                    "label-target": "hopper",
                    "workdir": "sac",
                    "sac-steps": 150_000,
                    "sac": ["eval_episodes=10"],
                    "dataset-id": f"sweep/hopper-head-{tag}/medium-v0",
                },
            }
        )
        for scorer in ("igdf", "igdf-tau", "dara"):
            steps.append(
                {
                    "id": f"filter_{tag}_{scorer.replace('-', '_')}",
                    "run": "filter",
                    "with": {
                        "source": f"@head_{tag}",
                        "target": "@target_10pct",
                        "xi": 0.25,
                        "scorer": scorer,
                        "output": f"sweep/curated/head-{tag}-{scorer}-v0",
                        "report": f"reports/head-{tag}-{scorer}",
                    },
                }
            )
    return {
        "name": "gap-sweep",
        "description": "big-head levels: precision of each scorer against the true gaps",
        "workdir": "workdir/gap-sweep",
        "budgets": {"smoke": SMOKE},
        "steps": steps,
    }


def reduced_reproduction() -> dict[str, Any]:
    """The paper's Hopper mass-shift medium task at a reduced budget (docs/results.md's earlier
    budget): 10% of a stock medium dataset as target, a hopper-mass medium dataset as source,
    IQL with target-only / mix / dara / igdf (the paper's objective) over 3 seeds at 5e4 steps,
    igdf-static on the filter's curated dataset, one table."""
    sac = {"sac-steps": 150_000, "workdir": "sac", "size": 1_000_000}
    iql = {"seeds": "0,1,2", "steps": 50_000, "eval-every": 10_000, "eval-episodes": 10}
    steps = [
        _step("target_full", "collect", env="hopper", quality="medium", **sac,
              **{"dataset-id": "dynshift/hopper/medium-v0"}),
        # the hopper-mass SAC run beside the stock one (a small expert dataset marks it done)
        _step("source_sac", "collect", env="hopper-mass", quality="expert",
              **{**sac, "size": 10_000, "dataset-id": "dynshift/hopper-mass/expert-v0"}),
        # after the stock run: the source's ref_max_score is the stock env's measured expert
        _step("source", "collect", env="hopper-mass", quality="medium", **sac,
              **{"dataset-id": "dynshift/hopper-mass/medium-v0"},
              needs=["target_full", "source_sac"]),
        _step("target", "subset", ["@target_full"], fraction=0.1,
              **{"dataset-id": "dynshift/hopper/medium-10pct-v0"}),
        _step("curated", "filter", source="@source", target="@target", xi=0.25, scorer="igdf",
              output="dynshift/hopper-mass/medium-igdf-v0", report="filter-report",
              **{"save-model": "scorer-igdf"}),
        _step("iql", "train", target="@target", source="@source",
              method=["target-only", "mix", "dara", "igdf"], scorer="igdf", out="runs", **iql),
        _step("iql_static", "train", target="@target", source="@curated",
              method=["igdf-static"], out="runs-static", **iql),
        _step("table", "compare", ["@iql", "@iql_static"], baseline="mix"),
    ]  # fmt: skip
    return {
        "name": "reduced-reproduction",
        "description": "Hopper mass shift, medium: 10% target + source, IQL over 3 seeds",
        "workdir": "workdir/reduced-reproduction",
        # igdf-static trains no scorer: the scorer settings go to the iql step alone
        "budgets": {
            "smoke": {**SMOKE, "train": SMOKE_TRAIN, "iql": {"scorer-set": ["updates=200"]}}
        },
        "steps": steps,
    }


def leaderboard() -> dict[str, Any]:
    """The full scorer leaderboard: a step per env (side by side on Ray), then the merged board."""
    steps: list[dict[str, Any]] = [
        _step(f"board_{env}", "leaderboard", suite="full", env=env, out=f"board/{env}")
        for env in ENVS
    ]
    merged = [f"@board_{env}" for env in ENVS]
    steps.append(_step("board", "leaderboard", suite="full", merge=merged, out="board/all"))
    return {
        "name": "leaderboard",
        "description": "every scorer against the labels: 3 envs x 9 cases x 2 seeds",
        "workdir": "workdir/leaderboard",
        # recorded with the shipped policies: no SAC at any budget
        "budgets": {
            "smoke": {"leaderboard": {"size": 400, "seeds": 1, "scorer": ["random", "oracle"]}}
        },
        "steps": steps,
    }


def _step(
    step_id: str, run: str, args: list[str] | None = None, needs: list[str] | None = None,
    **options: Any
) -> dict[str, Any]:  # fmt: skip
    step: dict[str, Any] = {"id": step_id, "run": run}
    if args:
        step["args"] = args
    step["with"] = options
    if needs:
        step["needs"] = needs
    return step


RECIPES = {
    "paper-kinematic.yaml": lambda: paper(
        "paper-kinematic",
        ("mass", "joint-noise"),
        "the paper's kinematic grid: mass and joint noise, 3 envs x 3 qualities, 5 seeds",
    ),
    "paper-morphology.yaml": lambda: paper(
        "paper-morphology",
        ("broken", "morph"),
        "the paper's morphology grid: broken joints and body shape, 3 envs x 3 qualities",
    ),
    "gap-sweep.yaml": gap_sweep,
    "reduced-reproduction.yaml": reduced_reproduction,
    "leaderboard.yaml": leaderboard,
}


def text(recipe: dict[str, Any]) -> str:
    header = "# Generated by pipelines/make_recipes.py: edit that script, then rerun it.\n"
    return header + yaml.safe_dump(recipe, sort_keys=False, width=100)


def main() -> None:
    for name, build in RECIPES.items():
        (HERE / name).write_text(text(build()))
        print(f"wrote {HERE / name}", file=sys.stderr)


if __name__ == "__main__":
    main()
