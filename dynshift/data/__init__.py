"""Datasets: rollouts and SAC collection into Minari files, read back as flat transitions.

- `minari_io`: ids, writing and reading Minari datasets, metadata and provenance.
- `fast_writer`: Minari's episode layout written with low-level h5py (many short episodes).
- `d4rl`: D4RL-layout HDF5 import and export.
- `subsets`: the paper's reduced target data.
- `rollouts`: policies stepped into transitions with D4RL-correct episode flags.
- `sac`: resumable SB3 SAC runs and their NumPy actor.
- `qualities`: the registry of dataset qualities (random, medium, ..., replay).
- `collect`: a quality recorded as a Minari dataset with reference scores and provenance.
"""

from dynshift.core.transitions import Transitions, concatenate
from dynshift.data.d4rl import D4RL_KEYS, export_d4rl, import_d4rl, import_dataset
from dynshift.data.minari_io import (
    DatasetInfo,
    check_new_dataset,
    dataset_exists,
    derived_info,
    eval_env_spec,
    load,
    normalised_score,
    provenance,
    read_transitions,
    summary,
    versions,
    write_dataset,
)
from dynshift.data.subsets import head, subset, subset_dataset

__all__ = [
    "D4RL_KEYS",
    "DatasetInfo",
    "Transitions",
    "check_new_dataset",
    "concatenate",
    "dataset_exists",
    "derived_info",
    "eval_env_spec",
    "export_d4rl",
    "head",
    "import_d4rl",
    "import_dataset",
    "load",
    "normalised_score",
    "provenance",
    "read_transitions",
    "subset",
    "subset_dataset",
    "summary",
    "versions",
    "write_dataset",
]
