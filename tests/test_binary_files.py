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
from tests.helpers import random_data, write_damaged_files, write_random

HOSTILE = {  # a file of tests.helpers.write_damaged_files -> what its import says
    "complex": "observations holds complex64 values; valid: real",
    "softloop": "rewards is a soft link",
    "extlink": "rewards is an external link",
    "extstorage": "rewards keeps its data in other files",
    "lying": "declares (10000000000, 11) (819.6 GiB)",
}


@pytest.mark.parametrize("name", list(HOSTILE))
def test_hostile_hdf5_is_refused_before_reading(
    name: str, tmp_path: Path, minari_root: Path
) -> None:
    write_damaged_files(tmp_path)
    args = ["import", str(tmp_path / f"{name}.hdf5"), "--env", "hopper", "--dataset-id"]
    result = CliRunner().invoke(main, [*args, "tt/imp/x-v0"])
    assert result.exit_code == 2 and HOSTILE[name] in result.output, result.output
    assert result.output.count("\n") == 1
    assert not (minari_root / "tt").exists()


def test_arrays_past_the_memory_budget_are_refused(
    tmp_path: Path, minari_root: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    write_damaged_files(tmp_path)
    path = tmp_path / "ok.hdf5"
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
