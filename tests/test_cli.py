"""The CLI through click's CliRunner: outputs, one-line errors with exit code 2, nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from dynshift import BASE_ENVS, PRESETS
from dynshift.cli import main


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_envs_json_lists_every_preset_with_its_edits() -> None:
    code, out, _ = run("envs", "--json")
    assert code == 0
    rows = {row["name"]: row for row in json.loads(out)}
    assert set(rows) == set(PRESETS)
    morph = rows["hopper-morph"]
    assert morph["gym_id"] == "dynshift/Hopper-morph-v0"
    assert morph["changes"] == [
        {
            "element": "geom",
            "name": "torso_geom",
            "attribute": "size",
            "old": "0.05 0.19999999999999996",
            "new": "0.125 0.19999999999999996",
        }
    ]
    assert any("27.8" in line for line in morph["compiled"])  # the head's mass follows
    code, out, _ = run("envs", "--env", "walker2d")
    assert code == 0 and "walker2d-morph" in out and "hopper-morph" not in out


def test_make_env_writes_xml_and_shift_json(tmp_path: Path) -> None:
    out = tmp_path / "variant"
    code, text, _ = run(
        "make-env", "hopper", "--preset", "mass", "--out", str(out), "--n-states", "100"
    )
    assert code == 0, text
    assert 'density="500"' in (out / "model.xml").read_text()
    record = json.loads((out / "shift.json").read_text())
    assert record["preset"] == "hopper-mass" and record["gym_id"] == "dynshift/Hopper-mass-v0"
    assert record["shift"]["spec"] == "mass:foot=0.5x"
    assert record["verification"]["mean_diff"] > 0
    assert "verification: one-step effect" in text and "-" in text and "foot mass" in text


def test_make_env_with_own_base_xml(tmp_path: Path) -> None:
    base = tmp_path / "mine.xml"
    base.write_text(BASE_ENVS["hopper"].xml_path.read_text())
    out = tmp_path / "out"
    code, text, _ = run(
        "make-env",
        "hopper",
        "--shift",
        "gravity=0.5x",
        "--base-xml",
        str(base),
        "--out",
        str(out),
        "--n-states",
        "50",
    )
    assert code == 0, text
    assert 'gravity="0 0 -4.905"' in (out / "model.xml").read_text()
    assert json.loads((out / "shift.json").read_text())["base_xml"]["name"] == "mine.xml"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["make-env", "ant", "--preset", "morph"], "unknown env 'ant'; valid envs:"),
        (["make-env", "hopper", "--preset", "tiny"], "unknown preset 'tiny'; valid presets:"),
        (["make-env", "hopper", "--shift", "mass:toe=0.5x"], "unknown body 'toe'"),
        (["make-env", "hopper", "--shift", "mass:foot=0"], "must be > 0"),
        (["make-env", "hopper", "--shift", "mass:foot=nan"], "not a finite number"),
        (["make-env", "hopper", "--shift", "gravity"], "expected kind[:target]=value"),
        (["make-env", "hopper", "--shift", "gravity=1x"], "no measurable effect"),
        (["make-env", "hopper", "--preset", "walker2d-morph"], "is for walker2d, not hopper"),
        (["make-env", "hopper"], "exactly one of --preset NAME or --shift SPEC"),
        (["make-env", "hopper", "--shift", "action-noise:7=0.05"], "out of range"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_nothing_written(
    tmp_path: Path, args: list[str], message: str
) -> None:
    out = tmp_path / "never"
    code, _, err = run(*args, "--out", str(out), "--n-states", "50")
    assert code == 2
    assert err.startswith("error: ") and err.count("\n") == 1 and message in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_existing_output_needs_force(tmp_path: Path) -> None:
    out = tmp_path / "v"
    assert run("make-env", "hopper", "--preset", "morph", "--out", str(out))[0] == 0
    code, _, err = run("make-env", "hopper", "--preset", "broken", "--out", str(out))
    assert code == 2 and "pass --force" in err
    assert "torso_geom" in json.loads((out / "shift.json").read_text())["shift"]["spec"]
    assert run("make-env", "hopper", "--preset", "broken", "--out", str(out), "--force")[0] == 0
    assert "thigh_joint" in json.loads((out / "shift.json").read_text())["shift"]["spec"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v"]  # no temp folders left


def test_external_entity_in_base_xml_does_not_leak(tmp_path: Path) -> None:
    secret = tmp_path / "secret.txt"
    secret.write_text("TOP-SECRET-CONTENT")
    base = tmp_path / "evil.xml"
    base.write_text(
        f'<?xml version="1.0"?><!DOCTYPE m [<!ENTITY x SYSTEM "file://{secret}">]>'
        "<mujoco><worldbody><body name='b'><geom name='g' size='0.1'/>"
        "<joint name='j' type='hinge'/></body>&x;</worldbody></mujoco>"
    )
    out = tmp_path / "out"
    code, text, err = run(
        "make-env", "hopper", "--shift", "gravity=0.5x", "--base-xml", str(base), "--out", str(out)
    )
    assert code == 2 and "DOCTYPE" in err
    assert "TOP-SECRET" not in text + err and not out.exists()


def test_cli_choices_match_the_library() -> None:
    from dynshift.data.qualities import QUALITIES
    from dynshift.offline.methods import METHODS
    from dynshift.scoring import SCORERS

    def choices(command: str, option: str) -> tuple[str, ...]:
        params = {p.name: p for p in main.get_command(None, command).params}
        return tuple(params[option].type.choices)

    assert choices("collect", "quality") == QUALITIES.names()
    assert choices("train", "methods") == METHODS.names()
    assert choices("filter", "scorer") == SCORERS.names()


def test_progress_in_a_log_is_one_line_per_evaluation(capsys: pytest.CaptureFixture) -> None:
    from dynshift.cli.progress import ProgressBar

    bar = ProgressBar(label="IQL x2", score_name="score")
    assert bar.plain  # pytest's capture is no terminal, as a log file is not
    for steps, score in ((50, None), (100, 3.0), (150, 3.0), (200, 4.5), (200, 4.5)):
        bar(steps, 200, score)
    bar.stop()
    lines = capsys.readouterr().err.splitlines()
    assert [line.split("  ")[0] for line in lines] == ["IQL x2 100/200", "IQL x2 200/200"]
    assert lines[1].endswith("score 4.5  left 0:00:00"), lines
    # between evaluations, a line whenever the heartbeat has passed and the steps moved on
    often = ProgressBar(label="IQL", score_name="score", heartbeat_s=0.0)
    for steps, score in ((50, None), (50, None), (80, None), (100, 3.0), (150, 3.0)):
        often(steps, 200, score)
    often.stop()
    lines = capsys.readouterr().err.splitlines()
    assert [line.split("  ")[0] for line in lines] == ["IQL 80/200", "IQL 100/200", "IQL 150/200"]
    assert "score -" in lines[0] and "score 3.0" in lines[2]
