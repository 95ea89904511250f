"""dynshift datasets (curated ones included) in d3rlpy, every transition aligned and present.

Why not d3rlpy's own `get_minari` (measured with d3rlpy 2.8.1 and Minari 0.5.4,
docs/loaders.md): it concatenates each episode's L+1 observations with its L actions, so from
the second episode on every state is paired with another step's action (456 of the demo's 457
curated episodes it builds); and d3rlpy keeps a truncated episode's final observation nowhere,
so it drops the last step of every truncated episode, and every truncated one-step segment:
1154 of the demo's 2000 curated transitions reach it.

The layout used here is d3rlpy's own convention for a cut episode: the episode's rows, then one
more row that holds its final observation, with a zero action and reward and the timeout flag.
d3rlpy's transition picker then yields exactly the episode's L transitions (the padding row is
only ever a next observation). An episode that terminated needs no padding: its last transition
is terminal and its next observation is never bootstrapped. The padding row is visible to
trajectory-based algorithms (Decision Transformer); curated segments are not trajectories
anyway.

d3rlpy is not a dependency (it pins gymnasium 1.0.0): install it beside dynshift to use this.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from dynshift.core.transitions import Transitions
from dynshift.filtering.layouts import KEEP_KEY
from dynshift.filtering.select import segments

if TYPE_CHECKING:
    import gymnasium
    import minari


def d3rlpy_arrays(data: Transitions) -> dict[str, np.ndarray]:
    """The flat arrays of d3rlpy's `MDPDataset` for `data`, one padding row per cut episode."""
    cut = data.timeouts & ~data.terminals
    # each row moves down by the padding rows of the episodes before it
    position = np.arange(len(data)) + np.concatenate([[0], np.cumsum(cut)[:-1]])
    padding = position[cut] + 1
    size = len(data) + int(cut.sum())
    observations = np.zeros((size, data.observations.shape[1]), dtype=data.observations.dtype)
    actions = np.zeros((size, data.actions.shape[1]), dtype=data.actions.dtype)
    rewards = np.zeros(size, dtype=np.float32)
    terminals = np.zeros(size, dtype=np.float32)
    timeouts = np.zeros(size, dtype=np.float32)
    observations[position] = data.observations
    observations[padding] = data.next_observations[cut]
    actions[position] = data.actions
    rewards[position] = data.rewards
    terminals[position] = data.terminals
    timeouts[padding] = 1.0
    return {
        "observations": observations,
        "actions": actions,
        "rewards": rewards,
        "terminals": terminals,
        "timeouts": timeouts,
    }


def kept_transitions(dataset: minari.MinariDataset) -> Transitions:
    """A dataset's transitions; for an ``annotate`` curated dataset only the kept ones, each
    consecutive run an episode (as the ``segments`` layout writes them)."""
    from dynshift.data.minari_io import read_step_info, read_transitions

    data = read_transitions(dataset)
    keep = read_step_info(dataset, KEEP_KEY)
    if keep is not None and not keep.all():
        data, _ = segments(data, keep.astype(bool))
    return data


def load_d3rlpy(dataset_id: str, **kwargs: Any) -> tuple[Any, gymnasium.Env]:
    """A dataset as d3rlpy's `MDPDataset` and its evaluation env, like d3rlpy's `get_minari`.

    Args:
        dataset_id: A Minari dataset id in `MINARI_DATASETS_PATH`.
        **kwargs: Passed to `MDPDataset` (transition_picker, trajectory_slicer, ...).

    Raises:
        DynshiftError: when d3rlpy is not installed, or for an unknown or damaged dataset.
    """
    from dynshift.core.errors import DynshiftError
    from dynshift.data.minari_io import eval_env_spec, load

    try:
        from d3rlpy.dataset import MDPDataset
    except ImportError:
        raise DynshiftError(
            "load_d3rlpy needs d3rlpy (pip install d3rlpy, beside dynshift)"
        ) from None
    import gymnasium

    stored = load(dataset_id)
    spec = eval_env_spec(stored)  # the target env the data is scored in, else its own env
    env = gymnasium.make(spec) if spec is not None else stored.recover_environment()
    return MDPDataset(**d3rlpy_arrays(kept_transitions(stored)), **kwargs), env
