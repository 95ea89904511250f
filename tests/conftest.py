"""Shared fixtures: every test gets its own XML cache; datasets go to a temp Minari root."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

# The suite runs as two pytest-xdist workers on two cores: with torch's default of one thread
# per core in each worker, small-batch updates oversubscribe the CPU and slow down tenfold.
# OMP_NUM_THREADS fixes dynshift's own choice (dynshift.core.threads) to the same one thread.
os.environ["OMP_NUM_THREADS"] = "1"
torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("DYNSHIFT_CACHE", str(tmp_path_factory.mktemp("cache")))


@pytest.fixture
def minari_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fresh, empty Minari datasets folder for this test ($MINARI_DATASETS_PATH)."""
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root
