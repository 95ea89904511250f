"""D4RL-layout HDF5 in and out: the exchange format other offline-RL codebases read."""

from __future__ import annotations

from pathlib import Path

import h5py
import minari
import numpy as np
from gymnasium.envs.registration import EnvSpec

from dynshift.core.binary import check_fits, checked_array
from dynshift.core.errors import DynshiftError
from dynshift.core.files import atomic_file, check_path_fits, clipped
from dynshift.core.transitions import Transitions
from dynshift.data.minari_io import DatasetInfo, check_new_dataset, write_dataset

D4RL_KEYS = ("observations", "actions", "rewards", "terminals", "timeouts")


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
        keys = [k for k in (*D4RL_KEYS, "next_observations") if k in f]
        stored = {k: checked_array(f, k, str(path)) for k in keys}
        for key, array in stored.items():
            if array.ndim == 0:
                raise DynshiftError(f"{path}: {key} must be an array with one row per step")
            if len(array) != len(stored["observations"]):
                raise DynshiftError(
                    f"{path}: {key} has {len(array)} rows, observations has "
                    f"{len(stored['observations'])}"
                )
        check_fits(stored.values(), str(path))
        arrays = {k: a[()] for k, a in stored.items()}
    n = len(arrays["observations"])
    for key in ("observations", "actions", "next_observations"):
        if key in arrays and arrays[key].ndim != 2:
            raise DynshiftError(f"{path}: {key} must be 2-D (rows x dims), got {arrays[key].shape}")
        if key in arrays and not np.isfinite(arrays[key]).all():
            raise DynshiftError(f"{path}: {key} holds NaN or inf")
    for key in ("rewards", "terminals", "timeouts"):
        if arrays[key].size != n:
            raise DynshiftError(
                f"{path}: {key} must hold one value per step, got {arrays[key].shape}"
            )
    if not np.isfinite(arrays["rewards"]).all():
        raise DynshiftError(f"{path}: rewards holds NaN or inf")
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
    env_spec: EnvSpec | None,
    eval_env: EnvSpec | None,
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
    if env_spec is not None:
        check_spaces(data, env_spec, path)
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


def check_spaces(data: Transitions, env_spec: EnvSpec, path: Path) -> None:
    """Imported arrays must fit the env they claim to come from: sizes and action bounds."""
    import gymnasium

    env = gymnasium.make(env_spec)
    obs_shape, act_space = env.observation_space.shape, env.action_space
    if data.observations.shape[1:] != obs_shape:
        raise DynshiftError(
            f"{path}: observations have {data.observations.shape[1:]} values per row, "
            f"{env_spec.id} observes {obs_shape}"
        )
    low, high = act_space.low, act_space.high  # type: ignore[attr-defined]
    if data.actions.shape[1:] != act_space.shape:
        raise DynshiftError(
            f"{path}: actions have {data.actions.shape[1:]} values per row, "
            f"{env_spec.id} takes {act_space.shape}"
        )
    outside = (data.actions < low - 1e-6) | (data.actions > high + 1e-6)
    if outside.any():
        raise DynshiftError(
            f"{path}: {int(outside.any(axis=1).sum())} actions lie outside {env_spec.id}'s "
            f"bounds [{low.min():g}, {high.max():g}]"
        )


def check_export_path(path: Path, force: bool) -> None:
    """An export writes a regular file only: an existing path needs `force`, and a symlink,
    device, folder or other special file is never replaced (a rename would replace it)."""
    path = Path(path)
    check_path_fits(path, f"cannot write {clipped(str(path))}")
    if path.is_symlink() or (path.exists() and not path.is_file()):
        raise DynshiftError(f"{path} exists and is not a regular file; refusing to replace it")
    if path.exists() and not force:
        raise DynshiftError(f"{path} exists; pass --force to replace it")


def export_d4rl(data: Transitions, path: Path, force: bool = False) -> None:
    """Writes the layout other offline-RL codebases read (observations, ..., timeouts)."""
    check_export_path(path, force)

    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as f:
            f["observations"] = data.observations.astype(np.float32)
            f["actions"] = data.actions.astype(np.float32)
            f["rewards"] = data.rewards.astype(np.float32)
            f["next_observations"] = data.next_observations.astype(np.float32)
            f["terminals"] = data.terminals
            f["timeouts"] = data.timeouts

    atomic_file(Path(path), write)
