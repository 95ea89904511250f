"""Minari datasets from flat transition arrays, and back: ids, metadata, provenance.

Writing needs no jax and no per-step collector: Minari's `create_dataset_from_buffers` writes
the first episode (and with it the metadata and the file layout), and
`dynshift.data.fast_writer.append_episodes` adds the rest in the same layout. Creation happens
under a temporary datasets root beside the real one and the finished folder is renamed into
place, so an interrupted write never leaves a dataset or a corrupt file behind.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import tempfile
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path
from typing import Any

import h5py
import minari
import numpy as np
from gymnasium.envs.registration import EnvSpec
from minari.dataset.minari_dataset import parse_dataset_id
from minari.storage import get_dataset_path

from dynshift.core.binary import check_stored, refuse_links
from dynshift.core.documents import parse_json
from dynshift.core.errors import DynshiftError
from dynshift.core.files import (
    check_path_fits,
    check_replaceable,
    clipped,
    read_bounded,
    swap_dir,
    write_marker,
)
from dynshift.core.provenance import machine, source_revision
from dynshift.core.transitions import Transitions
from dynshift.data.fast_writer import EPISODES_PER_OPEN, StepInfos, append_episodes, to_buffers
from dynshift.data.sim_state import STATE_KEY, SimStates

DATASET_KIND = "dataset"  # its folder's marker (`dynshift.core.files.write_marker`)
_ID_RE = re.compile(r"^(?:[A-Za-z0-9_-]+/)+[A-Za-z0-9_-]+-v\d+$")  # a namespace, as Minari's hub
PROVENANCE_KEY = "dynshift"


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
    if dataset_id != dataset_id.lower():
        raise DynshiftError(
            f"dataset id {dataset_id!r}: use lowercase, as Minari's ids do (ids that differ "
            f"only in case would share a folder on a case-insensitive disk): {dataset_id.lower()}"
        )


def check_dataset_path(root: Path, dataset_id: str, what: str) -> None:
    """The id's folders and files fit the file system's limits under `root`, as `write_dataset`
    makes them: under a temp root beside the datasets, then moved into place."""
    temp = Path(root) / ".dynshift-tmp-0000000-00000000" / dataset_id
    check_path_fits(temp, what, extra="/replaced/data/main_data.hdf5")


def dataset_exists(dataset_id: str) -> bool:
    """Whether a local dataset of that id exists (under $MINARI_DATASETS_PATH)."""
    return (get_dataset_path() / dataset_id).exists()


def check_new_dataset(dataset_id: str, force: bool) -> None:
    """Fails before any work when `dataset_id` is invalid or taken (without `force`)."""
    validate_dataset_id(dataset_id)
    check_dataset_path(get_dataset_path(), dataset_id, f"dataset id {clipped(dataset_id)}")
    if dataset_exists(dataset_id) and not force:
        raise DynshiftError(f"dataset {dataset_id!r} exists; pass --force to replace it")
    check_replaceable(get_dataset_path() / dataset_id, force)


def load(dataset_id: str) -> minari.MinariDataset:
    """A local dataset, or an error naming the local ones."""
    validate_dataset_id(dataset_id)
    if not dataset_exists(dataset_id):
        with warnings.catch_warnings():  # Minari warns of each misconfigured dataset it skips
            warnings.simplefilter("ignore")
            local = sorted(minari.list_local_datasets()) or ["(none)"]
        raise DynshiftError(
            f"no local dataset {dataset_id!r} under {get_dataset_path()}; local: {', '.join(local)}"
        )
    _check_folder(dataset_id)
    try:
        return minari.load_dataset(dataset_id)
    # a damaged folder or metadata (Minari asserts, indexes and recurses into what it reads)
    except (
        OSError,
        ValueError,
        KeyError,
        TypeError,
        AttributeError,
        AssertionError,
        RecursionError,
    ) as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise DynshiftError(f"cannot read dataset {dataset_id!r}: {reason}") from None


MAX_METADATA_BYTES = 16 * 2**20  # a curated dataset's metadata takes about 11 KB
METADATA_FIELDS = {"dataset_id": str, "total_steps": int, "total_episodes": int}
METADATA_FIELDS |= {"observation_space": str, "action_space": str, "data_format": str}


def _check_folder(dataset_id: str) -> None:
    """Refuses a dataset folder whose metadata is not the object Minari reads, or whose data
    file is missing, before Minari reads it (its reader asserts and recurses unchecked)."""
    data = get_dataset_path() / dataset_id / "data"
    where = f"cannot read dataset {dataset_id!r}"
    try:
        text = read_bounded(data / "metadata.json", MAX_METADATA_BYTES, "its metadata")
        metadata = parse_json(text, "its metadata.json")
    except DynshiftError as exc:
        raise DynshiftError(f"{where}: {exc}") from None
    if not isinstance(metadata, dict):
        raise DynshiftError(f"{where}: its metadata.json holds a {type(metadata).__name__}")
    wrong = [k for k, kind in METADATA_FIELDS.items() if not isinstance(metadata.get(k), kind)]
    if wrong:
        raise DynshiftError(f"{where}: its metadata.json lacks {', '.join(wrong)}")
    if metadata["data_format"] == "hdf5" and not (data / "main_data.hdf5").is_file():
        raise DynshiftError(f"{where}: its data/main_data.hdf5 is missing")


@contextlib.contextmanager
def datasets_root(path: Path, remote: str | None = None) -> Iterator[None]:
    """Minari's datasets folder (and its remote, if given) set for a block, then restored."""
    values = {"MINARI_DATASETS_PATH": str(path)}
    if remote is not None:
        values["MINARI_REMOTE"] = remote
    old = {key: os.environ.get(key) for key in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for key, value in old.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


# --- writing ------------------------------------------------------------------------------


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

    env_spec: EnvSpec | None
    eval_env_spec: EnvSpec | None
    ref_min_score: float | None
    ref_max_score: float | None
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


def derived_info(
    source: minari.MinariDataset, description: str, provenance: dict[str, Any]
) -> DatasetInfo:
    """The metadata of a dataset made from `source` (a subset, a curated dataset).

    Env, eval env, reference scores and algorithm are the source's: the transitions are a
    selection of its own.
    """
    meta = source.storage.metadata
    return DatasetInfo(
        env_spec=source.spec.env_spec,
        eval_env_spec=eval_env_spec(source),
        ref_min_score=meta.get("ref_min_score"),
        ref_max_score=meta.get("ref_max_score"),
        description=description,
        provenance=provenance,
        algorithm_name=meta.get("algorithm_name", "unknown"),
    )


REQUIREMENTS = ["dynshift", "mujoco", "gymnasium[mujoco]>=1.0"]


def versions() -> dict[str, str]:
    """The versions of the packages that shape a dataset, and dynshift's commit if known."""
    names = ("dynshift", "mujoco", "gymnasium", "minari", "stable_baselines3", "torch", "numpy")
    found = {n: version(n.replace("_", "-")) for n in names}
    if revision := source_revision():
        found["dynshift_commit"] = revision
    return found


def write_dataset(
    dataset_id: str,
    data: Transitions,
    info: DatasetInfo,
    force: bool = False,
    step_infos: StepInfos | None = None,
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
    non_finite = data.non_finite() + [
        key for key, value in (step_infos or {}).items() if not _finite(value)
    ]
    if non_finite:
        raise DynshiftError(
            f"refusing to write dataset {dataset_id!r}: its {', '.join(non_finite)} hold NaN "
            "or infinity (a diverged simulation or policy)"
        )
    root = get_dataset_path().resolve()  # Minari mishandles a relative datasets path
    _remove_stale_temp_dirs(root)
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".dynshift-tmp-{os.getpid()}-"))
    try:
        with datasets_root(tmp), warnings.catch_warnings():
            # Minari warns of every dataset without a contact, in the middle of a command's
            # output; a contact is set by $DYNSHIFT_AUTHOR_EMAIL (`DatasetInfo`)
            warnings.filterwarnings("ignore", message="`author_email` is set to None")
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
            provenance.setdefault("machine", machine())
            dataset.storage.update_metadata({PROVENANCE_KEY: json.dumps(provenance)})
        write_marker(tmp / dataset_id, DATASET_KIND)
        swap_dir(tmp / dataset_id, root / dataset_id, tmp / "replaced")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return minari.load_dataset(dataset_id)


def _finite(value: np.ndarray | tuple[np.ndarray, np.ndarray]) -> bool:
    parts = value if isinstance(value, tuple) else (value,)
    return all(np.isfinite(p).all() for p in parts if np.asarray(p).dtype.kind == "f")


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


GAP_KEY = "dynamics_gap"  # the ground-truth label `Transitions.gaps` is read from


def _episodes(
    dataset: minari.MinariDataset, info_keys: tuple[str, ...] | None = None
) -> Iterator[dict[str, Any]]:
    """Episodes as dicts of arrays; straight from the HDF5 file when there is one (Minari's
    `iterate_episodes` costs about 10 ms per episode in decoding). `info_keys` limits the
    infos read (None: all)."""
    path = Path(dataset.storage.data_path) / "main_data.hdf5"
    if not path.exists():
        for ep in dataset.iterate_episodes():
            yield {
                "observations": ep.observations,
                "actions": ep.actions,
                "rewards": ep.rewards,
                "terminations": ep.terminations,
                "truncations": ep.truncations,
                "infos": {
                    k: np.asarray(v)
                    for k, v in (ep.infos or {}).items()
                    if info_keys is None or k in info_keys
                },
            }
        return
    indices = dataset.episode_indices
    where = f"dataset {dataset.spec.dataset_id!r}"
    for lo in range(0, len(indices), EPISODES_PER_OPEN):
        with h5py.File(path, "r") as f:
            if lo == 0:
                refuse_links(f, where)
            for i in indices[lo : lo + EPISODES_PER_OPEN]:
                name = f"episode_{i}"
                arrays: dict[str, Any] = {
                    k: _read(f.id, f"{name}/{k}", where) for k in EPISODE_KEYS
                }
                keys = _info_keys(f, f"{name}/infos", info_keys)
                arrays["infos"] = {k: _read(f.id, f"{name}/infos/{k}", where) for k in keys}
                yield arrays


EPISODE_KEYS = ("observations", "actions", "rewards", "terminations", "truncations")


def _info_keys(f: h5py.File, infos: str, wanted: tuple[str, ...] | None) -> tuple[str, ...]:
    """The infos of an episode to read: all of them, or those of `wanted` it has."""
    if not f.id.links.exists(infos.encode()):
        return ()
    if wanted is None:
        return tuple(f[infos])
    return tuple(k for k in wanted if f.id.links.exists(f"{infos}/{k}".encode()))


def _read(file: h5py.h5f.FileID, path: str, where: str) -> np.ndarray:
    """One dataset by path with h5py's low-level calls (2.5x less per-call cost than
    ``group[key][()]``, which matters for files of tens of thousands of episodes), checked
    from its header first (`core.binary`)."""
    dataset = h5py.h5d.open(file, path.encode())
    shape, dtype = check_stored(dataset, path, where)
    out = np.empty(shape, dtype=dtype)
    dataset.read(h5py.h5s.ALL, h5py.h5s.ALL, out)
    return out


def read_transitions(dataset: minari.MinariDataset) -> Transitions:
    """The flat arrays of a dataset; episode ends become terminals or timeouts.

    The arrays are allocated once at their final size and filled episode by episode, so
    reading never holds the data twice (peak memory matters for 1e6-transition sources).

    Raises:
        DynshiftError: for a damaged file (a group where an array belongs, text rewards,
            episodes that disagree with the metadata), naming the dataset.
    """
    try:
        return _read_transitions(dataset)
    except (KeyError, ValueError, TypeError, OSError, AttributeError) as exc:
        if isinstance(exc, DynshiftError):
            raise
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise DynshiftError(f"dataset {dataset.spec.dataset_id!r} is damaged: {reason}") from None


def _read_transitions(dataset: minari.MinariDataset) -> Transitions:
    n = int(dataset.total_steps)
    if n == 0:
        raise DynshiftError(f"dataset {dataset.spec.dataset_id!r} has no episodes")
    obs_shape = dataset.observation_space.shape
    out: Transitions | None = None
    at = 0
    gaps: list[np.ndarray] = []
    for ep in _episodes(dataset, info_keys=(GAP_KEY,)):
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
        if GAP_KEY in ep["infos"]:
            gaps.append(ep["infos"][GAP_KEY][1:])
        at += k
    if out is None or at != n:
        raise ValueError(f"its metadata says {n} steps, its episodes hold {at}")
    labelled = len(gaps) == len(dataset.episode_indices)
    return out.with_gaps(np.concatenate(gaps).astype(np.float64) if labelled else None)


def read_step_info(dataset: minari.MinariDataset, key: str) -> np.ndarray | None:
    """A per-step info of every transition (stored per observation: the first is dropped),
    or None when an episode lacks it."""
    parts = []
    for ep in _episodes(dataset, info_keys=(key,)):
        if key not in ep["infos"]:
            return None
        parts.append(np.asarray(ep["infos"][key])[1:])
    return np.concatenate(parts)


def read_sim_states(dataset: minari.MinariDataset) -> SimStates:
    """The MuJoCo state before and after every transition (`dynshift.data.sim_state`)."""
    before, after = [], []
    for ep in _episodes(dataset, info_keys=(STATE_KEY,)):
        if STATE_KEY not in ep["infos"]:
            raise DynshiftError(
                f"dataset {dataset.spec.dataset_id!r} has no recorded simulator state "
                f"(infos/{STATE_KEY}); collect it again with this dynshift to label it"
            )
        states = ep["infos"][STATE_KEY]
        before.append(states[:-1])
        after.append(states[1:])
    return SimStates(np.concatenate(before), np.concatenate(after))


def eval_env_spec(dataset: minari.MinariDataset) -> EnvSpec | None:
    """The target env a dataset's policies are scored in (Minari stores it as JSON)."""
    text = dataset.storage.metadata.get("eval_env_spec")
    return EnvSpec.from_json(text) if text else None


def provenance(dataset: minari.MinariDataset) -> dict[str, Any]:
    """What dynshift recorded about how `dataset` was made ({} for a foreign dataset)."""
    raw = dataset.storage.metadata.get(PROVENANCE_KEY)
    if not raw:
        return {}
    # a dataset someone sent is untrusted input too: bounded like a recipe (core.documents)
    return parse_json(raw.encode(), f"dataset {dataset.spec.dataset_id!r}'s provenance")


def normalised_score(returns: np.ndarray, ref_min: float, ref_max: float) -> np.ndarray:
    """D4RL's score: 100 * (R - R_random) / (R_expert - R_random)."""
    return 100.0 * (np.asarray(returns) - ref_min) / (ref_max - ref_min)


def summary(dataset_id: str) -> dict[str, Any]:
    """Size, episodes, return statistics (raw and normalised), shift and provenance."""
    dataset = load(dataset_id)
    meta = dataset.storage.metadata
    env_spec, eval_spec = dataset.spec.env_spec, eval_env_spec(dataset)
    returns = read_transitions(dataset).episode_returns()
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
        result["normalised_return"] = {
            "mean": float(scores.mean()),
            "std": float(scores.std()),
            "reference": "the dataset's own: "
            + str(result["provenance"].get("ref_max_source") or "as its metadata gives it"),
        }
    d4rl = d4rl_score(returns, eval_spec.id if eval_spec else None)
    if d4rl is not None:
        result["d4rl_score"] = d4rl
    return result


def d4rl_score(returns: np.ndarray, eval_env: str | None) -> dict[str, Any] | None:
    """The returns on D4RL's scale (its random and expert returns of the gym v2 envs), the
    scale the field's tables use; None for a target that is no base env's stock one."""
    from dynshift.envs.base import BASE_ENVS

    base = next((b for b in BASE_ENVS.values() if b.gym_id == eval_env), None)
    if base is None:
        return None
    scores = normalised_score(returns, base.d4rl_random, base.d4rl_expert)
    return {
        "mean": float(scores.mean()),
        "std": float(scores.std()),
        "ref_min_score": base.d4rl_random,
        "ref_max_score": base.d4rl_expert,
        "reference": f"D4RL's {base.name} random and expert returns",
    }
