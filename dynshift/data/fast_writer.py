"""Minari's episode layout written with h5py's low-level calls (a third of Minari's cost).

Minari's own writer costs about 1.5 ms per episode in Python overhead; curated datasets are
made of tens of thousands of short segments, so `dynshift.data.minari_io.write_dataset` lets
Minari write the first episode (and with it the metadata and the layout) and appends the rest
here, in the same groups, attributes, datasets and dtypes. A test reads the result back with
Minari's own reader.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from minari.data_collector import EpisodeBuffer

from dynshift.core.transitions import Transitions

# Per-step infos: an (N, ...) array per transition, or a (before, after) pair of them for a
# value that belongs to observations (the simulator state), written like observations are.
StepInfos = Mapping[str, np.ndarray | tuple[np.ndarray, np.ndarray]]

# HDF5 caches the metadata of every object a file handle touched until it is closed (about
# 18 KB per episode group: 235 MB for 13k episodes); reopening bounds that.
EPISODES_PER_OPEN = 1000


def _reset_value(values: np.ndarray) -> np.ndarray:
    """What a per-step info holds at reset, before any transition: NaN, or False/0."""
    fill = np.nan if np.issubdtype(values.dtype, np.floating) else 0
    return np.full((1, *values.shape[1:]), fill, dtype=values.dtype)


def _episode_info(
    values: np.ndarray | tuple[np.ndarray, np.ndarray], start: int, end: int
) -> np.ndarray:
    if isinstance(values, tuple):
        before, after = values
        return np.concatenate([before[start:end], after[end - 1 : end]])
    return np.concatenate([_reset_value(values), values[start:end]])


def episode_arrays(
    data: Transitions, start: int, end: int, infos: StepInfos | None = None
) -> dict[str, Any]:
    """One episode in Minari's layout: T+1 observations, T of everything else.

    Minari keeps infos per observation (T+1 of them). A per-transition array puts the value of
    the transition that produced observation k at index k >= 1 and NaN (or 0 for integers and
    booleans) at index 0, the reset; a (before, after) pair gives every observation its own.
    """
    truncations = ~data.terminals[start:end]
    truncations[:-1] = False
    return {
        "observations": np.concatenate(
            [data.observations[start:end], data.next_observations[end - 1 : end]]
        ),
        "actions": data.actions[start:end],
        "rewards": np.asarray(data.rewards[start:end], dtype=np.float64),
        "terminations": data.terminals[start:end].copy(),
        "truncations": truncations,
        "infos": {k: _episode_info(v, start, end) for k, v in (infos or {}).items()},
    }


def to_buffers(
    data: Transitions, infos: StepInfos | None = None, limit: int | None = None
) -> list[EpisodeBuffer]:
    """`EpisodeBuffer`s of the first `limit` episodes (all by default), see `episode_arrays`."""
    buffers = []
    for i, (start, end) in enumerate(data.episode_bounds()[:limit]):
        ep = episode_arrays(data, start, end, infos)
        buffers.append(
            EpisodeBuffer(
                id=i,
                observations=ep["observations"],
                actions=ep["actions"],
                rewards=ep["rewards"].tolist(),
                terminations=ep["terminations"].tolist(),
                truncations=ep["truncations"].tolist(),
                infos=ep["infos"] or None,
            )
        )
    return buffers


def _put(group: h5py.h5g.GroupID, name: str, array: np.ndarray) -> None:
    """h5py's low-level dataset creation: a third less per-call cost than `create_dataset`."""
    array = np.ascontiguousarray(array)
    space = h5py.h5s.create_simple(array.shape)
    dataset = h5py.h5d.create(group, name.encode(), h5py.h5t.py_create(array.dtype), space)
    dataset.write(h5py.h5s.ALL, h5py.h5s.ALL, array)


def _group(parent: h5py.h5g.GroupID, name: str) -> h5py.h5g.GroupID:
    """Low-level group creation: under half the cost of `create_group`."""
    return h5py.h5g.create(parent, name.encode())


def _int_attribute(group: h5py.h5g.GroupID, name: str, value: int) -> None:
    """An int64 scalar attribute, as Minari writes `id` and `total_steps`."""
    array = np.array(value, dtype=np.int64)
    space = h5py.h5s.create(h5py.h5s.SCALAR)
    h5py.h5a.create(group, name.encode(), h5py.h5t.py_create(array.dtype), space).write(array)


def append_episodes(
    path: Path,
    data: Transitions,
    bounds: list[tuple[int, int]],
    first_id: int,
    infos: StepInfos | None = None,
) -> None:
    """Appends episodes to a Minari HDF5 file in the layout Minari wrote for episode 0."""
    with h5py.File(path, "r") as f:
        template = f["episode_0"]
        dtypes = {k: v.dtype for k, v in template.items() if isinstance(v, h5py.Dataset)}
        with_infos = "infos" in template
    for lo in range(0, len(bounds), EPISODES_PER_OPEN):
        with h5py.File(path, "a", track_order=True) as f:
            block = bounds[lo : lo + EPISODES_PER_OPEN]
            for i, (start, end) in enumerate(block, start=first_id + lo):
                ep = episode_arrays(data, start, end, infos)
                group = _group(f.id, f"episode_{i}")
                _int_attribute(group, "id", i)
                _int_attribute(group, "total_steps", end - start)
                for key, dtype in dtypes.items():
                    _put(group, key, ep[key].astype(dtype, copy=False))
                if with_infos:
                    info_group = _group(group, "infos")
                    for key, values in ep["infos"].items():
                        _put(info_group, key, values)
