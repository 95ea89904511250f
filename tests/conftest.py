"""Shared fixtures: every test gets its own XML cache, so no test depends on another's files."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("DYNSHIFT_CACHE", str(tmp_path_factory.mktemp("cache")))
