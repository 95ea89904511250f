"""Behaviour policies as files (export, read, record with them) and the leaderboard built on
them, with a real tiny SB3 run, real MuJoCo rollouts and real Minari files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dynshift import data as D
from dynshift.cli import main
from dynshift.core.errors import DynshiftError
from dynshift.data.collect import CollectConfig, collect
from dynshift.data.policy_file import RECORD_KEY, actor_arrays, read_policy, shipped_policies
from dynshift.data.sac import SACRun
from dynshift.envs.base import get_base_env
from dynshift.filtering.select import select_top
from tests.helpers import TINY_SAC


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny SAC run's medium and expert policies as files under root/policies."""
    root = tmp_path_factory.mktemp("policies")
    mp = pytest.MonkeyPatch()
    mp.setenv("MINARI_DATASETS_PATH", str(root / "minari"))
    config = CollectConfig(env="hopper", quality="medium", size=200, sac=TINY_SAC)
    collect(config, "test/hop/medium-v0", root / "work")
    (root / "policies").mkdir()
    for quality in ("medium", "expert"):
        out = root / "policies" / f"hopper-{quality}.safetensors"
        result = CliRunner().invoke(
            main,
            [
                "export-policy",
                "test/hop/medium-v0",
                str(out),
                "--workdir",
                str(root / "work"),
                "--quality",
                quality,
            ],
        )
        assert result.exit_code == 0, result.output
    yield root
    mp.undo()


def test_a_policy_file_acts_as_its_checkpoint(made: Path) -> None:
    policy = read_policy(str(made / "policies" / "hopper-medium.safetensors"))
    run = SACRun(made / "work", "hopper", "", 0, TINY_SAC, "cpu")
    step = policy.record["checkpoint"]["step"]
    obs = np.random.default_rng(0).normal(size=(5, 11))
    np.testing.assert_allclose(policy.actor(obs), run.load_policy(step)(obs), atol=1e-6)
    assert policy.record["exported_from"]["dataset_id"] == "test/hop/medium-v0"
    assert policy.record["sac"]["total_steps"] == TINY_SAC.total_steps
    assert len(policy.sha256) == 64


def test_collect_with_a_policy_file_is_reproducible_and_says_so(made: Path) -> None:
    file = str(made / "policies" / "hopper-medium.safetensors")
    hashes = []
    for i in range(2):
        config = CollectConfig(
            env="hopper-morph", quality="medium", size=300, policy_file=file, label_target="hopper"
        )
        hashes.append(D.provenance(collect(config, f"test/morph/file{i}-v0", made / "none")))
    assert hashes[0]["content_sha256"] == hashes[1]["content_sha256"]
    assert hashes[0]["policy"]["policy_sha256"] == read_policy(file).sha256
    assert not (made / "none").exists()  # no SAC run was made or needed
    data = D.read_transitions(D.load("test/morph/file0-v0"))
    assert data.gaps is not None and data.gaps.mean() > 0
    # its expert reference is the shipped expert's measured return (its fresh evaluation where
    # the rule picked the best checkpoint), not its own run's
    expert = read_policy("hopper-expert")
    measured = expert.record.get("measured") or expert.record["checkpoint"]
    assert hashes[0]["ref_max_score"] == measured["return"]
    assert hashes[0]["ref_max_source"].startswith(
        f"measured: shipped hopper-expert (sha256 {expert.sha256[:12]}"
    )
    assert hashes[0]["d4rl_ref_max_score"] == 3234.3  # D4RL's, beside it


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--behaviour-from", "test/hop/medium-v0"],
            "records its own policy; drop --behaviour-from",
        ),
        (["--quality", "expert"], "holds a medium policy; use --quality medium"),
        (["--policy-file", "no-such-policy"], "no such file or shipped policy (shipped:"),
    ],
)
def test_bad_policy_files_are_one_line(made: Path, args: list[str], message: str) -> None:
    base = ["collect", "--env", "hopper", "--quality", "medium", "--dataset-id", "test/x/y-v0"]
    base += ["--policy-file", str(made / "policies" / "hopper-medium.safetensors")]
    result = CliRunner().invoke(main, base + args)
    assert result.exit_code == 2 and message in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_a_file_that_is_not_a_policy_is_refused(made: Path, tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.safetensors"
    bogus.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00not json at all!")
    with pytest.raises(Exception, match="not a dynshift policy file"):
        read_policy(str(bogus))


COLLECT = ("collect", "--env", "hopper", "--quality", "medium", "--dataset-id", "test/x/y-v0")


def _damaged(tmp_path: Path, edit) -> Path:  # type: ignore[no-untyped-def]
    """A shipped policy file with its arrays or record changed by `edit` (in place)."""
    from safetensors.numpy import save

    policy = read_policy("hopper-medium")
    arrays = actor_arrays(policy.actor)
    record = {"format": 1, **policy.record}
    edit(arrays, record)
    out = tmp_path / "damaged.safetensors"
    out.write_bytes(save(arrays, metadata={RECORD_KEY: json.dumps(record)}))
    return out


def _nan_weight(arrays: dict, record: dict) -> None:  # type: ignore[type-arg]
    arrays["layer1.weight"][3, 4] = np.nan


def _nan_bound(arrays: dict, record: dict) -> None:  # type: ignore[type-arg]
    arrays["action_high"][0] = np.nan


def _inner_shape(arrays: dict, record: dict) -> None:  # type: ignore[type-arg]
    arrays["layer1.weight"] = np.zeros((100, 256), np.float32)


def _no_env(arrays: dict, record: dict) -> None:  # type: ignore[type-arg]
    del record["env"]


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (_nan_weight, "layer1.weight holds float32 values that are not all finite"),
        (_nan_bound, "action_high holds float32 values that are not all finite"),
        (_inner_shape, "layer1's weight (100, 256) and bias (256,) do not follow a layer"),
        (_no_env, "its record has no env (text)"),
    ],
)
def test_damaged_policy_files_are_refused_on_load(tmp_path: Path, edit, message: str) -> None:  # type: ignore[no-untyped-def]
    result = CliRunner().invoke(
        main,
        [*COLLECT, "--policy-file", str(_damaged(tmp_path, edit)), "--size", "50"],
    )
    assert result.exit_code == 2 and message in result.output, result.output
    assert len(result.output.strip().splitlines()) == 1


def test_a_record_nested_past_the_limit_is_refused(tmp_path: Path) -> None:
    from safetensors.numpy import save

    arrays = actor_arrays(read_policy("hopper-medium").actor)
    deep = "[" * 100_000 + "]" * 100_000
    out = tmp_path / "deep.safetensors"
    out.write_bytes(save(arrays, metadata={RECORD_KEY: deep}))
    with pytest.raises(DynshiftError, match="nests deeper than 32 levels"):
        read_policy(str(out))


def test_shipped_policies_are_policy_files() -> None:
    for name in shipped_policies():
        policy = read_policy(name)
        assert policy.record["env"] == name.split("-")[0]
        assert policy.record["quality"] == name.split("-", 1)[1]


def test_shipped_pairs_from_expert_units_meet_the_bar() -> None:
    """An expert the expert rule chose (it records its fresh return) scores at least 70 on
    D4RL's scale on those episodes, and its medium, of the same run, returns a quarter to a
    half of it on the same episodes (the experts issue's bar)."""
    checked = []
    for name in shipped_policies():
        expert = read_policy(name)
        if expert.record["quality"] != "expert":
            continue
        base = get_base_env(expert.record["env"])
        fresh = expert.record["measured"]["return"]
        assert 100 * (fresh - base.d4rl_random) / (base.d4rl_expert - base.d4rl_random) >= 70
        medium = read_policy(name.replace("-expert", "-medium"))
        assert medium.record["sac_run"] == expert.record["sac_run"]
        assert medium.record["measured"]["episodes"] == expert.record["measured"]["episodes"]
        assert fresh / 4 <= medium.record["measured"]["return"] <= fresh / 2
        checked.append(name)
    assert checked == [n for n in shipped_policies() if n.endswith("-expert")]  # every one


# measured by pipelines/pair_returns.py; rerun it whenever a shipped policy changes
PAIR_RETURNS = Path(__file__).parents[1] / "docs/results/experts/collect-returns.json"


def test_shipped_pairs_meet_the_bar_on_collect_rollouts() -> None:
    """The experts issue's bar on its own measure: `collect --policy-file` (sampled actions)
    scores every shipped expert at 70 or more on D4RL's scale, and its medium returns a
    quarter to a half of it. The record must be of the very files shipped."""
    record = json.loads(PAIR_RETURNS.read_text())
    rows = {row["policy"]: row for row in record["policies"]}
    assert set(rows) == set(shipped_policies())
    for name in shipped_policies():
        assert rows[name]["sha256"] == read_policy(name).sha256, f"{name}: rerun pair_returns.py"
    envs = {row["env"] for row in rows.values()}
    for env in envs:
        expert, medium = rows[f"{env}-expert"], rows[f"{env}-medium"]
        assert expert["d4rl_score"]["mean"] >= 70, env
        assert 1 / 4 <= medium["return"]["mean"] / expert["return"]["mean"] <= 1 / 2, env


class NearestTargetState:
    """An outside scorer (module:attr): minus the distance of s to the target's mean state."""

    name = "nearest-state"

    def __init__(self, seed: int) -> None:
        self.seed = seed

    def fit(self, target: D.Transitions, source: D.Transitions) -> None:
        self.mean = target.observations.mean(axis=0)

    def score(self, data: D.Transitions) -> np.ndarray:
        return -np.linalg.norm(data.observations - self.mean, axis=1)


def test_the_leaderboard_judges_every_kind_of_scorer_and_resumes(made: Path) -> None:
    out = made / "board"
    args = ["leaderboard", "--policies", str(made / "policies"), "--out", str(out)]
    args += ["--size", "400", "--seeds", "2", "--case", "hopper/morph-paper"]
    args += ["--case", "hopper/behaviour-broken"]
    for scorer in ("oracle", "random", "tests.test_policy_files:NearestTargetState"):
        args += ["--scorer", scorer]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    rows = json.loads((out / "results.json").read_text())
    assert len(rows) == 2 * (2 * 2 + 1)  # oracle is deterministic: seed 0 only
    assert {r["precision"] for r in rows if r["scorer"] == "oracle"} == {1.0}
    mixed = [r for r in rows if r["case"] == "hopper/behaviour-broken"]
    assert min(r["random_precision"] for r in mixed) >= 0.5  # the stock half has gap 0
    assert all(len(r["made_with"]["source_sha256"]) == 64 for r in rows)
    table = (out / "leaderboard.md").read_text()
    assert table.splitlines()[2].startswith("| 1 | `oracle` |")
    assert "the default's rule picks" in result.output  # the one scorer that needs no labels
    assert (out / "leaderboard.png").stat().st_size > 0
    again = CliRunner().invoke(main, args)
    assert "0 rows to measure" in again.output
    merged = made / "merged"  # boards measured elsewhere, shown as one, nothing measured
    only = ["leaderboard", "--table-only", "--merge", str(out), "--out", str(merged)]
    shown = CliRunner().invoke(main, [*only, "--case", "hopper/mass-paper"])
    assert shown.exit_code == 0 and "rows to measure" not in shown.output, shown.output
    assert (merged / "leaderboard.md").read_text() == table
    assert json.loads((merged / "results.json").read_text()) == rows


def test_leaderboard_bad_input_is_one_line(made: Path) -> None:
    for args, message in [
        (["--scorer", "bogus"], "unknown scorer 'bogus'; valid: "),
        (["--case", "hopper/nothing"], "unknown case hopper/nothing; valid: "),
        (["--scorer", "no.such.module:X"], "cannot import it"),
    ]:
        result = CliRunner().invoke(main, ["leaderboard", "--out", str(made / "x"), *args])
        assert result.exit_code == 2 and message in result.output, result.output
        assert not (made / "x").exists()


def test_precision_of_a_selection_is_judged_on_the_best_subset() -> None:
    keep, _ = select_top(np.array([3.0, 2.0, 1.0, 0.0]), 0.5)
    assert keep.tolist() == [True, True, False, False]
