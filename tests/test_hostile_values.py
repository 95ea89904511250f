"""Hostile values fed to every command (tests/hostile.py): the contract holds for each."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests import hostile


@pytest.fixture(scope="module")
def prepared(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("hostile")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MINARI_DATASETS_PATH", str(root / "minari"))
        return root, hostile.prepare(root)


PROBES = list(hostile.every_probe())
COUNTER = iter(range(10**6))


@settings(
    max_examples=30,
    deadline=None,
    derandomize=True,  # the same probes on every run: CI cannot pass by luck
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(probe=st.sampled_from(PROBES))
def test_every_command_keeps_the_contract_under_hostile_values(
    probe: hostile.Probe, prepared: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    root, mine = prepared
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root / "minari"))
    hostile.run(probe, root, mine, next(COUNTER))


def test_the_probe_covers_every_class_and_command() -> None:
    assert {p.kind for p in PROBES} == set(hostile.PROBES)
    assert {p.base for p in PROBES} == set(hostile.BASES)
