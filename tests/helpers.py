"""Small real inputs shared by the tests: stock models, random-policy data, Minari files."""

from __future__ import annotations

import gymnasium
import minari
import mujoco
import numpy as np

import dynshift
from dynshift import BASE_ENVS
from dynshift import data as D
from dynshift.data.rollouts import random_policy, rollout
from dynshift.data.sac import SACConfig

# SAC at a test budget: two chunks of 200 steps, a 32 x 32 network, one evaluation episode.
TINY_SAC = SACConfig(
    total_steps=400,
    learning_starts=100,
    batch_size=64,
    eval_every=200,
    eval_episodes=1,
    net_arch=(32, 32),
)


def stock_model(env: str) -> mujoco.MjModel:
    """The compiled stock v5 model of a base env."""
    return mujoco.MjModel.from_xml_path(str(BASE_ENVS[env].xml_path))


def random_data(n: int, preset: str = "hopper", seed: int = 0) -> D.Transitions:
    """`n` transitions of uniform random actions in a preset or stock env."""
    env = dynshift.make_env(preset)
    return rollout(env, random_policy(env, seed), n, seed=seed)


def write_random(
    dataset_id: str,
    preset: str = "hopper",
    n: int = 600,
    seed: int = 0,
    refs: tuple[float, float] = (-20.272305, 3234.3),
    data: D.Transitions | None = None,
) -> minari.MinariDataset:
    """A random-policy Minari dataset of `preset`, scored in Hopper-v5 (the target)."""
    info = D.DatasetInfo(
        env_spec=dynshift.make_env(preset).spec,
        eval_env_spec=gymnasium.make("Hopper-v5").spec,
        ref_min_score=refs[0],
        ref_max_score=refs[1],
        description=f"random actions in {preset}",
        provenance={"quality": "random", "seed": seed},
        algorithm_name="random",
    )
    return D.write_dataset(dataset_id, random_data(n, preset, seed) if data is None else data, info)


def step_info(dataset: minari.MinariDataset, key: str) -> np.ndarray:
    """A per-step info of every transition, read with Minari's own episode reader."""
    return np.concatenate([np.asarray(ep.infos[key])[1:] for ep in dataset.iterate_episodes()])
