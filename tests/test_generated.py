"""Generated files in the repository must match the code that generates them."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType

import pytest
from click.testing import CliRunner

from dynshift import BASE_ENVS, PRESETS
from dynshift.cli import main
from dynshift.envs.patch import patch_base

ROOT = Path(__file__).resolve().parents[1]
REGENERATE = "regenerate with `dynshift make-env --all --out xml_variants`"


def test_xml_variants_are_in_sync_with_the_presets() -> None:
    folder = ROOT / "xml_variants"
    index = json.loads((folder / "INDEX.json").read_text())
    assert set(index) == set(PRESETS), REGENERATE
    for name, preset in PRESETS.items():
        expected = patch_base(BASE_ENVS[preset.env], preset.shift)
        assert (folder / name / "model.xml").read_text() == expected.text, f"{name}: {REGENERATE}"
        record = json.loads((folder / name / "shift.json").read_text())
        assert record["shift"]["spec"] == str(preset.shift), f"{name}: {REGENERATE}"
        assert record["xml_changes"] == [vars(c) for c in expected.changes], REGENERATE


def test_shift_catalogue_doc_is_in_sync() -> None:
    result = CliRunner().invoke(main, ["envs", "--markdown"])
    assert result.exit_code == 0
    assert (ROOT / "docs" / "shifts.md").read_text() == result.stdout, (
        "regenerate with `dynshift envs --markdown > docs/shifts.md`"
    )


def test_results_md_quotes_the_tables_the_runs_wrote() -> None:
    """docs/results.md reads from the results files: every table row they hold is quoted."""
    page = (ROOT / "docs" / "results.md").read_text()
    matched = ROOT / "docs" / "results" / "matched"  # compare.md, sweep/, grid/ (not filter/*/)
    sweep = ROOT / "docs" / "results" / "sweep"  # the sweep again, on shipped-policy data
    tables = sorted([*matched.glob("*.md"), *matched.glob("*/*.md"), *sweep.glob("*.md")])
    assert tables, "no results tables under docs/results/matched"
    for table in tables:
        rows = [line for line in table.read_text().splitlines() if line.startswith("|")]
        missing = [row for row in rows if row not in page]
        assert not missing, f"docs/results.md lacks {table.relative_to(ROOT)}'s rows: {missing}"


def test_constraints_pin_the_versions_the_published_runs_recorded() -> None:
    """pipelines/constraints.txt names the versions that made docs/results (their run.json)."""
    pins = dict(
        line.split("==")
        for line in (ROOT / "pipelines" / "constraints.txt").read_text().splitlines()
        if line and not line.startswith("#")
    )
    runs = sorted((ROOT / "docs" / "results" / "runs").glob("*/run.json"))
    assert runs, "no published runs under docs/results/runs"
    for run in runs:
        recorded = json.loads(run.read_text())["versions"]
        for package, pinned in pins.items():
            got = recorded[package.replace("-", "_")].split("+")[0]  # torch's "+cpu"
            assert got == pinned, (
                f"{run.parent.name} was made with {package} {got}, pinned {pinned}"
            )


def test_the_leaderboard_page_quotes_its_results_and_the_default_is_its_first() -> None:
    """docs/leaderboard.md holds each committed board's table as `dynshift leaderboard` writes
    it from results.json; each combined board (the old pairs', and the shipped pairs' three
    on one recording) is exactly the union of its boards' rows, and the default scorer is the
    first by the rule (worst case over every case) of the shipped pairs' three."""
    import re

    from dynshift.leaderboard.board import table
    from dynshift.leaderboard.judge import best_filter
    from dynshift.scoring import DEFAULT_SCORER

    page = (ROOT / "docs" / "leaderboard.md").read_text()
    blocks = re.findall(r"<!-- board: (\S+) -->\n(.*?)<!-- end board -->", page, re.S)
    assert blocks, "docs/leaderboard.md quotes no board"
    for folder, quoted in blocks:
        rows = json.loads((ROOT / folder / "results.json").read_text())
        assert quoted.strip() == table(rows).strip(), f"regenerate the {folder} table"
        assert (ROOT / folder / "leaderboard.md").read_text() == table(rows)
    boards = ROOT / "docs" / "results" / "leaderboard"

    def union(parts: tuple[str, ...]) -> list[dict[str, object]]:
        return [r for p in parts for r in json.loads((boards / p / "results.json").read_text())]

    for combined, parts in (("all", OLD_COMBINED), ("v2/all", DEFAULT_BOARDS)):
        assert sorted(map(json.dumps, union((combined,)))) == sorted(map(json.dumps, union(parts)))
    first = best_filter(union(DEFAULT_BOARDS))
    assert first is not None and first.scorer == DEFAULT_SCORER


# the old pairs' full boards, which `dynshift leaderboard --table-only --merge ...` combined in all/
OLD_COMBINED = ("full-hopper", "walker2d", "halfcheetah")
# the full boards recorded with the shipped policies, one recording of the three envs on one
# CPU: the default's rule runs over them, which v2/all merges
DEFAULT_BOARDS = ("v2/hopper-epyc", "v2/walker2d", "v2/halfcheetah")
# with Hopper's first recording, on another CPU, whose rows stay a board of their own
RECORDED_BOARDS = ("v2/hopper", *DEFAULT_BOARDS)


@pytest.mark.parametrize("board", RECORDED_BOARDS)
def test_a_committed_board_is_one_recording(board: str) -> None:
    """Every row of a board names the same target and source bytes as the other rows of its
    case and draw, as `dynshift leaderboard` measures them: the ids name policies and seeds,
    and two CPUs' rollouts under one id moved one case's precision by 0.15."""
    rows = json.loads((ROOT / "docs/results/leaderboard" / board / "results.json").read_text())
    seen: dict[tuple[str, int], tuple[str, str]] = {}
    for r in rows:
        made = (r["made_with"]["target_sha256"], r["made_with"]["source_sha256"])
        assert seen.setdefault((r["case"], r["seed"]), made) == made, (r["case"], r["scorer"])


def _pipeline(name: str) -> ModuleType:
    """A script of pipelines/ as a module (they are not a package)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "pipelines" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _block(page: str, markers: tuple[str, str], where: Path) -> str:
    """The text between a generated block's two markers, formatted with `where`."""
    start, end = (marker.format(where) for marker in markers)
    return page.split(start, 1)[1].split(end, 1)[0]


@pytest.mark.parametrize(
    "folder", ["docs/results/grid", "docs/results/grid-v2", "docs/results/grid-v3"]
)
def test_results_md_holds_the_grid_units_that_landed(folder: str) -> None:
    """docs/results.md's grid tables are rebuilt from the committed units (the old learner's,
    v2's and v3's)."""
    grid_report = _pipeline("grid_report")
    results = Path(folder)
    page = (ROOT / "docs" / "results.md").read_text()
    assert _block(page, grid_report.BLOCK, results) == "\n" + grid_report.summary(ROOT / results), (
        f"regenerate with `python pipelines/grid_report.py --units {folder} "
        "--update docs/results.md`"
    )


GRID_V2_POLICY = "docs/results/policies/hopper-medium-b2ec29bb.safetensors"  # its rows' policy
NEW_MEDIUM = "docs/results/policies/hopper-medium-59d04d83.safetensors"  # the experts issue's


def test_the_learner_report_is_its_committed_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """docs/results/learner/learner.md is rebuilt from the collapse experiment's landed runs."""
    monkeypatch.chdir(ROOT)
    learner_report = _pipeline("learner_report")
    results = Path("docs/results/learner")
    text, runs = learner_report.report(results, 100_000, policy=GRID_V2_POLICY)
    assert (ROOT / results / "learner.md").read_text() == text, (
        "regenerate with `python pipelines/learner_report.py --results docs/results/learner "
        f"--policy {GRID_V2_POLICY}`"
    )
    # every learner's seed 0 on the same rows; the old grid's runs on their own three draws
    assert {r["data"] for r in runs if r["seed"] == 0 and "(grid)" not in r["learner"]} == {
        "257348b4"
    }
    assert {r["seed"] for r in runs if r["learner"] == "as-before (grid)"} == {0, 1, 2}


def test_the_seed_2_learner_report_is_its_committed_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """docs/results/learner-s2/learner.md: the decayed schedule on one draw of seed 2's rows,
    beside the grid unit's own default run (its own draw), as learner-experiment.sh builds it."""
    monkeypatch.chdir(ROOT)
    learner_report = _pipeline("learner_report")
    results = Path("docs/results/learner-s2")
    unit = "default (grid v2 unit)=docs/results/grid-v2/s2/b150000/target-only-100pct"
    text, runs = learner_report.report(results, 100_000, (unit,), GRID_V2_POLICY)
    assert (ROOT / results / "learner.md").read_text() == text, (
        "regenerate with `python pipelines/learner_report.py --results docs/results/learner-s2 "
        f"--also '{unit}' --policy {GRID_V2_POLICY}`"
    )
    assert {r["data"] for r in runs if r["learner"] == "decayed"} == {"e06477db"}
    assert {r["seed"] for r in runs if r["learner"] == "decayed"} == {0, 1, 2}


def test_the_new_medium_learner_report_is_its_committed_runs(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """docs/results/learner-v3/learner.md: the learners on one draw of the experts issue's
    Hopper medium, as learner-experiment.sh builds it (the grid v3 unit beside, once landed)."""
    monkeypatch.chdir(ROOT)
    learner_report = _pipeline("learner_report")
    results, policy = Path("docs/results/learner-v3"), NEW_MEDIUM
    unit = "default (grid v3 unit)=docs/results/grid-v3/s0/b150000/target-only-100pct"
    text, runs = learner_report.report(results, 100_000, (unit,), policy)
    assert (ROOT / results / "learner.md").read_text() == text, (
        "regenerate with `python pipelines/learner_report.py --results docs/results/learner-v3 "
        f"--also '{unit}' --policy {policy}`"
    )
    assert {r["data"] for r in runs if "unit" not in r["learner"]} == {"1365660d"}
    assert {r["seed"] for r in runs if r["learner"] == "default"} == {0, 1, 2}


def test_leaderboard_md_holds_the_scorers_judged_on_the_mass_study() -> None:
    """docs/leaderboard.md's tables of scorers on the mass-shift study and the board cases
    are their committed rows."""
    study, variants = _pipeline("mass_error"), _pipeline("map_variants")
    results = Path("docs/results/mass-error")
    maps = Path("docs/results/mass-error-v2/map-variants.jsonl")
    judged = Path("docs/results/mass-error-v2/judged-map.jsonl")  # the velocity map's cases
    ceilings = Path("docs/results/mass-error-v2/map-ceilings.jsonl")
    splits = Path("docs/results/mass-error-v2/map-splits.jsonl")
    page = (ROOT / "docs" / "leaderboard.md").read_text()
    for markers, where, table, name in (
        (study.JUDGED_BLOCK, results, study.judged_table, "mass_error.judged_table"),
        (study.CASES_BLOCK, results, study.cases_table, "mass_error.cases_table"),
        (variants.VARIANTS_BLOCK, maps, variants.variants_table, "map_variants.variants_table"),
        (study.CASES_BLOCK, judged, study.cases_table, "mass_error.cases_table"),
        (variants.CEILINGS_BLOCK, ceilings, variants.variants_table, "map_variants.variants_table"),
        (variants.SPLITS_BLOCK, splits, variants.variants_table, "map_variants.variants_table"),
    ):
        assert _block(page, markers, where) == "\n" + table(ROOT / where), (
            f"regenerate the block from `pipelines/{name}`"
        )
