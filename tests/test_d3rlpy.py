"""Curated datasets in d3rlpy: every kept transition reaches it, aligned.

The layout test runs everywhere; the d3rlpy tests need d3rlpy, which pins gymnasium 1.0.0 and
so lives in its own environment (`.ci/run` builds one and sets DYNSHIFT_REQUIRE_D3RLPY=1, which
turns a missing d3rlpy into a failure instead of a skip).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dynshift.data.minari_io import read_transitions
from dynshift.filtering.d3rlpy_io import d3rlpy_arrays, kept_transitions
from dynshift.filtering.filter import FilterConfig, filter_datasets
from dynshift.filtering.select import segments
from tests.helpers import random_data, write_random


def _d3rlpy() -> Any:
    if os.environ.get("DYNSHIFT_REQUIRE_D3RLPY"):
        import d3rlpy

        return d3rlpy
    return pytest.importorskip("d3rlpy")


def _rebuild(arrays: dict[str, np.ndarray]) -> list[tuple]:
    """d3rlpy's rule: episodes end at terminal or timeout rows; a cut episode of R rows gives
    R - 1 transitions (its last row is only a next state), a terminated one R."""
    ends = np.flatnonzero((arrays["terminals"] > 0) | (arrays["timeouts"] > 0))
    out, start = [], 0
    for end in ends:
        rows = range(start, end + 1)
        terminal = arrays["terminals"][end] > 0
        obs = arrays["observations"]
        for i in rows if terminal else rows[:-1]:
            nxt = np.zeros_like(obs[i]) if terminal and i == end else obs[i + 1]
            out.append((obs[i], arrays["actions"][i], arrays["rewards"][i], nxt))
        start = end + 1
    return out


def test_the_padded_layout_gives_back_every_transition() -> None:
    data = random_data(400, "hopper-mass")
    keep = np.random.default_rng(0).random(len(data)) < 0.3
    part, _ = segments(data, keep)
    rebuilt = _rebuild(d3rlpy_arrays(part))
    assert len(rebuilt) == len(part) == keep.sum()
    for i, (s, a, r, s2) in enumerate(rebuilt):
        np.testing.assert_array_equal(s, part.observations[i])
        np.testing.assert_array_equal(a, part.actions[i])
        assert r == np.float32(part.rewards[i])
        if not part.terminals[i]:
            np.testing.assert_array_equal(s2, part.next_observations[i])


@pytest.fixture
def curated(minari_root: Path) -> dict[str, str]:
    write_random("t/hopper/random-v0", "hopper", n=300, seed=1)
    write_random("t/hopper-mass/random-v0", "hopper-mass", n=1500, seed=2)
    out = {}
    for mode in ("segments", "annotate"):
        config = FilterConfig(
            "t/hopper-mass/random-v0", "t/hopper/random-v0", f"t/curated/{mode}-v0",
            scorer="random", mode=mode,
        )  # fmt: skip
        filter_datasets(config)
        out[mode] = config.output
    return out


def test_an_annotated_dataset_gives_the_kept_transitions_as_segments(curated: dict) -> None:
    import minari

    segmented = read_transitions(minari.load_dataset(curated["segments"]))
    annotated = kept_transitions(minari.load_dataset(curated["annotate"]))
    assert annotated.content_hash() == segmented.content_hash()


def test_d3rlpy_reads_every_curated_transition_aligned(curated: dict) -> None:
    d3rlpy = _d3rlpy()
    import minari

    from dynshift.filtering.d3rlpy_io import load_d3rlpy

    for mode, dataset_id in curated.items():
        kept = kept_transitions(minari.load_dataset(dataset_id))
        buffer, env = load_d3rlpy(dataset_id)
        assert buffer.transition_count == len(kept), mode
        assert env.spec.id == "Hopper-v5"
        i = 0
        for episode in buffer.episodes:
            for t in range(episode.transition_count):
                tr = buffer.transition_picker(episode, t)
                np.testing.assert_array_equal(tr.observation, kept.observations[i])
                np.testing.assert_array_equal(tr.action, kept.actions[i])
                assert float(tr.reward[0]) == pytest.approx(kept.rewards[i])
                assert bool(tr.terminal) == bool(kept.terminals[i])
                if not kept.terminals[i]:
                    np.testing.assert_array_equal(tr.next_observation, kept.next_observations[i])
                i += 1
        assert i == len(kept)
    if d3rlpy.__version__ == "2.8.1":  # why the loader exists (docs/loaders.md)
        from d3rlpy.datasets import get_minari

        theirs, _ = get_minari(curated["segments"])
        ours = minari.load_dataset(curated["segments"])
        assert theirs.transition_count < ours.total_steps
        second = list(ours.iterate_episodes())[1]
        assert not np.array_equal(theirs.episodes[1].observations[0], second.observations[0])
