"""Every shipped recipe (pipelines/*.yaml) runs to the end at its smoke budget.

Real steps on tiny data: SAC, datasets, filters, stacked IQL and the tables. Slow (minutes per
recipe), so kept out of the default run; `.ci/run` runs it with ``-m slow``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import minari
import pytest

from dynshift.recipes import load_recipe
from dynshift.recipes.recipe import OUTPUTS, output_of

ROOT = Path(__file__).resolve().parents[1]
RECIPES = sorted(p.name for p in (ROOT / "pipelines").glob("*.yaml"))


def _dynshift(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "MINARI_DATASETS_PATH"}
    return subprocess.run(
        [sys.executable, "-m", "dynshift.cli", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=3600,
    )


@pytest.mark.slow
@pytest.mark.parametrize("name", RECIPES)
def test_a_shipped_recipe_runs_at_its_smoke_budget(
    name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = str(ROOT / "pipelines" / name)
    done = _dynshift(
        "pipeline", "run", path, "--budget", "smoke", "--max-parallel", "2", cwd=tmp_path
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    status = _dynshift("pipeline", "status", path, "--budget", "smoke", cwd=tmp_path).stdout
    assert status and all(line.startswith("done") for line in status.splitlines()), status
    monkeypatch.chdir(tmp_path)  # the recipe's workdir is relative to where it runs
    recipe = load_recipe(Path(path), "smoke")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(recipe.minari_root))
    for step in recipe.steps:
        output = output_of(recipe, step)
        if OUTPUTS[step.run][1] == "dataset":
            assert minari.load_dataset(output).total_steps > 0, step.id
        elif step.run == "compare":
            rows = [line for line in Path(output).read_text().splitlines() if line.startswith("|")]
            assert len(rows) > 2, output  # header, rule, and a row per task and method
        else:
            assert Path(output).is_dir(), step.id
