"""Minari datasets from flat transition arrays, and back; subsets; D4RL-layout HDF5 exchange.

Writing needs no jax and no per-step collector: Minari's `create_dataset_from_buffers` writes
the first episode (and with it the metadata and the file layout), and `append_episodes` adds
the rest in the same layout with h5py's low-level calls, a third of Minari's per-episode cost.
Creation happens under a temporary datasets root beside the real one and the finished folder
is renamed into place, so an interrupted write never leaves a dataset or a corrupt file behind.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path
from typing import Any

import h5py
import minari
import numpy as np
from gymnasium.envs.registration import EnvSpec
from minari.data_collector import EpisodeBuffer
from minari.dataset.minari_dataset import parse_dataset_id
from minari.storage import get_dataset_path

from dynshift.errors import DynshiftError

_ID_RE = re.compile(r"^(?:[A-Za-z0-9_-]+/)*[A-Za-z0-9_-]+-v\d+$")
D4RL_KEYS = ("observations", "actions", "rewards", "terminals", "timeouts")
PROVENANCE_KEY = "dynshift"
# HDF5 caches the metadata of every object a file handle touched until it is closed (about
# 18 KB per episode group: 235 MB for 13k episodes); reopening bounds that.
_EPISODES_PER_OPEN = 1000


@dataclass(frozen=True)
class Transitions:
    """Flat transition arrays in episode order, the layout offline RL code trains on.

    Attributes:
        observations: (N, obs_dim) states s.
        actions: (N, act_dim) actions as the agent chose them (clean, before any action noise).
        rewards: (N,) rewards.
        next_observations: (N, obs_dim) states s'.
        terminals: (N,) True where the MDP ended (never set by a time limit).
        timeouts: (N,) True where the episode was cut without ending: a time limit or the end
            of the recorded data.
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    terminals: np.ndarray
    timeouts: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.observations)
        for name in ("actions", "rewards", "next_observations", "terminals", "timeouts"):
            if len(getattr(self, name)) != n:
                raise DynshiftError(
                    f"{name} has {len(getattr(self, name))} rows, observations has {n}"
                )

    def __len__(self) -> int:
        return len(self.observations)

    def episode_bounds(self) -> list[tuple[int, int]]:
        """[start, end) of each episode; the data's last step always ends one."""
        ends = np.flatnonzero(self.terminals | self.timeouts) + 1
        if len(self) and (len(ends) == 0 or ends[-1] != len(self)):
            ends = np.append(ends, len(self))
        starts = np.concatenate([[0], ends[:-1]])
        return list(zip(starts.tolist(), ends.tolist(), strict=True))

    def take(self, index: np.ndarray | slice) -> Transitions:
        return Transitions(*(np.asarray(getattr(self, f))[index].copy() for f in _FIELDS))

    def content_hash(self) -> str:
        """sha256 of the arrays, so a dataset's use elsewhere can name exactly what it read."""
        digest = hashlib.sha256()
        for name in _FIELDS:
            digest.update(np.ascontiguousarray(getattr(self, name)).tobytes())
        return digest.hexdigest()


_FIELDS = ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts")


def concatenate(parts: list[Transitions]) -> Transitions:
    return Transitions(*(np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS))


# --- ids and paths ------------------------------------------------------------------------


def validate_dataset_id(dataset_id: str) -> None:
    """Minari's id rules, checked up front so no work is wasted on an id it would reject."""
    if "." in dataset_id:
        raise DynshiftError(f"dataset id {dataset_id!r}: Minari ids cannot contain dots")
    try:
        parse_dataset_id(dataset_id)
        valid = _ID_RE.fullmatch(dataset_id) is not None
    except (ValueError, TypeError):  # Minari raises TypeError when -vN is missing
        valid = False
    if not valid:
        raise DynshiftError(
            f"dataset id {dataset_id!r} is malformed: use namespace/name-vN, "
            "e.g. dynshift/hopper-morph/replay-v0 (letters, digits, '_' and '-', and -vN)"
        )


def dataset_exists(dataset_id: str) -> bool:
    return (get_dataset_path() / dataset_id).exists()


def check_new_dataset(dataset_id: str, force: bool) -> None:
    """Fails before any work when `dataset_id` is invalid or taken (without `force`)."""
    validate_dataset_id(dataset_id)
    if dataset_exists(dataset_id) and not force:
        raise DynshiftError(f"dataset {dataset_id!r} exists; pass --force to replace it")


def load(dataset_id: str) -> minari.MinariDataset:
    """A local dataset, or an error naming the local ones."""
    validate_dataset_id(dataset_id)
    if not dataset_exists(dataset_id):
        local = sorted(minari.list_local_datasets()) or ["(none)"]
        raise DynshiftError(
            f"no local dataset {dataset_id!r} under {get_dataset_path()}; local: {', '.join(local)}"
        )
    return minari.load_dataset(dataset_id)


@contextlib.contextmanager
def _datasets_root(path: Path) -> Iterator[None]:
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield
    finally:
        if old is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


# --- writing ------------------------------------------------------------------------------


def _reset_value(values: np.ndarray) -> np.ndarray:
    """What a per-step info holds at reset, before any transition: NaN, or False/0."""
    fill = np.nan if np.issubdtype(values.dtype, np.floating) else 0
    return np.full((1, *values.shape[1:]), fill, dtype=values.dtype)


def episode_arrays(
    data: Transitions, start: int, end: int, infos: dict[str, np.ndarray] | None = None
) -> dict[str, Any]:
    """One episode in Minari's layout: T+1 observations, T of everything else.

    `infos` are per-transition arrays; Minari keeps infos per observation (T+1 of them), so
    index k >= 1 holds the value of the transition that produced observation k, and index 0
    (the reset) holds NaN (or 0 for integers and booleans).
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
        "infos": {
            k: np.concatenate([_reset_value(v), v[start:end]]) for k, v in (infos or {}).items()
        },
    }


def to_buffers(
    data: Transitions, infos: dict[str, np.ndarray] | None = None, limit: int | None = None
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


def _put(group: h5py.Group, name: str, array: np.ndarray) -> None:
    """h5py's low-level dataset creation: a third less per-call cost than `create_dataset`."""
    array = np.ascontiguousarray(array)
    space = h5py.h5s.create_simple(array.shape)
    dataset = h5py.h5d.create(group.id, name.encode(), h5py.h5t.py_create(array.dtype), space)
    dataset.write(h5py.h5s.ALL, h5py.h5s.ALL, array)


def append_episodes(
    path: Path,
    data: Transitions,
    bounds: list[tuple[int, int]],
    first_id: int,
    infos: dict[str, np.ndarray] | None = None,
) -> None:
    """Appends episodes to a Minari HDF5 file in the layout Minari wrote for episode 0.

    Minari's own writer costs about 1.5 ms per episode in Python overhead; this writes the same
    groups, attributes, datasets and dtypes at about a third of that, which matters for curated
    datasets made of tens of thousands of short segments. A test reads the result back with
    Minari's own reader.
    """
    with h5py.File(path, "r") as f:
        template = f["episode_0"]
        dtypes = {k: v.dtype for k, v in template.items() if isinstance(v, h5py.Dataset)}
        with_infos = "infos" in template
    for lo in range(0, len(bounds), _EPISODES_PER_OPEN):
        with h5py.File(path, "a", track_order=True) as f:
            block = bounds[lo : lo + _EPISODES_PER_OPEN]
            for i, (start, end) in enumerate(block, start=first_id + lo):
                ep = episode_arrays(data, start, end, infos)
                group = f.create_group(f"episode_{i}")
                group.attrs["id"] = i
                group.attrs["total_steps"] = end - start
                for key, dtype in dtypes.items():
                    _put(group, key, ep[key].astype(dtype, copy=False))
                if with_infos:
                    info_group = group.create_group("infos")
                    for key, values in ep["infos"].items():
                        _put(info_group, key, values)


@dataclass(frozen=True)
class DatasetInfo:
    """What Minari's metadata holds besides the data, written into every dataset.

    Attributes:
        env_spec: The env that generated the data (portable: dynshift ids hold no paths).
        eval_env_spec: The target env (stock dynamics) that policies are scored in.
        ref_min_score: Return of a random policy in the target env.
        ref_max_score: The expert reference return in the target env.
        description: What the dataset is, for a stranger.
        provenance: Everything needed to rebuild it (spec, config, seeds, versions, sources).
        algorithm_name: What produced the actions.
        author: Who made it ($DYNSHIFT_AUTHOR).
        author_email: A contact ($DYNSHIFT_AUTHOR_EMAIL); Minari warns when there is none.
        code_permalink: The code that made it ($DYNSHIFT_CODE_PERMALINK, else the package
            version, until the project has a public repository to point at).
    """

    env_spec: EnvSpec
    eval_env_spec: EnvSpec
    ref_min_score: float
    ref_max_score: float
    description: str
    provenance: dict[str, Any]
    algorithm_name: str = "sb3/SAC"
    author: str = field(default_factory=lambda: os.environ.get("DYNSHIFT_AUTHOR", "dynshift"))
    author_email: str | None = field(
        default_factory=lambda: os.environ.get("DYNSHIFT_AUTHOR_EMAIL") or None
    )
    code_permalink: str = field(
        default_factory=lambda: os.environ.get(
            "DYNSHIFT_CODE_PERMALINK", f"dynshift=={version('dynshift')} (pip)"
        )
    )


REQUIREMENTS = ["dynshift", "mujoco", "gymnasium[mujoco]>=1.0"]


def versions() -> dict[str, str]:
    names = ("dynshift", "mujoco", "gymnasium", "minari", "stable_baselines3", "torch", "numpy")
    return {n: version(n.replace("_", "-")) for n in names}


def write_dataset(
    dataset_id: str,
    data: Transitions,
    info: DatasetInfo,
    force: bool = False,
    step_infos: dict[str, np.ndarray] | None = None,
) -> minari.MinariDataset:
    """Writes `data` as a Minari dataset, atomically (see module doc).

    Args:
        dataset_id: The Minari id.
        data: The transitions.
        info: Metadata and provenance.
        force: Replace an existing dataset of that id.
        step_infos: Per-transition arrays stored in the episodes' infos (see `to_buffers`).
    """
    check_new_dataset(dataset_id, force)
    if len(data) == 0:
        raise DynshiftError(f"refusing to write dataset {dataset_id!r} with no transitions")
    root = get_dataset_path().resolve()  # Minari mishandles a relative datasets path
    _remove_stale_temp_dirs(root)
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".dynshift-tmp-{os.getpid()}-"))
    try:
        with _datasets_root(tmp):
            dataset = minari.create_dataset_from_buffers(
                dataset_id=dataset_id,
                buffer=to_buffers(data, step_infos, limit=1),  # Minari writes the layout
                env=info.env_spec,
                eval_env=info.eval_env_spec,
                algorithm_name=info.algorithm_name,
                author=info.author,
                author_email=info.author_email,
                code_permalink=info.code_permalink,
                ref_min_score=info.ref_min_score,
                ref_max_score=info.ref_max_score,
                description=info.description,
                requirements=REQUIREMENTS,
                data_format="hdf5",
            )
            bounds = data.episode_bounds()
            h5_path = Path(dataset.storage.data_path) / "main_data.hdf5"
            append_episodes(h5_path, data, bounds[1:], first_id=1, infos=step_infos)
            dataset.storage.update_metadata(
                {"total_steps": len(data), "total_episodes": len(bounds)}
            )
            dataset.storage.update_metadata({"dataset_size": dataset.storage.get_size()})
            provenance = {**info.provenance, "content_sha256": data.content_hash()}
            provenance.setdefault("versions", versions())
            dataset.storage.update_metadata({PROVENANCE_KEY: json.dumps(provenance)})
        final = root / dataset_id
        final.parent.mkdir(parents=True, exist_ok=True)
        if final.exists():
            final.rename(tmp / "replaced")
        (tmp / dataset_id).rename(final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return minari.load_dataset(dataset_id)


def _remove_stale_temp_dirs(root: Path) -> None:
    """Deletes temp folders of writers that were killed (their process no longer exists)."""
    for folder in root.glob(".dynshift-tmp-*"):
        try:
            pid = int(folder.name.split("-")[2])
            os.kill(pid, 0)
        except (ValueError, IndexError, ProcessLookupError):
            shutil.rmtree(folder, ignore_errors=True)
        except PermissionError:
            continue  # another user's live process


# --- reading ------------------------------------------------------------------------------


def _episodes(dataset: minari.MinariDataset) -> Iterator[dict[str, Any]]:
    """Episodes as dicts of arrays; straight from the HDF5 file when there is one (Minari's
    `iterate_episodes` costs about 10 ms per episode in decoding)."""
    path = Path(dataset.storage.data_path) / "main_data.hdf5"
    if not path.exists():
        for ep in dataset.iterate_episodes():
            yield {
                "observations": ep.observations,
                "actions": ep.actions,
                "rewards": ep.rewards,
                "terminations": ep.terminations,
                "truncations": ep.truncations,
                "infos": ep.infos,
            }
        return
    indices = dataset.episode_indices
    for lo in range(0, len(indices), _EPISODES_PER_OPEN):
        with h5py.File(path, "r") as f:
            for i in indices[lo : lo + _EPISODES_PER_OPEN]:
                group = f[f"episode_{i}"]
                ep = {k: v[()] for k, v in group.items() if isinstance(v, h5py.Dataset)}
                infos = group.get("infos")
                ep["infos"] = {k: v[()] for k, v in infos.items()} if infos is not None else {}
                yield ep


def read_transitions(dataset: minari.MinariDataset) -> Transitions:
    """The flat arrays of a dataset; episode ends become terminals or timeouts.

    The arrays are allocated once at their final size and filled episode by episode, so
    reading never holds the data twice (peak memory matters for 1e6-transition sources).
    """
    n = int(dataset.total_steps)
    if n == 0:
        raise DynshiftError(f"dataset {dataset.spec.dataset_id!r} has no episodes")
    obs_shape = dataset.observation_space.shape
    out: Transitions | None = None
    at = 0
    for ep in _episodes(dataset):
        obs, actions = np.asarray(ep["observations"]), np.asarray(ep["actions"])
        if out is None:
            out = Transitions(
                np.empty((n, *obs_shape), obs.dtype),
                np.empty((n, *actions.shape[1:]), actions.dtype),
                np.empty(n),
                np.empty((n, *obs_shape), obs.dtype),
                np.zeros(n, dtype=bool),
                np.zeros(n, dtype=bool),
            )
        k = len(actions)
        rows = slice(at, at + k)
        out.observations[rows], out.next_observations[rows] = obs[:k], obs[1 : k + 1]
        out.actions[rows], out.rewards[rows] = actions, ep["rewards"]
        out.terminals[rows] = ep["terminations"]
        out.timeouts[rows] = ep["truncations"]
        out.timeouts[at + k - 1] = not out.terminals[at + k - 1]  # every episode ends somehow
        at += k
    assert out is not None and at == n, f"metadata says {n} steps, episodes hold {at}"
    return out


def eval_env_spec(dataset: minari.MinariDataset) -> EnvSpec | None:
    """The target env a dataset's policies are scored in (Minari stores it as JSON)."""
    text = dataset.storage.metadata.get("eval_env_spec")
    return EnvSpec.from_json(text) if text else None


def read_step_info(dataset: minari.MinariDataset, key: str) -> np.ndarray:
    """A per-transition info array written by `write_dataset(step_infos=...)`, flattened."""
    parts = []
    for ep in _episodes(dataset):
        if key not in ep["infos"]:
            raise DynshiftError(f"dataset {dataset.spec.dataset_id!r} has no per-step {key!r}")
        parts.append(np.asarray(ep["infos"][key])[1:])
    return np.concatenate(parts)


def provenance(dataset: minari.MinariDataset) -> dict[str, Any]:
    raw = dataset.storage.metadata.get(PROVENANCE_KEY)
    return json.loads(raw) if raw else {}


def normalised_score(returns: np.ndarray, ref_min: float, ref_max: float) -> np.ndarray:
    """D4RL's score: 100 * (R - R_random) / (R_expert - R_random)."""
    return 100.0 * (np.asarray(returns) - ref_min) / (ref_max - ref_min)


def summary(dataset_id: str) -> dict[str, Any]:
    """Size, episodes, return statistics (raw and normalised), shift and provenance."""
    dataset = load(dataset_id)
    meta = dataset.storage.metadata
    env_spec, eval_spec = dataset.spec.env_spec, eval_env_spec(dataset)
    returns = np.array([float(np.sum(ep.rewards)) for ep in dataset.iterate_episodes()])
    stats = {
        "mean": returns.mean(),
        "std": returns.std(),
        "min": returns.min(),
        "max": returns.max(),
    }
    result: dict[str, Any] = {
        "dataset_id": dataset_id,
        "total_steps": int(meta["total_steps"]),
        "total_episodes": int(meta["total_episodes"]),
        "return": {k: float(v) for k, v in stats.items()},
        "env": env_spec.id if env_spec else None,
        "shift": (env_spec.kwargs or {}).get("shift") if env_spec else None,
        "eval_env": eval_spec.id if eval_spec else None,
        "ref_min_score": meta.get("ref_min_score"),
        "ref_max_score": meta.get("ref_max_score"),
        "provenance": provenance(dataset),
    }
    if meta.get("ref_min_score") is not None and meta.get("ref_max_score") is not None:
        scores = normalised_score(returns, meta["ref_min_score"], meta["ref_max_score"])
        result["normalised_return"] = {"mean": float(scores.mean()), "std": float(scores.std())}
    return result


# --- subsets ------------------------------------------------------------------------------


def head(data: Transitions, n: int) -> Transitions:
    """The first `n` transitions; a cut episode ends as a timeout, never a terminal."""
    part = data.take(slice(0, n))
    if n < len(data) and not part.terminals[-1]:
        part.timeouts[-1] = True
    return part


def subset(data: Transitions, n: int, head_tail: bool = False) -> Transitions:
    """The paper's reduced target data: the first `n` transitions, or first and last `n`.

    For medium-expert (medium data first, expert last) `head_tail` keeps both halves' start.
    """
    if n <= 0:
        raise DynshiftError(f"a subset needs at least 1 transition, got {n}")
    if n >= len(data) or (head_tail and 2 * n >= len(data)):
        raise DynshiftError(f"the dataset has only {len(data)} transitions, asked for more")
    if not head_tail:
        return head(data, n)
    tail = data.take(slice(len(data) - n, len(data)))
    return concatenate([head(data, n), tail])


def subset_dataset(
    dataset_id: str,
    new_id: str,
    transitions: int | None = None,
    fraction: float | None = None,
    head_tail: bool = False,
    force: bool = False,
) -> minari.MinariDataset:
    """Writes `subset` of a dataset as `new_id`, with the source's metadata and provenance."""
    if (fraction is None) == (transitions is None):
        raise DynshiftError("give exactly one of --fraction F or --transitions N")
    if fraction is not None and not 0 < fraction < 1:
        raise DynshiftError(f"--fraction must be in (0, 1), got {fraction}")
    check_new_dataset(new_id, force)
    source = load(dataset_id)
    data = read_transitions(source)
    n = transitions if transitions is not None else round(fraction * len(data))
    part = subset(data, n, head_tail=head_tail)
    meta = source.storage.metadata
    info = DatasetInfo(
        env_spec=source.spec.env_spec,
        eval_env_spec=eval_env_spec(source),
        ref_min_score=meta["ref_min_score"],
        ref_max_score=meta["ref_max_score"],
        description=f"{'First and last' if head_tail else 'First'} {n} transitions of "
        f"{dataset_id}.",
        provenance={
            **provenance(source),
            "subset_of": dataset_id,
            "source_content_sha256": data.content_hash(),
            "transitions": n,
            "head_tail": head_tail,
        },
        algorithm_name=meta.get("algorithm_name", "unknown"),
    )
    return write_dataset(new_id, part, info, force=force)


# --- D4RL-layout HDF5 ---------------------------------------------------------------------


def import_d4rl(path: Path) -> tuple[Transitions, int]:
    """Reads D4RL-layout HDF5; returns the transitions and how many steps were dropped.

    Without `next_observations`, s' is the next row within an episode and each episode's last
    step has none, so it is dropped (as D4RL's own `qlearning_dataset` does).
    """
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise DynshiftError(f"cannot read {path} as HDF5: {exc}") from None
    with f:
        missing = [k for k in D4RL_KEYS if k not in f]
        if missing:
            raise DynshiftError(f"{path}: missing key(s) {', '.join(missing)}; need {D4RL_KEYS}")
        arrays = {k: f[k][()] for k in (*D4RL_KEYS, "next_observations") if k in f}
    n = len(arrays["observations"])
    for key, value in arrays.items():
        if len(value) != n:
            raise DynshiftError(f"{path}: {key} has {len(value)} rows, observations has {n}")
    terminals = arrays["terminals"].astype(bool).reshape(-1)
    timeouts = arrays["timeouts"].astype(bool).reshape(-1) & ~terminals
    obs = arrays["observations"]
    if "next_observations" in arrays:
        next_obs, keep = arrays["next_observations"], np.ones(n, dtype=bool)
    else:
        # s' is the next row only inside an episode; an episode's last step has no s'.
        next_obs = np.concatenate([obs[1:], obs[-1:]])
        keep = ~(terminals | timeouts)
        keep[-1] = False
    rewards = arrays["rewards"].reshape(-1)
    data = Transitions(obs, arrays["actions"], rewards, next_obs, terminals, timeouts)
    if keep.all():
        return data, 0
    kept = data.take(keep)
    followed_by_drop = np.append(~keep[1:], True)[keep]
    kept.timeouts[followed_by_drop & ~kept.terminals] = True
    return kept, int((~keep).sum())


def import_dataset(
    path: Path,
    dataset_id: str,
    env_spec: EnvSpec,
    eval_env: EnvSpec,
    ref_scores: tuple[float, float],
    ref_source: str,
    force: bool = False,
) -> tuple[minari.MinariDataset, int]:
    """D4RL-layout HDF5 as a Minari dataset; returns it and the number of dropped steps.

    Args:
        path: The HDF5 file.
        dataset_id: The new Minari id.
        env_spec: The env that generated the data.
        eval_env: The target env.
        ref_scores: (random, expert) reference returns of the target env.
        ref_source: Where the reference returns come from, for the provenance.
        force: Replace an existing dataset of that id.
    """
    check_new_dataset(dataset_id, force)
    data, dropped = import_d4rl(path)
    info = DatasetInfo(
        env_spec=env_spec,
        eval_env_spec=eval_env,
        ref_min_score=ref_scores[0],
        ref_max_score=ref_scores[1],
        description=f"Imported from {Path(path).name} (D4RL layout).",
        provenance={
            "imported_from": Path(path).name,
            "dropped_steps_without_next_obs": dropped,
            "reference_scores": ref_source,
        },
        algorithm_name="imported",
    )
    return write_dataset(dataset_id, data, info, force=force), dropped


def export_d4rl(data: Transitions, path: Path) -> None:
    """Writes the layout other offline-RL codebases read (observations, ..., timeouts)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with h5py.File(tmp, "w") as f:
        f["observations"] = data.observations.astype(np.float32)
        f["actions"] = data.actions.astype(np.float32)
        f["rewards"] = data.rewards.astype(np.float32)
        f["next_observations"] = data.next_observations.astype(np.float32)
        f["terminals"] = data.terminals
        f["timeouts"] = data.timeouts
    os.replace(tmp, path)
