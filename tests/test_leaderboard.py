"""The leaderboard's own bookkeeping on real recordings: rows resume, and only on their data."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest

from dynshift.core.files import sha256_of
from dynshift.data.policy_file import read_policy, shipped_policies, write_policy
from dynshift.leaderboard.board import BoardConfig, run_board

CASE = "hopper/mass-paper"


def _board(
    out: Path, policies: Path, scorers: tuple[str, ...] = ("random",)
) -> tuple[list[dict], list[str]]:
    said: list[str] = []
    config = BoardConfig("quick", scorers, out, size=200, seeds=1, cases=(CASE,), policies=policies)
    return run_board(config, said.append), said


def _policies(tmp_path: Path) -> Path:
    """A copy of the shipped Hopper pair, to change without touching the shipped files."""
    shipped, policies = shipped_policies(), tmp_path / "policies"
    policies.mkdir()
    for quality in ("medium", "expert"):
        shutil.copy(shipped[f"hopper-{quality}"], policies / f"hopper-{quality}.safetensors")
    return policies


def test_a_board_resumes_its_rows_but_measures_afresh_on_other_policies(
    minari_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Dataset ids carry the recording policy's hash, so a board resumed after its policy
    files changed measures the case again on new data instead of keeping the old rows."""
    monkeypatch.chdir(tmp_path)
    policies = _policies(tmp_path)
    medium = policies / "hopper-medium.safetensors"
    out = tmp_path / "board"

    rows, _ = _board(out, policies)
    (row,) = rows
    assert row["made_with"]["policy_sha256"] == {"medium": sha256_of(medium)}
    assert all(f"-p{sha256_of(medium)[:8]}-v0" in i for i in row["made_with"]["datasets"])

    again, said = _board(out, policies)
    assert again == rows and "0 rows to measure, 1 at a time" in said

    old = read_policy(str(medium))  # another medium policy: its mean action moved
    mu = (old.actor.mu[0], old.actor.mu[1] + 0.5)
    write_policy(medium, dataclasses.replace(old.actor, mu=mu), old.record)
    (new,), said = _board(out, policies)
    assert "1 rows to measure, 1 at a time" in said
    assert new["made_with"]["policy_sha256"] == {"medium": sha256_of(medium)}
    assert set(new["made_with"]["datasets"]).isdisjoint(row["made_with"]["datasets"])
    assert new["made_with"]["target_sha256"] != row["made_with"]["target_sha256"]


def test_rows_of_another_recording_under_the_same_ids_are_measured_again(
    minari_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The ids name the policies and seeds, not the bytes (another CPU's rollouts differ in
    MuJoCo's last bits): rows whose hashes are not this machine's recording are measured again
    where asked for, and named where not, so a board does not mix two recordings unseen."""
    monkeypatch.chdir(tmp_path)
    policies, out = _policies(tmp_path), tmp_path / "board"
    rows, _ = _board(out, policies, ("random", "oracle"))
    here = rows[0]["made_with"]["source_sha256"]
    elsewhere = [r | {"made_with": r["made_with"] | {"source_sha256": "0" * 64}} for r in rows]
    (out / "results.json").write_text(json.dumps(elsewhere))

    again, said = _board(out, policies)
    assert "1 rows to measure, 1 at a time" in said
    assert any("1 rows were measured on other bytes under these ids" in line for line in said)
    assert any("the rows of oracle are another recording's" in line for line in said)
    by_scorer = {r["scorer"]: r["made_with"]["source_sha256"] for r in again}
    assert by_scorer == {"random": here, "oracle": "0" * 64}
    _, said = _board(out, policies)
    assert "0 rows to measure, 1 at a time" in said


def _row(scorer: str, case: str, family: str, precision: float) -> dict[str, object]:
    return {
        "case": case,
        "family": family,
        "scorer": scorer,
        "seed": 0,
        "precision": precision,
        "random_precision": 0.5 if family == "mixture" else 0.25,
        "seconds": 1.0,
    }


def test_the_default_is_the_best_worst_case_that_keeps_the_mixtures_and_beats_random() -> None:
    """By worst skill `a` is first, but it keeps 0.90 of the mixture; `b` is below random on
    the mass case; `c` is the default. Where no scorer qualifies, the ranking's first is."""
    from dynshift.leaderboard.judge import best_filter, standings

    rows = [
        _row("a", "hopper/mass-paper", "mass", 0.60),
        _row("a", "hopper/mixture-morph", "mixture", 0.90),
        _row("b", "hopper/mass-paper", "mass", 0.24),
        _row("b", "hopper/mixture-morph", "mixture", 1.00),
        _row("c", "hopper/mass-paper", "mass", 0.40),
        _row("c", "hopper/mixture-morph", "mixture", 0.96),
        _row("oracle", "hopper/mass-paper", "mass", 1.00),
        _row("oracle", "hopper/mixture-morph", "mixture", 1.00),
    ]
    assert [s.scorer for s in standings(rows)] == ["oracle", "a", "c", "b"]
    first = best_filter(rows)
    assert first is not None and first.scorer == "c" and first.mixtures == 0.96
    unqualified = best_filter([r for r in rows if r["scorer"] != "c"])
    assert unqualified is not None and unqualified.scorer == "a"
    assert best_filter([r for r in rows if r["scorer"] == "oracle"]) is None


def test_a_setting_of_a_registered_scorer_is_judged_as_a_scorer_of_its_own(
    minari_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """NAME:key=value;key=value makes the registered scorer with those settings: its rows carry
    the spelling beside the plain name's (so a board compares a setting with the default) and
    their config, and a resumed board finds them."""
    monkeypatch.chdir(tmp_path)
    policies, out = _policies(tmp_path), tmp_path / "board"
    spelled = "model:updates=30;hidden=16,16"
    rows, _ = _board(out, policies, ("random", spelled))
    by_scorer = {r["scorer"]: r["config"] for r in rows}
    assert set(by_scorer) == {"random", spelled}
    assert (by_scorer[spelled]["updates"], by_scorer[spelled]["hidden"]) == (30, (16, 16))
    _, said = _board(out, policies, ("random", spelled))
    assert "0 rows to measure, 1 at a time" in said
