"""`dynshift publish`: a bundle a stranger can load, check and rebuild the env from (issue 14)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import minari
import numpy as np
import pytest
from click.testing import CliRunner

from dynshift.cli import main
from dynshift.scoring.base import read_tensors
from tests.helpers import write_random

CURATED = "pub/hopper-morph/random-igdf-v0"


@pytest.fixture(scope="module")
def bundle(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A curated dataset (scorer saved) published; returns (bundle, saved scorer)."""
    root = tmp_path_factory.mktemp("publish")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MINARI_DATASETS_PATH", str(root / "minari"))
        write_random("pub/hopper/random-v0", "hopper", 400)
        write_random("pub/hopper-morph/random-v0", "hopper-morph", 400, seed=1)
        filter_args = [
            *("filter", "--source", "pub/hopper-morph/random-v0", "--target"),
            *("pub/hopper/random-v0", "--output", CURATED, "--set", "updates=30"),
            *("--save-model", str(root / "scorer")),
        ]
        assert CliRunner().invoke(main, filter_args).exit_code == 0
        result = CliRunner().invoke(main, ["publish", CURATED, "--out", str(root / "bundle")])
        assert result.exit_code == 0, result.output
    return root / "bundle", root / "scorer"


def test_a_bundle_loads_in_a_fresh_minari_root(
    bundle: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    folder, _ = bundle
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(folder / "datasets"))
    dataset = minari.load_dataset(CURATED)
    assert dataset.total_steps == 100
    env = dataset.recover_environment()
    assert env.unwrapped.model.geom("torso_geom").size[0] == 0.125
    shown = subprocess.run(
        [str(Path(sys.executable).parent / "minari"), "show", CURATED],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert shown.returncode == 0 and "Total Steps" in shown.stdout, shown.stdout + shown.stderr


def test_the_card_and_the_weights(bundle: tuple[Path, Path]) -> None:
    folder, scorer = bundle
    card = (folder / "README.md").read_text()
    front = card.split("---")[1]
    for key in ("license: cc-by-4.0", "size_categories:\n- n<1K", "- curated"):
        assert key in front, front
    d4rl = "D4RL score (100 * (R - random) / (expert - random), D4RL's hopper random and expert"
    for part in ("## Dynamics", "geom-size:torso_geom=0.125", "verified: over 500", "## Curation",
                 "Kept 100 of 400", "## Provenance", "content `", " torch threads)",
                 f"{d4rl} returns: -20.2723 and 3234.3)", "by the dataset's own"):  # fmt: skip
        assert part in card, part
    from safetensors.torch import load_file

    weights = load_file(folder / "scorer" / "model.safetensors")
    saved = read_tensors(scorer)
    assert weights.keys() == saved.keys()
    for name, tensor in saved.items():
        assert np.array_equal(weights[name].numpy(), tensor.numpy())


def test_verify_names_what_changed(bundle: tuple[Path, Path], tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(bundle[0], copy)
    runner = CliRunner()
    ok = runner.invoke(main, ["publish", "--verify", str(copy)])
    assert ok.exit_code == 0 and "match SHA256SUMS" in ok.output
    data = copy / "datasets" / CURATED / "data" / "main_data.hdf5"
    raw = bytearray(data.read_bytes())
    raw[len(raw) // 2] ^= 0x01  # one flipped bit
    data.write_bytes(bytes(raw))
    (copy / "scores.png").unlink()
    (copy / "extra.txt").write_text("slipped in")
    bad = runner.invoke(main, ["publish", "--verify", str(copy)])
    assert bad.exit_code == 2 and bad.output.count("\n") == 1, bad.output
    assert f"changed: datasets/{CURATED}/data/main_data.hdf5" in bad.output
    assert "missing: scores.png" in bad.output and "not listed: extra.txt" in bad.output


def test_verify_vouches_only_for_regular_files_of_a_marked_bundle(
    bundle: tuple[Path, Path], tmp_path: Path
) -> None:
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(bundle[0], copy)
    outside = tmp_path / "README.md"  # identical bytes, outside the bundle
    shutil.copy(copy / "README.md", outside)
    (copy / "README.md").unlink()
    (copy / "README.md").symlink_to(outside)
    linked = CliRunner().invoke(main, ["publish", "--verify", str(copy)])
    assert linked.exit_code == 2 and "not regular files: README.md" in linked.output
    (copy / "README.md").unlink()
    shutil.copy(outside, copy / "README.md")
    (copy / ".dynshift").unlink()
    unmarked = CliRunner().invoke(main, ["publish", "--verify", str(copy)])
    assert unmarked.exit_code == 2 and "no dynshift marker (.dynshift)" in unmarked.output
    assert unmarked.output.count("\n") == 1


@pytest.mark.parametrize(
    ("args", "env", "message"),
    [
        (["publish", "pub/none/x-v0", "--out", "{dir}/b"], {}, "no local dataset"),
        (["publish", CURATED, "--out", "{dir}/b", "--license", ""], {}, "not an SPDX license id"),
        (["publish", CURATED, "--out", "{dir}/b", "--license", "mit\nx: y"], {}, "not an SPDX"),
        (["publish", CURATED, "--out", "{dir}/b", "--license", "bogus-1.0"], {}, "e.g. cc-by-4.0"),
        (["publish", "--verify", "{dir}"], {}, "not a dynshift bundle"),
        (["publish", CURATED], {}, "give DATASET_ID and --out DIR"),
        (["publish", CURATED, "--out", "{dir}/b", "--to", "s3://x"], {}, "--to must be hf://ORG"),
        (["publish", CURATED, "--out", "{dir}/b", "--to", "hf://o"], {"HF_TOKEN": ""}, "HF_TOKEN"),
    ],
)  # fmt: skip
def test_bad_publish_input_is_one_line_and_writes_nothing(
    bundle: tuple[Path, Path], tmp_path: Path, args: list[str], env: dict, message: str,
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(bundle[0] / "datasets"))
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    result = CliRunner().invoke(main, [a.format(dir=tmp_path) for a in args])
    assert result.exit_code == 2 and result.output.count("\n") == 1, result.output
    assert message in result.output and list(tmp_path.iterdir()) == []
