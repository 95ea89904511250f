"""Binary files from users (`dynshift.core.binary`): HDF5 imports and dataset folders whose
headers lie, link elsewhere or hold what is not a real number are refused in one line, before
any data is read, and nothing non-finite is ever written as a dataset."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from dynshift import data as D
from dynshift.cli import main
from dynshift.core import binary
from dynshift.core.errors import DynshiftError
from tests.helpers import random_data, write_random

N = 40


def _arrays(f: h5py.File, skip: str = "") -> None:
    arrays = {
        "observations": np.zeros((N, 11)),
        "actions": np.zeros((N, 3), np.float32),
        "rewards": np.zeros(N),
        "terminals": np.zeros(N, bool),
        "timeouts": np.arange(N) % 20 == 19,
    }
    for key, value in arrays.items():
        if key != skip:
            f[key] = value


def _complex(f: h5py.File, folder: Path) -> None:
    _arrays(f, skip="observations")
    f["observations"] = np.zeros((N, 11), np.complex64)


def _soft_loop(f: h5py.File, folder: Path) -> None:
    _arrays(f, skip="rewards")
    f["rewards"] = h5py.SoftLink("/rewards")


def _external_link(f: h5py.File, folder: Path) -> None:
    with h5py.File(folder / "other.hdf5", "w") as other:
        other["rewards"] = np.zeros(N)
    _arrays(f, skip="rewards")
    f["rewards"] = h5py.ExternalLink(str(folder / "other.hdf5"), "/rewards")


def _external_storage(f: h5py.File, folder: Path) -> None:
    np.zeros(N).tofile(folder / "raw.bin")
    _arrays(f, skip="rewards")
    f.create_dataset("rewards", (N,), "f8", external=[(str(folder / "raw.bin"), 0, 8 * N)])


def _lying_header(f: h5py.File, folder: Path) -> None:  # 1e10 rows of fill values: 2.9 KB
    _arrays(f, skip="observations")
    f.create_dataset("observations", (10**10, 11), "f8", chunks=(1000, 11))


HOSTILE: dict[str, tuple[Callable[[h5py.File, Path], None], str]] = {
    "complex observations": (_complex, "observations holds complex64 values; valid: real"),
    "a soft link to itself": (_soft_loop, "rewards is a soft link"),
    "an external link": (_external_link, "rewards is an external link"),
    "external raw storage": (_external_storage, "rewards keeps its data in other files"),
    "a header declaring 1e10 rows": (_lying_header, "declares (10000000000, 11) (819.6 GiB)"),
}


@pytest.mark.parametrize("case", list(HOSTILE))
def test_hostile_hdf5_is_refused_before_reading(
    case: str, tmp_path: Path, minari_root: Path
) -> None:
    build, message = HOSTILE[case]
    path = tmp_path / "in.hdf5"
    with h5py.File(path, "w") as f:
        build(f, tmp_path)
    args = ["import", str(path), "--env", "hopper", "--dataset-id", "tt/imp/x-v0"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2 and message in result.output, result.output
    assert result.output.count("\n") == 1
    assert not (minari_root / "tt").exists()


def test_arrays_past_the_memory_budget_are_refused(
    tmp_path: Path, minari_root: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "in.hdf5"
    with h5py.File(path, "w") as f:
        _arrays(f)
    spare = binary.memory_budget
    monkeypatch.setattr(binary, "memory_budget", lambda: 1000)
    args = ["import", str(path), "--env", "hopper", "--dataset-id", "tt/imp/x-v0"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2 and "this machine can spare 1000 bytes" in result.output
    monkeypatch.setattr(binary, "memory_budget", spare)
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output  # the same file within the budget


def _metadata_list(folder: Path) -> None:
    (folder / "data" / "metadata.json").write_text("[1, 2]")


def _metadata_empty_without_data(folder: Path) -> None:
    (folder / "data" / "metadata.json").write_text("{}")
    (folder / "data" / "main_data.hdf5").unlink()


def _data_file_missing(folder: Path) -> None:
    (folder / "data" / "main_data.hdf5").unlink()


def _episode_linked_out(folder: Path) -> None:
    with h5py.File(folder / "data" / "main_data.hdf5", "a") as f:
        del f["episode_0/rewards"]
        f["episode_0/rewards"] = h5py.ExternalLink("/etc/passwd", "/x")


def _episode_lying(folder: Path) -> None:
    with h5py.File(folder / "data" / "main_data.hdf5", "a") as f:
        del f["episode_0/observations"]
        f.create_dataset("episode_0/observations", (10**9, 11), "f8", chunks=(1000, 11))


DAMAGED: dict[str, tuple[Callable[[Path], None], str]] = {
    "metadata.json a list": (_metadata_list, "its metadata.json holds a list"),
    "metadata {} without its data": (_metadata_empty_without_data, "metadata.json lacks"),
    "the data file gone": (_data_file_missing, "its data/main_data.hdf5 is missing"),
    "an episode linked to another file": (_episode_linked_out, "episode_0/rewards is a link"),
    "an episode's lying header": (_episode_lying, "declares (1000000000, 11)"),
}


@pytest.mark.parametrize("case", list(DAMAGED))
def test_damaged_dataset_folders_are_one_line(case: str, minari_root: Path) -> None:
    damage, message = DAMAGED[case]
    write_random("tt/hopper/random-v0", n=60)
    damage(minari_root / "tt" / "hopper" / "random-v0")
    with pytest.raises(DynshiftError, match=re.escape(message)) as caught:
        D.read_transitions(D.load("tt/hopper/random-v0"))
    assert "\n" not in str(caught.value)


@pytest.mark.parametrize("field", ["observations", "actions", "rewards", "next_observations"])
def test_nothing_non_finite_is_written(field: str, minari_root: Path) -> None:
    data = random_data(60)
    getattr(data, field)[7] = np.inf if field == "rewards" else np.nan
    with pytest.raises(DynshiftError, match=f"its {field} hold NaN or infinity"):
        write_random("tt/hopper/nan-v0", data=data)
    assert not (minari_root / "tt" / "hopper" / "nan-v0").exists()
    leftovers = [p.name for p in minari_root.iterdir()] if minari_root.exists() else []
    assert not [name for name in leftovers if name.startswith(".dynshift-tmp")]
