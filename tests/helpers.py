"""Small real inputs shared by the tests: stock models, random-policy data, Minari files."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium
import h5py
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


def _d4rl_arrays(f: h5py.File, skip: str = "") -> None:
    """A tiny valid D4RL-layout import (40 Hopper steps, two episodes), but for `skip`."""
    arrays = {
        "observations": np.zeros((40, 11)),
        "actions": np.zeros((40, 3), np.float32),
        "rewards": np.zeros(40),
        "terminals": np.zeros(40, dtype=bool),
        "timeouts": np.arange(40) % 20 == 19,
    }
    for key, value in arrays.items():
        if key != skip:
            f[key] = value


def write_damaged_files(files: Path) -> None:
    """Files a careless or hostile user gives, under `files` (made): HDF5 imports (`ok` valid;
    `complex` observations, a `softloop`, an `extlink` to another file, `extstorage` in a raw
    file, a `lying` header declaring 1e10 rows) and policy files (`nanpolicy`, a `deep`
    record, `noenv`: a record without its env)."""
    from safetensors.numpy import save

    from dynshift.data.policy_file import RECORD_KEY, actor_arrays, read_policy

    files.mkdir(parents=True, exist_ok=True)
    with h5py.File(files / "ok.hdf5", "w") as f:
        _d4rl_arrays(f)
    with h5py.File(files / "complex.hdf5", "w") as f:
        _d4rl_arrays(f, "observations")
        f["observations"] = np.zeros((40, 11), np.complex64)
    with h5py.File(files / "softloop.hdf5", "w") as f:
        _d4rl_arrays(f, "rewards")
        f["rewards"] = h5py.SoftLink("/rewards")
    with h5py.File(files / "extlink.hdf5", "w") as f:
        _d4rl_arrays(f, "rewards")
        f["rewards"] = h5py.ExternalLink(str(files / "ok.hdf5"), "/rewards")
    np.zeros(40).tofile(files / "raw.bin")
    with h5py.File(files / "extstorage.hdf5", "w") as f:
        _d4rl_arrays(f, "rewards")
        f.create_dataset("rewards", (40,), "f8", external=[(str(files / "raw.bin"), 0, 320)])
    with h5py.File(files / "lying.hdf5", "w") as f:  # 1e10 rows of fill values: 2.9 KB
        _d4rl_arrays(f, "observations")
        f.create_dataset("observations", (10**10, 11), "f8", chunks=(1000, 11))
    policy = read_policy("hopper-medium")
    record = {"format": 1, **policy.record}
    arrays = actor_arrays(policy.actor)
    nan = {**arrays, "layer0.weight": np.full_like(arrays["layer0.weight"], np.nan)}
    no_env = {k: v for k, v in record.items() if k != "env"}
    for name, weights, meta in (
        ("nanpolicy", nan, json.dumps(record)),
        ("deep", arrays, "[" * 100_000 + "]" * 100_000),
        ("noenv", arrays, json.dumps(no_env)),
    ):
        (files / f"{name}.safetensors").write_bytes(save(weights, metadata={RECORD_KEY: meta}))
