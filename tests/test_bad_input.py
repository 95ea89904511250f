"""Every bad input in the contract (tests/bad_inputs.py, docs/bad-input.md): exit code 2, one
line, nothing new on disk; and the fuzzed inputs as property tests."""

from __future__ import annotations

from pathlib import Path

import click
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
    assert "/" in text  # a namespace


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


def _alias_bomb(width: int, levels: int) -> bytes:
    lines = [f"a0: &a0 [{', '.join(['x'] * width)}]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * width)}]" for i in range(1, levels)]
    lines.append(
        f"steps:\n  - id: s\n    run: collect\n    with: {{env: hopper, sac: *a{levels - 1}}}"
    )
    return "\n".join(lines).encode()


def _nested(depth: int, style: str) -> bytes:
    if style == "flow":
        return b"steps: " + b"[" * depth + b"]" * depth
    if style == "map":
        return b"steps: " + b"{a: " * depth + b"1" + b"}" * depth
    return b"".join(b"  " * i + b"- \n" for i in range(depth)) + b"  " * depth + b"- 1\n"


HOSTILE_YAML = st.one_of(
    st.builds(_alias_bomb, st.integers(2, 12), st.integers(1, 9)),
    st.builds(_nested, st.integers(1, 6000), st.sampled_from(["flow", "map", "block"])),
    st.integers(1, 2**20 + 64).map(lambda n: b"name: " + b"x" * n + b"\nsteps: [1]\n"),
    st.binary(max_size=300).map(lambda b: b"steps:\n  - " + b),
    st.sampled_from([b"a: &a [*a]\nsteps: [1]\n", b"steps: *nowhere\n", b"\x00\xff", b""]),
)


@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(document=HOSTILE_YAML)
@example(document=_alias_bomb(10, 9))  # 1e8 values once walked: hung `pipeline run` until killed
@example(document=_nested(5000, "flow"))  # a RecursionError traceback of ~1000 lines
def test_a_hostile_recipe_is_one_line_exit_2_within_a_second(
    document: bytes, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import time

    monkeypatch.chdir(tmp_path)
    recipe = tmp_path / "hostile.yaml"
    recipe.write_bytes(document)
    before = set(tmp_path.rglob("*"))
    CliRunner().invoke(main, ["pipeline", "run", "--help"])  # imports paid before the clock
    start = time.process_time()  # this process's CPU: what a hang burns, not what others do
    result = CliRunner().invoke(main, ["pipeline", "run", str(recipe), "--dry-run"])
    seconds = time.process_time() - start
    assert result.exit_code == 2, result.output
    assert len(result.output.strip().splitlines()) == 1, result.output[:500]
    assert seconds < 1.0
    assert set(tmp_path.rglob("*")) == before


@settings(max_examples=40, deadline=None, derandomize=True)
@given(depth=st.integers(0, 6000), opener=st.sampled_from(["[", '{"a": ']))
def test_a_json_settings_file_nested_past_the_cap_is_refused_before_parsing(
    depth: int, opener: str
) -> None:
    from dynshift.core.documents import MAX_DEPTH, parse_json

    closer = "]" if opener == "[" else "}"
    text = (opener * depth + "1" + closer * depth).encode()
    try:
        value = parse_json(text, "config file x")
    except DynshiftError as exc:
        assert depth > MAX_DEPTH and "nests deeper than" in str(exc)
        return
    assert depth <= MAX_DEPTH
    for _ in range(depth):
        value = value[0] if opener == "[" else value["a"]
    assert value == 1


def _integer_options() -> list[tuple[tuple[str, ...], click.Option]]:
    """Every integer option of every command, with the command's path."""
    ctx = click.Context(main)
    found = []

    def walk(command: click.Command, path: tuple[str, ...]) -> None:
        if isinstance(command, click.Group):
            for name in command.list_commands(ctx):
                walk(command.get_command(ctx, name), (*path, name))  # type: ignore[arg-type]
            return
        for param in command.params:
            if isinstance(param, click.Option) and isinstance(param.type, click.types.IntParamType):
                found.append((path, param))

    walk(main, ())
    return found


INTEGER_OPTIONS = _integer_options()


def test_every_integer_option_declares_a_bounded_range() -> None:
    assert len(INTEGER_OPTIONS) >= 15
    for path, option in INTEGER_OPTIONS:
        where = f"{' '.join(path)} {option.opts[0]}"
        assert isinstance(option.type, click.IntRange), where
        assert option.type.min is not None and option.type.max is not None, where


@settings(
    max_examples=80,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    index=st.integers(0, len(INTEGER_OPTIONS) - 1),
    side=st.sampled_from(["below", "above"]),
    distance=st.integers(1, 2**70),
)
@example(index=0, side="below", distance=1)
def test_an_integer_option_out_of_its_range_is_one_line_exit_2_before_any_work(
    index: int, side: str, distance: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path, option = INTEGER_OPTIONS[index]
    assert isinstance(option.type, click.IntRange)
    value = option.type.min - distance if side == "below" else option.type.max + distance
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    # the bad option first: click converts what the command line gives in its order
    result = CliRunner().invoke(main, [*path, option.opts[0], str(value)])
    assert result.exit_code == 2, result.output
    assert result.output.count("\n") == 1 and option.opts[0] in result.output, result.output
    assert not any(tmp_path.iterdir())
