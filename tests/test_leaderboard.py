"""The leaderboard's own bookkeeping on real recordings: rows resume, and only on their data."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest

from dynshift.core.files import sha256_of
from dynshift.data.policy_file import read_policy, shipped_policies, write_policy
from dynshift.leaderboard.board import BoardConfig, run_board

CASE = "hopper/mass-paper"


def _board(out: Path, policies: Path) -> tuple[list[dict], list[str]]:
    said: list[str] = []
    config = BoardConfig(
        "quick", ("random",), out, size=200, seeds=1, cases=(CASE,), policies=policies
    )
    return run_board(config, said.append), said


def test_a_board_resumes_its_rows_but_measures_afresh_on_other_policies(
    minari_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Dataset ids carry the recording policy's hash, so a board resumed after its policy
    files changed measures the case again on new data instead of keeping the old rows."""
    monkeypatch.chdir(tmp_path)
    shipped, policies = shipped_policies(), tmp_path / "policies"
    policies.mkdir()
    for quality in ("medium", "expert"):
        shutil.copy(shipped[f"hopper-{quality}"], policies / f"hopper-{quality}.safetensors")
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
