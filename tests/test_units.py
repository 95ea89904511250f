"""`dynshift unit`: one seed of the grid drawn, trained, landed, and continued to the next budget.

Real data from the shipped Hopper policy, real scorers and stacked IQL, at a tiny size.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import shutil
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner, Result

from dynshift.cli import main
from dynshift.core.errors import DynshiftError
from dynshift.data.policy_file import resolve_policy
from dynshift.offline.compare import run_score
from dynshift.offline.runner import CHECKPOINT
from dynshift.offline.units import (
    FULL_BC,
    FULL_RUN,
    RUN_NAMES,
    UnitConfig,
    budgets,
    configs,
    draw_data,
    landed_units,
)

ROOT = Path(__file__).resolve().parents[1]
CRITICS = ("q_loss", "v_loss")  # metrics.csv's critic losses
TINY = [
    "--size",
    "600",
    "--horizon",
    "40",
    "--eval-every",
    "5",
    "--eval-episodes",
    "1",
    "--scorer-set",
    "updates=10",
    "--iql-set",
    "batch=32",
    "--iql-set",
    "hidden=32,32",
    "--log-every",
    "0",
    "--iql-set",
    "reward_scaling=none",
]  # fmt: skip  (60 target rows are one episode: no spread of returns to scale rewards by)


def _unit(tmp_path: Path, *args: str, work: str = "work", results: str = "results") -> Result:
    where = ["--work", str(tmp_path / work), "--results", str(tmp_path / results)]
    return CliRunner().invoke(main, ["unit", *TINY, *where, *args])


def _pipeline(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "pipelines" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _grid_report():
    return _pipeline("grid_report")


def test_a_unit_lands_and_the_next_budget_continues_it(minari_root: Path, tmp_path: Path) -> None:
    first = _unit(tmp_path, "--seed", "0", "--budget", "20")
    assert first.exit_code == 0, first.output
    landed = tmp_path / "results" / "s0" / "b20"
    assert sorted(p.name for p in landed.iterdir()) == sorted(
        [*RUN_NAMES, FULL_RUN, FULL_BC, "unit.json"]
    )
    unit = json.loads((landed / "unit.json").read_text())
    assert sorted(unit["parts"]) == ["full", "stack"] and "part" not in unit["config"]
    stack, full = unit["parts"]["stack"], unit["parts"]["full"]
    assert stack["data"]["source"]["id"].startswith("dynshift-grid/hopper-mass")
    assert len(stack["data"]["target"]["content_sha256"]) == 64
    assert full["data"] == {"target_full": stack["data"]["target_full"]}
    assert stack["policy"]["policy_file"] == "hopper-medium.safetensors"
    record = json.loads((landed / "igdf" / "run.json").read_text())
    assert record["stopped_at"] == 20 and record["config"]["iql"]["steps"] == 40
    assert record["config"]["scorer"] == "igdf"
    assert "seed 0 at 20 steps" in first.output
    again = _unit(tmp_path, "--seed", "0", "--budget", "20")  # landed: nothing to do
    assert again.exit_code == 0 and "landed already" in again.output

    # the next budget from the checkpoints, and the same budget uninterrupted: one run each
    assert _unit(tmp_path, "--seed", "0", "--budget", "40").exit_code == 0
    straight = _unit(tmp_path, "--seed", "0", "--budget", "40", work="w2", results="r2")
    assert straight.exit_code == 0, straight.output
    continued = json.loads((tmp_path / "results" / "s0" / "b40" / "unit.json").read_text())
    for part in ("stack", "full"):
        assert set(continued["parts"][part]["resumed_from_step"].values()) == {20}
        assert continued["parts"][part]["data"] == unit["parts"][part]["data"]
    for name in (*RUN_NAMES, FULL_RUN, FULL_BC):
        whole = (tmp_path / "results" / "s0" / "b40" / name / "metrics.csv").read_text()
        assert whole.startswith((landed / name / "metrics.csv").read_text())
        assert whole == (tmp_path / "r2" / "s0" / "b40" / name / "metrics.csv").read_text()
    # what each run drew from the labelled source, with the scorers the runs trained
    unit = tmp_path / "results" / "s0" / "b40"
    judge = argparse.Namespace(work=tmp_path / "work", draws=100, scorer=["random"], force=False)
    labels = _pipeline("grid_labels").measure(unit, judge)
    drawn = labels["runs"]
    assert sorted(drawn) == sorted(n for n in RUN_NAMES if n not in ("target-only", "bc"))
    assert drawn["igdf"]["scorer_from"] == "saved" and drawn["balanced"]["scorer_from"] == ""
    assert drawn["oracle"]["precision"] > 0.8 > 0.4 > drawn["balanced"]["precision"]
    assert 0 <= labels["labels"]["terminal_rank"] <= 1 and "terminal_rank" not in drawn["mix"]
    assert drawn["igdf"]["filter_precision"] > 0 and labels["scorers"]["random"]["seconds"] >= 0
    (unit / "labels.json").write_text(json.dumps(labels))
    assert _pipeline("grid_labels").measure(unit, judge) is None  # nothing new to measure
    text = _grid_report().units_report(tmp_path / "results", 40, tmp_path / "report")
    assert "| igdf-model-domain >= balanced |" in text and "(1 seed)" in text
    assert "Spearman(precision, last-3 score) over the 6 runs" in text
    assert "| one seed: none | one seed: none |" in text  # no interval over a single seed
    assert landed_units(tmp_path / "results", 40) == [tmp_path / "results" / "s0" / "b40"]
    page = tmp_path / "page.md"
    start, end = (m.format(tmp_path / "results") for m in _grid_report().BLOCK)
    page.write_text(f"# Results\n{start}\nthe stale block\n{end}\nafter\n")
    _grid_report().update_page(page, tmp_path / "results")
    text = page.read_text()
    assert "the stale block" not in text and text.endswith(f"{end}\nafter\n")
    assert text.index("At 40 IQL steps (seed 0)") < text.index("At 20 IQL steps (seed 0)")
    # the page's scores are D4RL's, since a unit's measured expert may sit below its medium
    d4rl = run_score(tmp_path / "results" / "s0" / "b40" / "target-only", 3, "d4rl")
    assert f"| target-only | {d4rl:.1f} +- 0.0 |" in text and "D4RL's expert = 100" in text

    # another seed recorded by another policy is not averaged in
    other = tmp_path / "results" / "s1" / "b40"
    shutil.copytree(tmp_path / "results" / "s0" / "b40", other)
    record = json.loads((other / "unit.json").read_text())
    record["config"]["seed"] = 1
    for part in record["parts"].values():
        part["policy"]["policy_sha256"] = "f" * 64
    (other / "unit.json").write_text(json.dumps(record))
    with pytest.raises(SystemExit, match=r"recorded by different policies: .*ffffffffffff"):
        _grid_report().units_report(tmp_path / "results", 40, tmp_path / "report2")


def test_a_unit_lands_in_two_parts_and_is_reported_once_both_have(
    minari_root: Path, tmp_path: Path
) -> None:
    report = _grid_report()
    full = _unit(tmp_path, "--seed", "1", "--budget", "20", "--part", "full")
    assert full.exit_code == 0, full.output
    landed = tmp_path / "results" / "s1" / "b20"
    assert sorted(p.name for p in landed.iterdir()) == sorted([FULL_BC, FULL_RUN, "unit.json"])
    assert landed_units(tmp_path / "results", 20) == [] and budgets(tmp_path / "results") == []
    summary = report.summary(tmp_path / "results")
    assert "No grid unit has landed whole yet" in summary
    assert "seed 1 at 20 steps: the full part landed" in summary and "PART=stack" in summary
    other = _unit(tmp_path, "--seed", "1", "--budget", "20", "--part", "stack", "--size", "700")
    assert other.exit_code == 2 and "other settings (size)" in other.output, other.output
    # the policy is the same policy by its bytes, not by its name: a pinned copy goes on
    expert = _unit(tmp_path, "--seed", "1", "--budget", "20", "--policy-file", "hopper-expert")
    assert expert.exit_code == 2 and "other settings (policy_file)" in expert.output
    pinned = tmp_path / "pinned.safetensors"
    shutil.copy(resolve_policy("hopper-medium"), pinned)

    stack = _unit(
        tmp_path, "--seed", "1", "--budget", "20", "--log-every", "1", "--policy-file", str(pinned)
    )  # only the stack left
    assert stack.exit_code == 0, stack.output
    assert "the full part of seed 1 at 20 steps has landed already" in stack.output
    assert "training the full part" not in stack.output
    assert sorted(p.name for p in landed.iterdir()) == sorted(
        [*RUN_NAMES, FULL_RUN, FULL_BC, "unit.json"]
    )
    assert landed_units(tmp_path / "results", 20) == [landed]
    summary = report.summary(tmp_path / "results")
    assert "At 20 IQL steps (seed 1)" in summary and "Landed in part" not in summary
    again = _unit(tmp_path, "--seed", "1", "--budget", "20", "--part", "stack")
    assert again.exit_code == 0 and "has landed already" in again.output

    # a candidate scorer on the stack's data, by the same IQL: beside the unit, not in it
    scorers = ["--part", "scorers", "--candidate", "model-domain-gap"]
    candidate = _unit(tmp_path, "--seed", "1", "--budget", "20", *scorers)
    assert candidate.exit_code == 0, candidate.output
    record = json.loads((landed / "unit.json").read_text())
    assert record["parts"]["scorers"]["candidates"] == ["model-domain-gap"]
    assert (
        record["parts"]["scorers"]["data"]["source"] == record["parts"]["stack"]["data"]["source"]
    )
    run = json.loads((landed / "igdf-model-domain-gap" / "run.json").read_text())
    assert run["scorer"] == "model-domain-gap" and run["stopped_at"] == 20
    assert landed_units(tmp_path / "results", 20) == [landed]
    text = report.units_report(tmp_path / "results", 20, tmp_path / "report")
    assert "| igdf-model-domain-gap |" in text
    assert "| igdf-model-domain-gap >= balanced |" in text


def test_the_pending_line_names_the_parts_in_a_sentence() -> None:
    name = _grid_report()._parts
    assert name(["stack"]) == "the stack part"
    assert name(["full", "scorers"]) == "the full and scorers parts"
    assert name(["stack", "full", "scorers"]) == "the stack, full and scorers parts"


def test_a_parts_runs_train_apart_and_land_together(minari_root: Path, tmp_path: Path) -> None:
    """--run trains some of a part's runs and lands nothing; the call without it trains the
    others up to them, goes on with all in one stack and lands the part, as the part trained
    in one stack from the start would have."""
    full = ["--seed", "2", "--part", "full"]
    for budget in ("10", "20"):  # bc alone to step 10, twice (the second call continues it)
        alone = _unit(tmp_path, *full, "--budget", budget, "--run", FULL_BC)
        assert alone.exit_code == 0, alone.output
        assert f"trained {FULL_BC} to step {budget}" in alone.output
    assert not (tmp_path / "results" / "s2").exists()
    alone = _unit(tmp_path, *full, "--budget", "10", "--run", FULL_RUN)
    assert alone.exit_code == 0, alone.output
    landed = _unit(tmp_path, *full, "--budget", "30")  # target-only to 20 alone, then both
    assert landed.exit_code == 0, landed.output
    unit = json.loads((tmp_path / "results" / "s2" / "b30" / "unit.json").read_text())
    assert unit["parts"]["full"]["resumed_from_step"] == {FULL_RUN: 20, FULL_BC: 20}
    straight = _unit(tmp_path, *full, "--budget", "30", work="w2", results="r2")
    assert straight.exit_code == 0, straight.output

    def history(results: str, name: str) -> list[tuple[int, int, list[str]]]:
        """The stacks the landed run's record says it trained in."""
        run = json.loads((tmp_path / results / "s2" / "b30" / name / "run.json").read_text())
        return [(h["from"], h["to"], h["stack"]) for h in run["stack"]["history"]]

    both = [FULL_RUN, FULL_BC]
    for name in both:  # each alone to 20 (bc in two calls, one entry), then the two together
        assert history("results", name) == [(0, 20, [name]), (20, 30, both)]
        assert history("r2", name) == [(0, 30, both)]

    def evaluations(results: str, name: str) -> list[dict[str, float]]:
        """The run's evaluations without the critics' losses (bc alone trains no critics)."""
        with (tmp_path / results / "s2" / "b30" / name / "metrics.csv").open() as f:
            rows = list(csv.DictReader(f))
        return [{k: float(v) for k, v in row.items() if k not in CRITICS} for row in rows]

    # a stack of one rounds its matrix products otherwise than a stack of two: the same runs
    # to float rounding, not bit for bit (a lost optimiser state would be far off)
    for name in (FULL_RUN, FULL_BC):
        split, whole = evaluations("results", name), evaluations("r2", name)
        assert [row["step"] for row in split] == [5, 10, 15, 20, 25, 30]
        for a, b in zip(split, whole, strict=True):
            assert a == pytest.approx(b, rel=1e-5), name


def test_a_checkpoint_from_before_histories_lands_with_its_stacks_unknown(
    minari_root: Path, tmp_path: Path
) -> None:
    """A run checkpointed by a version that kept no history resumes, and its record says
    which stacks it trained in from then on and that the ones before are not known."""
    full = ["--seed", "2", "--part", "full"]
    alone = _unit(tmp_path, *full, "--budget", "10", "--run", FULL_BC)
    assert alone.exit_code == 0, alone.output
    path = tmp_path / "work" / "runs" / "s2" / f".{FULL_BC}.partial" / CHECKPOINT
    state = torch.load(path, map_location="cpu", weights_only=True)
    assert state.pop("history") == [{"from": 0, "to": 10, "stack": [FULL_BC]}]
    torch.save(state, path)
    landed = _unit(tmp_path, *full, "--budget", "20")
    assert landed.exit_code == 0, landed.output
    run = json.loads((tmp_path / "results" / "s2" / "b20" / FULL_BC / "run.json").read_text())
    assert run["stack"]["history"] == [
        {"from": 0, "to": 10, "stack": None},
        {"from": 10, "to": 20, "stack": [FULL_RUN, FULL_BC]},
    ]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--budget", "23"], "multiple of --eval-every"),
        (["--budget", "80"], "--budget must be in 1..40"),
        (["--target-fraction", "1.5"], "--target-fraction must be in (0, 1)"),
        (["--shift", "mass:nosuchbody=2x"], "nosuchbody"),
        (["--policy-file", "nosuchpolicy"], "nosuchpolicy"),
        (["--scorer-set", "nosuchsetting=1"], "nosuchsetting"),
        (["--part", "half"], "half"),
        (["--candidate", "dara"], "igdf needs a similarity one"),
        (["--candidate", "nosuchscorer"], "nosuchscorer"),
        (["--part", "stack", "--run", "nosuchrun"], "not a run of the stack part; valid: "),
        (["--run", "igdf"], "--run needs one --part"),
        (["--part", "full", "--run", FULL_RUN, "--budget", "40"], "below the horizon"),
    ],
)
def test_a_bad_unit_is_one_line_and_writes_nothing(
    minari_root: Path, tmp_path: Path, args: list[str], message: str
) -> None:
    result = _unit(tmp_path, "--seed", "0", "--budget", "20", *args)
    assert result.exit_code == 2, result.output
    assert result.output.startswith("error: ") and message in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "results").exists() or not any((tmp_path / "results").iterdir())
    assert not minari_root.exists() or not any(minari_root.rglob("*.hdf5"))


def test_a_candidate_trains_with_its_pinned_settings_on_every_seed() -> None:
    """The scorers part's model-shared-gap keeps the 2.5e4 updates seed 0 was fitted with
    (its default changed after), unless the unit's own scorer settings say otherwise."""
    for seed in (0, 2):
        runs = dict(zip(*reversed(configs(UnitConfig(seed=seed), "scorers")), strict=True))
        assert runs["igdf-model-shared-gap"].scorer_settings == {"updates": "25000"}
        assert runs["igdf-model-domain-gap"].scorer_settings == {}
    smoke = UnitConfig(seed=0, scorer_settings={"updates": "10"})
    assert all(r.scorer_settings == {"updates": "10"} for r in configs(smoke, "scorers")[0])
    assert all("updates" not in r.scorer_settings for r in configs(UnitConfig(seed=0), "stack")[0])


def test_rows_another_policy_recorded_under_the_same_id_are_refused(minari_root: Path) -> None:
    """A unit's dataset ids name its seed and size, not its policy: a grid drawn with another
    medium in the same MINARI_DATASETS_PATH must not pass for this one's rows."""
    drawn = draw_data(UnitConfig(seed=0, size=600), ("target_full",), lambda m: None)
    assert drawn["target_full"]["id"].endswith("n600-s0-v0")
    other = UnitConfig(seed=0, size=600, policy_file="hopper-expert")
    with pytest.raises(DynshiftError, match=r"recorded by policy .* not by 'hopper-expert'"):
        draw_data(other, ("target_full",), lambda m: None)
