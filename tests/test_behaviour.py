"""Behaviour-matched sources and return-band checkpoints, with real SB3 runs and Minari files."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dynshift import DynshiftError
from dynshift import data as D
from dynshift.cli import main
from dynshift.data.collect import CollectConfig, collect
from tests.helpers import TINY_SAC, write_random

TINY = replace(TINY_SAC, eval_every=100)


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("behaviour")
    mp = pytest.MonkeyPatch()
    mp.setenv("MINARI_DATASETS_PATH", str(root / "minari"))
    for quality in ("medium", "replay"):
        config = CollectConfig(env="hopper", quality=quality, size=300, sac=TINY)
        collect(config, f"test/hop/{quality}-v0", root / "work")
    yield root
    mp.undo()


def test_behaviour_from_records_the_shifted_env_with_the_targets_policy(work: Path) -> None:
    config = CollectConfig(
        env="hopper-morph",
        quality="medium",
        size=300,
        sac=TINY,
        behaviour_from="test/hop/medium-v0",
    )
    source = collect(config, "test/morph/medium-v0", work / "work")
    assert [p.name.split("-seed")[0] for p in (work / "work").iterdir()] == ["hopper"]
    prov, target_prov = D.provenance(source), D.provenance(D.load("test/hop/medium-v0"))
    assert prov["behaviour_from"]["sac_run"] == target_prov["sac_run"] == prov["sac_run"]
    assert prov["medium_checkpoint"] == target_prov["medium_checkpoint"]
    assert prov["shift"] != "" and source.spec.env_spec.id == "dynshift/Hopper-morph-v0"
    target, shifted = (D.read_transitions(d) for d in (D.load("test/hop/medium-v0"), source))
    # same seeds, same policy: the first observation and the first action agree exactly
    np.testing.assert_array_equal(target.observations[0], shifted.observations[0])
    np.testing.assert_array_equal(target.actions[0], shifted.actions[0])
    assert not np.array_equal(target.next_observations[0], shifted.next_observations[0])


def test_a_return_band_picks_the_closest_checkpoint(work: Path) -> None:
    run_evals = _evals(work)
    wanted = run_evals[1]
    config = CollectConfig(
        env="hopper", quality="medium", size=200, sac=TINY, medium_return=wanted["return"] + 0.01
    )
    prov = D.provenance(collect(config, "test/hop/band-v0", work / "work"))
    assert prov["medium_checkpoint"] == wanted and "closest to return" in prov["medium_rule"]
    mean = D.summary("test/hop/band-v0")["return"]["mean"]
    config = CollectConfig(
        env="hopper", quality="medium", size=200, sac=TINY, medium_return_from="test/hop/band-v0"
    )
    prov = D.provenance(collect(config, "test/hop/match-v0", work / "work"))
    closest = min(run_evals, key=lambda e: abs(e["return"] - mean))
    assert prov["medium_checkpoint"] == closest
    assert prov["medium_return_from"] == {"dataset_id": "test/hop/band-v0", "mean": mean}
    config = CollectConfig(
        env="hopper-morph", quality="medium", size=100, sac=TINY, behaviour_from="test/hop/band-v0"
    )
    prov = D.provenance(collect(config, "test/morph/band-v0", work / "work"))
    assert prov["medium_checkpoint"] == wanted  # the band dataset's own checkpoint


def _evals(work: Path) -> list[dict]:
    import json

    (run,) = (work / "work").glob("hopper-seed0-*")
    return json.loads((run / "run.json").read_text())["evals"]


@pytest.mark.parametrize(
    ("behaviour", "message"),
    [
        ("test/hop/replay-v0", "is a replay buffer"),
        ("test/hop/foreign-v0", "has no recorded policy"),
    ],
)
def test_behaviour_from_without_a_fixed_policy_is_refused(
    work: Path, behaviour: str, message: str
) -> None:
    if not D.dataset_exists("test/hop/foreign-v0"):
        write_random("test/hop/foreign-v0", "hopper", n=100)
    args = ["collect", "--env", "hopper-morph", "--quality", "medium", "--size", "100"]
    args += ["--behaviour-from", behaviour, "--dataset-id", "test/morph/bad-v0"]
    result = CliRunner().invoke(main, [*args, "--workdir", str(work / "work")])
    assert result.exit_code == 2 and message in result.output, result.output
    assert result.output.count("\n") == 1 and not D.dataset_exists("test/morph/bad-v0")


def test_a_behaviour_run_missing_from_the_workdir_and_bad_combinations(
    work: Path, tmp_path: Path
) -> None:
    config = CollectConfig(
        env="hopper-morph", quality="medium", size=100, behaviour_from="test/hop/medium-v0"
    )
    with pytest.raises(DynshiftError, match="is not finished in --workdir"):
        collect(config, "test/morph/none-v0", tmp_path)
    with pytest.raises(DynshiftError, match="replay buffer"):
        CollectConfig(env="hopper-morph", quality="replay", behaviour_from="test/hop/medium-v0")
    with pytest.raises(DynshiftError, match="uses that dataset's medium checkpoint"):
        collect(replace(config, medium_return=5.0), "test/morph/none-v0", tmp_path)
    with pytest.raises(DynshiftError, match="not both"):
        CollectConfig(env="hopper", quality="medium", medium_return=1.0, medium_return_from="x")
    assert not D.dataset_exists("test/morph/none-v0")


def test_the_medium_rule_holds_when_every_return_is_negative() -> None:
    """A short HalfCheetah run ends below 0: fraction x expert is then above the expert."""
    from dynshift.data.qualities import medium_checkpoint
    from dynshift.data.sac import RunState

    evals = [
        {"step": s, "return": r, "std": 0.0} for s, r in ((200, -1.5), (400, -1.0), (600, -2.6))
    ]
    state = RunState(600, evals)
    assert medium_checkpoint(state, 1 / 3)["step"] == 400  # the best stands in
    rising = RunState(600, [{**e, "return": r} for e, r in zip(evals, (10, 40, 90), strict=True)])
    assert medium_checkpoint(rising, 1 / 3)["step"] == 400  # the first at >= 30
