"""Every bad input in the contract (tests/bad_inputs.py, docs/bad-input.md): exit code 2, one
line, nothing new on disk; and the fuzzed inputs as property tests."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from dynshift import data as D
from dynshift.cli import main
from dynshift.core.errors import DynshiftError
from dynshift.data.minari_io import validate_dataset_id
from dynshift.envs.spec import ShiftSpec
from tests import bad_inputs

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def prepared(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str]]:
    root = tmp_path_factory.mktemp("bad")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MINARI_DATASETS_PATH", str(root / "minari"))
        names = bad_inputs.prepare(root)
    return root, names


@pytest.mark.parametrize("case", bad_inputs.CASES, ids=lambda c: c.what)
def test_bad_input_is_one_line_exit_2_and_nothing_written(
    case: bad_inputs.Case,
    prepared: tuple[Path, dict[str, str]],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    root, names = prepared
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root / "minari"))
    before = bad_inputs.snapshot(root)
    code, output = bad_inputs.run(case, names, root / "work")
    assert code == 2, output
    assert output.count("\n") == 1 and output.startswith("error: "), output
    assert case.message in output, output
    assert "Traceback" not in output
    assert bad_inputs.snapshot(root) == before


def test_the_docs_table_is_the_contract() -> None:
    assert (ROOT / "docs" / "bad-input.md").read_text() == bad_inputs.table(), (
        "regenerate with `python -m tests.bad_inputs > docs/bad-input.md`"
    )


# --- property tests --------------------------------------------------------------------------

SPEC_WORDS = st.sampled_from(
    ["mass", "geom-size", "joint-noise", "broken", "gravity", "friction", "foot", "torso_geom",
     "thigh_joint", "x", ":", "=", ",", ";", " ", "-", ".", "e", "nan", "inf", "0", "1", "2.5"]
)  # fmt: skip


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.lists(SPEC_WORDS, max_size=12).map("".join) | st.text(max_size=40))
def test_a_shift_spec_parses_or_fails_with_one_error_type(text: str) -> None:
    try:
        spec = ShiftSpec.parse(text)
    except DynshiftError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    assert ShiftSpec.parse(str(spec)) == spec  # what parses prints back to itself


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.text(max_size=60))
def test_a_dataset_id_is_valid_or_refused_in_one_line(text: str) -> None:
    try:
        validate_dataset_id(text)
    except DynshiftError as exc:
        assert "\n" not in str(exc)
        return
    assert text == text.lower() and "." not in text and text.rsplit("-v", 1)[1].isdigit()


IMPORT_KEYS = ("observations", "actions", "rewards", "terminals", "timeouts")
ARRAYS = st.sampled_from(["ok", "nan", "inf", "wide", "flat", "short", "big-action", "text"])


@settings(
    max_examples=25,
    deadline=None,
    derandomize=True,  # the same examples on every run: CI cannot pass by luck
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(changes=st.lists(st.tuples(st.sampled_from(IMPORT_KEYS), ARRAYS), max_size=3))
@example(changes=[("terminals", "wide")])  # found by this test: crashed the import
@example(changes=[("observations", "text"), ("observations", "big-action")])
def test_an_import_file_is_imported_whole_or_refused_in_one_line(
    changes: list[tuple[str, str]], tmp_path: Path, minari_root: Path
) -> None:
    rng = np.random.default_rng(0)
    arrays = {
        "observations": rng.normal(size=(50, 11)),
        "actions": rng.uniform(-1, 1, size=(50, 3)).astype(np.float32),
        "rewards": rng.normal(size=50),
        "terminals": np.zeros(50, dtype=bool),
        "timeouts": np.arange(50) % 25 == 24,
    }
    for key, change in changes:
        arrays[key] = _broken(arrays[key], change)
    path = tmp_path / "in.hdf5"
    with h5py.File(path, "w") as f:
        for key, value in arrays.items():
            f[key] = value
    dataset_id = f"tt/fuzz/x{len(list(minari_root.rglob('*-v0')))}-v0"
    result = CliRunner().invoke(
        main, ["import", str(path), "--env", "hopper", "--dataset-id", dataset_id]
    )
    if result.exit_code == 0:  # then what was stored fits the env
        stored = D.read_transitions(D.load(dataset_id))
        assert np.isfinite(stored.observations).all() and np.isfinite(stored.rewards).all()
        assert stored.observations.shape[1] == 11 and np.abs(stored.actions).max() <= 1.0
    else:
        assert result.exit_code == 2 and result.output.count("\n") == 1, result.output
        assert not (minari_root / dataset_id).exists()


def _broken(array: np.ndarray, change: str) -> np.ndarray:
    if change == "nan" and array.dtype.kind == "f":
        return np.where(np.arange(array.size).reshape(array.shape) == 3, np.nan, array)
    if change == "inf" and array.dtype.kind == "f":
        return np.where(np.arange(array.size).reshape(array.shape) == 3, np.inf, array)
    if change == "wide":
        return np.zeros((len(array), 7))
    if change == "flat":
        return array.reshape(-1)
    if change == "short":
        return array[:10]
    if change == "big-action" and array.dtype.kind == "f":
        return array * 5.0
    if change == "text":
        return np.array([b"x"] * len(array))
    return array
