"""Nothing outside dynshift's own output is replaced, and no code runs from a workdir (issue 13)."""

from __future__ import annotations

import base64
import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dynshift.cli import main
from dynshift.core.errors import DynshiftError
from dynshift.core.files import MARKER, atomic_dir, check_replaceable, read_marker
from dynshift.data.sac import SACRun
from tests.helpers import TINY_SAC


class _Payload:
    """Unpickling this creates a file: proof that code ran."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):  # type: ignore[no-untyped-def]
        return (Path.touch, (self.path,))


def _fill(folder: Path) -> None:
    folder.mkdir()
    (folder / "made.txt").write_text("new")


def test_force_replaces_only_empty_or_marked_folders(tmp_path: Path) -> None:
    foreign = tmp_path / "home"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("years of work")
    with pytest.raises(DynshiftError, match="not a folder dynshift wrote"):
        atomic_dir(foreign, _fill, replace=True, kind="variant")
    assert (foreign / "thesis.tex").read_text() == "years of work"
    empty = tmp_path / "empty"
    empty.mkdir()
    atomic_dir(empty, _fill, replace=True, kind="variant")
    assert read_marker(empty) == "variant" and (empty / "made.txt").exists()
    atomic_dir(empty, _fill, replace=True, kind="variant")  # now it is ours: replaced
    (tmp_path / "file").write_text("x")
    (tmp_path / "link").symlink_to(empty)
    for path in (tmp_path / "file", tmp_path / "link"):
        with pytest.raises(DynshiftError, match="replaces only folders dynshift wrote"):
            check_replaceable(path, force=True)
    with pytest.raises(DynshiftError, match="exists; pass --force"):
        check_replaceable(empty, force=False)


def test_commands_with_force_leave_a_foreign_folder_alone(tmp_path: Path) -> None:
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    runner = CliRunner()
    make_env = ["make-env", "hopper", "--preset", "hopper-morph", "--out", str(foreign)]
    result = runner.invoke(main, [*make_env, "--force"])
    assert result.exit_code == 2, result.output
    assert "not a folder dynshift wrote" in result.output and str(foreign) in result.output
    assert (foreign / "notes.txt").read_text() == "keep me"
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
    # the same command into a new folder marks it, and --force then replaces it
    ours = tmp_path / "variant"
    assert runner.invoke(main, [*make_env[:-1], str(ours)]).exit_code == 0
    assert read_marker(ours) == "variant"
    assert runner.invoke(main, [*make_env[:-1], str(ours), "--force"]).exit_code == 0
    # files a user adds to a folder dynshift wrote are named, and --force leaves them all
    (ours / "notes.txt").write_text("mine")
    (ours / "extra").mkdir()
    (ours / "extra" / "plot.png").write_bytes(b"png")
    result = runner.invoke(main, [*make_env[:-1], str(ours), "--force"])
    assert result.exit_code == 2 and result.output.count("\n") == 1, result.output
    assert "did not write (extra/plot.png, notes.txt)" in result.output
    assert sorted(p.name for p in ours.iterdir()) == [".dynshift", "extra", "model.xml",
                                                      "notes.txt", "shift.json"]  # fmt: skip


def test_a_run_folder_dynshift_did_not_make_is_not_loaded(tmp_path: Path) -> None:
    run = SACRun(tmp_path / "work", "hopper", "", 0, TINY_SAC)
    run.train()
    assert read_marker(run.folder) == "sac-run"
    assert sorted(p.name for p in run.folder.glob("replay_*")) == ["replay_400.npz"]
    (run.folder / MARKER).unlink()  # a folder handed over by someone else
    with pytest.raises(DynshiftError, match="not a SAC run dynshift made"):
        run.load_policy(400)
    with pytest.raises(DynshiftError, match="not a SAC run dynshift made"):
        run.train()


def _rewrite_data(checkpoint: Path, edit) -> None:  # type: ignore[no-untyped-def]
    with zipfile.ZipFile(checkpoint) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(members["data"])
    edit(data)
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(checkpoint, "w") as archive:
        for name, content in members.items():
            archive.writestr(name, content)


def test_checkpoints_load_without_unpickling_anything(tmp_path: Path) -> None:
    run = SACRun(tmp_path / "work", "hopper", "", 0, TINY_SAC)
    run.train()
    ran = tmp_path / "code-ran"
    payload = base64.b64encode(pickle.dumps(_Payload(ran))).decode()

    def plant(data: dict) -> None:  # every pickled entry SB3 wrote now runs code
        for value in data.values():
            if isinstance(value, dict) and ":serialized:" in value:
                value[":serialized:"] = payload

    _rewrite_data(run.checkpoint(400), plant)
    actor = run.load_policy(400)
    assert not ran.exists()
    assert actor(np.zeros(11)).shape == (3,)
    _rewrite_data(run.checkpoint(400), lambda d: d.update(extra={":serialized:": payload}))
    with pytest.raises(DynshiftError, match=r"pickled objects dynshift does not rebuild \(extra\)"):
        run.load_policy(400)
    assert not ran.exists()


def test_a_replay_buffer_with_objects_is_refused(tmp_path: Path) -> None:
    run = SACRun(tmp_path / "work", "hopper", "", 0, TINY_SAC)
    run.train()
    arrays = dict(np.load(run.buffer(400)))
    arrays["observations"] = np.array([_Payload(tmp_path / "ran")], dtype=object)
    with run.buffer(400).open("wb") as f:
        np.savez(f, **arrays)
    with pytest.raises(DynshiftError, match="cannot read replay buffer"):
        run.replay(10)
    assert not (tmp_path / "ran").exists()
