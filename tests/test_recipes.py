"""`dynshift pipeline`: recipes validated before anything runs, cached steps, resumable runs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from dynshift.cli import main
from dynshift.recipes import load_recipe, states

ROOT = Path(__file__).resolve().parents[1]

TINY = """
name: tiny
workdir: {workdir}
steps:
  - id: target
    run: collect
    with: {{env: hopper, quality: random, size: 300, dataset-id: tiny/hopper/random-v0}}
  - id: source
    run: collect
    with: {{env: hopper-morph, quality: random, size: {source_size}, seed: 1,
           dataset-id: tiny/hopper-morph/random-v0}}
  - id: curated
    run: filter
    with: {{source: "@source", target: "@target", set: [updates=20], report: report,
           output: tiny/hopper-morph/random-igdf-v0}}
  - id: iql
    run: train
    with: {{target: "@target", source: "@curated", method: [igdf-static], steps: {iql_steps},
           eval-every: 20, eval-episodes: 1, out: runs}}
  - id: table
    run: compare
    args: ["@iql"]
"""


def write(tmp_path: Path, **values: object) -> Path:
    settings = {"workdir": tmp_path / "work", "source_size": 400, "iql_steps": 40, **values}
    path = tmp_path / "recipe.yaml"
    path.write_text(TINY.format(**settings))
    return path


def lines(output: str, start: str) -> int:
    return sum(line.startswith(start) for line in output.splitlines())


def test_a_recipe_runs_skips_what_is_done_and_reruns_what_changed(tmp_path: Path) -> None:
    recipe = write(tmp_path)
    runner = CliRunner()
    first = runner.invoke(main, ["pipeline", "run", str(recipe), "--max-parallel", "2"])
    assert first.exit_code == 0, first.output
    assert lines(first.output, "done ") == 5
    table = (tmp_path / "work" / "table.md").read_text()
    assert "igdf-static" in table
    again = runner.invoke(main, ["pipeline", "run", str(recipe)])
    assert again.exit_code == 0 and lines(again.output, "run ") == 0, again.output
    status = runner.invoke(main, ["pipeline", "status", str(recipe)])
    assert lines(status.output, "done ") == 5
    # a changed source reruns it and everything downstream, never the target
    changed = write(tmp_path, source_size=500)
    assert [s.status for s in states(load_recipe(changed))] == ["done", *["stale"] * 4]
    rerun = runner.invoke(main, ["pipeline", "run", str(changed)])
    assert rerun.exit_code == 0, rerun.output
    assert "run target" not in rerun.output and lines(rerun.output, "run ") == 4
    record = json.loads((tmp_path / "work" / ".pipeline" / "source.json").read_text())
    assert "--force" in record["command"]  # replaced its own earlier dataset


def test_a_killed_run_resumes_and_finishes_the_same(tmp_path: Path) -> None:
    recipe = write(tmp_path, iql_steps=1500)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "dynshift.cli", "pipeline", "run", str(recipe)]
    proc = subprocess.Popen(cmd, env=env, start_new_session=True)
    checkpoint = tmp_path / "work" / ".runs.partial" / "checkpoint.pt"
    deadline = time.time() + 240
    while not checkpoint.exists() and time.time() < deadline:
        time.sleep(0.2)
    assert checkpoint.exists(), "the IQL step never checkpointed"
    os.killpg(proc.pid, signal.SIGKILL)  # the runner and its step, mid-training
    proc.wait()
    left = {s.step.id: s.status for s in states(load_recipe(recipe))}
    assert left["curated"] == "done" and left["iql"] == "pending"
    result = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "run target" not in result.stdout and "run iql" in result.stdout
    run = json.loads((tmp_path / "work" / "runs" / "run.json").read_text())
    assert run["stack"]["resumed_from_step"] > 0


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("run: filter", "run: filtre"), "unknown step command 'filtre'; valid:"),
        (("report: report", "reprot: report"), "filter has no option 'reprot'; valid:"),
        (('"@source"', '"@sauce"'), "step curated uses @sauce, which is no step"),
        (("set: [updates=20]", "set: [updates=20], force: true"), "force is not a setting"),
        (("id: iql", "id: target"), "two steps are called 'target'"),
        (('source: "@curated"', 'source: "@table"'), "form a cycle: iql -> table -> iql"),
        (("steps:", "stepz:"), "needs a name and a non-empty list of steps"),
        (("eval-episodes: 1,", "eval-episodes: [1, 2],"), "takes one value, got a list"),
        (("name: tiny", "name: [tiny"), "is not valid YAML"),
        (
            ("dataset-id: tiny/hopper-morph/random-v0", "dataset-id: tiny/hopper/random-v0"),
            "steps target and source both write 'tiny/hopper/random-v0'",
        ),
        # values the steps would refuse, refused before any step runs
        (("size: 300", "size: -5"), "step target: option size: Invalid value for '--size'"),
        (("random-v0}}", "random-v0, seed: x}}"), "step target: option seed:"),
        (
            ("dataset-id: tiny/hopper/random-v0", "dataset-id: ../../x-v0"),
            "step target: option dataset-id: dataset id '../../x-v0': Minari ids cannot",
        ),
        (("size: 300,", "size: 300, sac: [net_arch=0],"), "SAC setting net_arch must be in"),
        (("size: 300,", "size: 300, sac-config: /etc/hostname,"), "/etc/hostname is not valid"),
        (("out: runs", "out: runs, iql: [lr=5]"), "step iql: IQL setting lr must be in (0, 1]"),
        (
            (
                "  - id: table\n",
                "  - id: env\n    run: make-env\n    args: [hopper]\n"
                "    with: {{preset: hopper-morph, out: {foreign}}}\n  - id: table\n",
            ),
            "is not a folder dynshift wrote",
        ),
        (("workdir: {workdir}", "workdir: /"), "workdir '/' names no folder of its own"),
        (("workdir: {workdir}", "workdir: .."), "workdir '..' names no folder of its own"),
        (("workdir: {workdir}", 'workdir: ""'), "workdir must be a folder path, got ''"),
        (("workdir: {workdir}", "workdir: /etc/hostname"), "is not a folder"),
    ],
)
def test_a_bad_recipe_is_one_line_before_anything_runs(
    tmp_path: Path, edit: tuple[str, str], message: str
) -> None:
    foreign = tmp_path / "thesis"
    foreign.mkdir()
    (foreign / "chapter1.tex").write_text("years of work")
    recipe = tmp_path / "recipe.yaml"
    settings = {"workdir": tmp_path / "work", "source_size": 400, "iql_steps": 40}
    text = TINY.replace(*edit).replace("{foreign}", str(foreign))
    recipe.write_text(text.format(**settings))
    for command in (["run", "--dry-run"], ["run"], ["status"]):
        result = CliRunner().invoke(main, ["pipeline", *command, str(recipe)])
        assert result.exit_code == 2 and result.output.count("\n") == 1, result.output
        assert message in result.output, result.output
    assert not (tmp_path / "work").exists()


def test_a_failing_step_is_named_with_its_log(tmp_path: Path) -> None:
    recipe = write(tmp_path)
    recipe.write_text(recipe.read_text().replace("size: 300", "size: 1"))
    result = CliRunner().invoke(main, ["pipeline", "run", str(recipe)])
    assert (
        result.exit_code == 2 and "step target failed (error: --size must be >= 2" in result.output
    )
    assert "target.log" in result.output
    assert states(load_recipe(recipe))[0].status == "failed"


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "pipelines").glob("*.yaml")))
def test_shipped_recipes_validate_and_plan(name: str) -> None:
    result = CliRunner().invoke(
        main, ["pipeline", "run", str(ROOT / "pipelines" / name), "--dry-run"]
    )
    assert result.exit_code == 0, result.output
    assert "CPU-hours (estimate)" in result.output


BUDGETS = """
budgets:
  small:
    collect: {size: 350, sac: [eval_every=100]}
    train: {steps: 20}
    source: {size: 360}
"""


def test_a_budget_overrides_settings_in_its_own_workdir(tmp_path: Path) -> None:
    recipe = write(tmp_path)
    recipe.write_text(recipe.read_text().replace("steps:\n", BUDGETS + "steps:\n", 1))
    full, small = load_recipe(recipe), load_recipe(recipe, "small")
    assert small.workdir == full.workdir.with_name("work-small")
    assert small.minari_root == small.workdir / "minari"
    assert small.step("target").options["size"] == 350  # the command's entry replaces
    assert small.step("source").options["size"] == 360  # the step's own entry comes last
    assert small.step("source").options["sac"] == ["eval_every=100"]  # added
    assert small.step("iql").options["steps"] == 20
    assert small.step("curated").options == full.step("curated").options  # no filter entry
    assert full.step("iql").options["steps"] == 40


@pytest.mark.parametrize(
    ("budgets", "message"),
    [
        ("budgets: {small: {colect: {size: 1}}}", "budget small: 'colect' is no command or step"),
        ("budgets: {small: {iql: {size: 1}}}", "budget small: train has no option 'size'"),
        ("budgets: {small: {collect: {sise: 1}}}", "budget small: collect has no option 'sise'"),
        ("budgets: {small: {train: {force: true}}}", "force is not a setting"),
        ("budgets: {small: [1]}", "budgets must map a name to {command: {option: value}}"),
    ],
)
def test_a_bad_budget_is_one_line(tmp_path: Path, budgets: str, message: str) -> None:
    recipe = write(tmp_path)
    recipe.write_text(recipe.read_text().replace("steps:\n", budgets + "\nsteps:\n", 1))
    result = CliRunner().invoke(main, ["pipeline", "run", str(recipe), "--dry-run"])
    assert result.exit_code == 2 and message in result.output, result.output


def test_generated_recipes_are_in_sync() -> None:
    sys.path.insert(0, str(ROOT / "pipelines"))
    try:
        import make_recipes
    finally:
        sys.path.pop(0)
    for name, build in make_recipes.RECIPES.items():
        assert (ROOT / "pipelines" / name).read_text() == make_recipes.text(build()), (
            f"{name}: regenerate with `python pipelines/make_recipes.py`"
        )


# --- the Ray executor: a real local Ray instance ------------------------------------------------


def _outputs(work: Path) -> dict[str, str]:
    """What a tiny recipe made: its datasets' content hashes and the IQL run's scores."""
    from dynshift import data as D

    os.environ["MINARI_DATASETS_PATH"] = str(work / "minari")
    out = {
        dataset_id: D.provenance(D.load(dataset_id))["content_sha256"]
        for dataset_id in ("tiny/hopper/random-v0", "tiny/hopper-morph/random-v0",
                           "tiny/hopper-morph/random-igdf-v0")
    }  # fmt: skip
    run = json.loads((work / "runs" / "run.json").read_text())
    out["steps"] = str(run["config"]["iql"]["steps"])
    return out


@pytest.fixture(scope="module")
def undisturbed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("local")
    recipe = write(root, iql_steps=1500)
    result = subprocess.run(
        [sys.executable, "-m", "dynshift.cli", "pipeline", "run", str(recipe)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    return _outputs(root / "work")


def test_ray_runs_a_recipe_and_survives_a_lost_worker(
    tmp_path: Path, undisturbed: dict[str, str]
) -> None:
    pytest.importorskip("ray")
    recipe = write(tmp_path, iql_steps=1500)
    cmd = [sys.executable, "-m", "dynshift.cli", "pipeline", "run", str(recipe)]
    proc = subprocess.Popen(
        [*cmd, "--executor", "ray", "--max-parallel", "2"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    running = tmp_path / "work" / ".pipeline" / "iql.running"
    checkpoint = tmp_path / "work" / ".runs.partial" / "checkpoint.pt"
    try:
        deadline = time.time() + 900
        while not (running.exists() and checkpoint.exists()) and time.time() < deadline:
            time.sleep(0.2)
        assert running.exists() and checkpoint.exists(), "the IQL step never started"
        worker = int(running.read_text().split()[1])
        assert worker != proc.pid  # the step runs in a Ray worker, not in the runner
        os.kill(worker, signal.SIGKILL)  # the worker is lost in the middle of the step
        output, _ = proc.communicate(timeout=900)
    finally:
        proc.kill()
    assert proc.returncode == 0, output
    assert _outputs(tmp_path / "work") == undisturbed
    status = subprocess.run([*cmd[:-2], "status", str(recipe)], capture_output=True, text=True)
    assert lines(status.stdout, "done ") == 5, status.stdout


def test_an_unreachable_ray_address_is_one_line(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    recipe = write(tmp_path)
    args = ["pipeline", "run", str(recipe), "--executor", "ray", "--address", "10.255.255.1:1"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2 and result.output.count("\n") == 1, result.output
    assert "cannot reach a Ray cluster at 10.255.255.1:1" in result.output
    assert not (tmp_path / "work" / ".pipeline").exists()


def test_a_failed_step_is_reported_by_its_reason_not_its_progress_bar(tmp_path: Path) -> None:
    from dynshift.recipes.runner import _reason

    log = tmp_path / "step.log"
    crash = "Traceback (most recent call last):\n  File x\nStopIteration\nSAC ━━━━ 600/600\n"
    log.write_text(crash)
    assert _reason(log) == "StopIteration"
    log.write_text("SAC ━━ 1/2\nerror: --size must be >= 2\nSAC ━━━━ 2/2\n")
    assert _reason(log) == "error: --size must be >= 2"
