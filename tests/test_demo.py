"""The README's main job, `dynshift demo`, end to end on tiny budgets."""

from __future__ import annotations

from pathlib import Path

import minari
from click.testing import CliRunner

from dynshift import data as D
from dynshift.cli import main
from dynshift.demo import CURATED_ID, SOURCE_ID, TARGET_ID


def test_demo_runs_every_stage(tmp_path: Path, minari_root: Path) -> None:
    work = tmp_path / "demo"
    args = ["demo", "--workdir", str(work), "--sac-steps", "400", "--filter-updates", "100"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    for stage in ("[1/4]", "[2/4]", "[3/4]", "[4/4]", "where everything is", "kept"):
        assert stage in result.output
    assert "Warning" not in result.output  # no library's warning between the demo's lines
    last = result.output.strip().splitlines()[-4:]
    assert last[0].startswith(f"you now have {CURATED_ID}: 100 source transitions kept")
    assert "precision against the true gap labels" in last[1] and "the oracle 1.000" in last[1]
    assert last[3].startswith(f"next: dynshift train --target {TARGET_ID} --source {SOURCE_ID}")
    source = minari.load_dataset(SOURCE_ID)
    curated = minari.load_dataset(CURATED_ID)
    assert source.total_steps == 400 and curated.total_steps == 100
    assert D.provenance(curated)["filter"]["target"]["id"] == TARGET_ID
    assert (work / "hopper-morph" / "model.xml").exists()
    assert (work / "report" / "summary.md").exists() and (work / "scorer" / "weights.pt").exists()
    again = CliRunner().invoke(main, args)  # demo datasets are replaced, not refused
    assert again.exit_code == 0, again.output
