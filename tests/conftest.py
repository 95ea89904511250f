"""Shared fixtures: every test gets its own XML cache, so no test depends on another's files."""

from __future__ import annotations

import pytest
import torch

# The suite runs as two pytest-xdist workers on two cores: with torch's default of one thread
# per core in each worker, small-batch updates oversubscribe the CPU and slow down tenfold.
torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("DYNSHIFT_CACHE", str(tmp_path_factory.mktemp("cache")))
