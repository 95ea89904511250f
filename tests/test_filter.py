"""IGDF filtering: selection rules, a synthetic task with known truth, the CLI on real files."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import minari
import numpy as np
import pytest
from click.testing import CliRunner

import dynshift
from dynshift import DynshiftError
from dynshift import data as D
from dynshift.cli import main
from dynshift.data.rollouts import random_policy, rollout
from dynshift.filtering.report import composition_line, saturation_note, separation_note
from dynshift.filtering.select import (
    composition,
    label_agreement,
    roc_auc,
    segments,
    select_top,
)
from dynshift.scoring import DEFAULT_SCORER, SCORERS, load_scorer, make_scorer
from dynshift.scoring.contrastive import TAU_RANGE, TAU_START, ContrastiveConfig, ContrastiveScorer
from tests.helpers import random_data, step_info, write_random


def synthetic(n: int, shifted: bool, seed: int) -> D.Transitions:
    """s' = A s + B a + noise; the shifted domain uses another A."""
    rng = np.random.default_rng(100)
    a_matrix = 0.9 * np.eye(6) + 0.05 * rng.normal(size=(6, 6))
    b_matrix = 0.5 * rng.normal(size=(6, 2))
    if shifted:
        a_matrix = a_matrix + 0.3 * rng.normal(size=(6, 6))
    r = np.random.default_rng(seed)
    s, a = r.normal(size=(n, 6)), r.uniform(-1, 1, (n, 2)).astype(np.float32)
    s_next = s @ a_matrix.T + a @ b_matrix.T + 0.05 * r.normal(size=(n, 6))
    timeouts = np.zeros(n, dtype=bool)
    timeouts[99::100] = True
    return D.Transitions(s, a, np.zeros(n), s_next, np.zeros(n, dtype=bool), timeouts)


@pytest.fixture(scope="module")
def task() -> tuple[D.Transitions, D.Transitions, np.ndarray]:
    target = synthetic(3000, False, 1)
    source = D.concatenate([synthetic(3000, False, 2), synthetic(3000, True, 3)])
    truth = np.r_[np.ones(3000, dtype=bool), np.zeros(3000, dtype=bool)]
    return target, source, truth


def precision(scores: np.ndarray, truth: np.ndarray, xi: float = 0.5) -> float:
    keep, _ = select_top(scores, xi)
    return float((keep & truth).sum() / keep.sum())


def test_trained_filters_keep_the_matching_dynamics(task) -> None:
    target, source, truth = task
    results = {}
    for name in ("igdf", "igdf-binary", "igdf-tau-both", "dara", "model"):
        scorer = make_scorer(name, overrides={"updates": "1500"})
        scorer.fit(target, source)
        results[name] = precision(scorer.score(source), truth)
    assert min(results.values()) > 0.85, results
    untrained = ContrastiveScorer(ContrastiveConfig(updates=1))  # updates must be >= 1
    untrained.fit(target, source)
    assert precision(untrained.score(source), truth) < results["igdf"] - 0.2
    rand = make_scorer("random")
    rand.fit(target, source)
    assert abs(precision(rand.score(source), truth) - 0.5) < 0.05


def test_igdf_scores_lie_in_its_range_and_report_i_nce(task) -> None:
    target, source, _ = task
    scorer = make_scorer("igdf", overrides={"updates": "300"})
    report = scorer.fit(target, source)
    scores = scorer.score(source)
    assert scores.min() >= np.exp(-1) - 1e-6 and scores.max() <= np.e + 1e-6
    assert report.metrics["I_NCE"] == pytest.approx(np.log(127) - report.metrics["L_NCE"])
    assert report.metrics["held_out_transitions"] == 300
    assert report.losses[-1] < report.losses[0]


def test_a_learned_temperature_stays_in_range_and_the_score_in_the_papers(task) -> None:
    target, source, _ = task
    scorer = make_scorer("igdf-tau-both", overrides={"updates": "300"})
    scorer.fit(target, source)
    tau = float(scorer.nets["temperature"]().detach())
    assert TAU_RANGE[0] < tau < TAU_RANGE[1] and tau != pytest.approx(TAU_START, abs=1e-3)
    scores = scorer.score(source)  # h = exp(phi^T psi), the temperature only shapes training
    assert scores.min() >= np.exp(-1) - 1e-6 and scores.max() <= np.e + 1e-6


def test_dara_builds_the_sas_classifier_on_the_sa_one_with_the_gradient_stopped(task) -> None:
    import torch
    import torch.nn.functional as F

    target, source, _ = task
    scorer = make_scorer("dara", overrides={"updates": "5"})
    scorer.fit(target, source)
    assert isinstance(scorer.optimiser([torch.nn.Parameter(torch.zeros(1))]), torch.optim.RMSprop)
    s, a, s_next = (
        torch.as_tensor(x[:64], dtype=torch.float32)
        for x in (source.observations, source.actions, source.next_observations)
    )
    for net in scorer.nets.values():
        net.zero_grad(set_to_none=True)
    logit_sas, _ = scorer._logits(s, a, s_next)
    F.binary_cross_entropy_with_logits(logit_sas, torch.ones(64)).backward()
    assert all(p.grad is None or not p.grad.any() for p in scorer.nets["sa"].parameters())
    delta = scorer.score(source)
    assert np.abs(delta).max() <= scorer.config.logit_bound


@pytest.mark.parametrize("name", sorted(set(SCORERS) - {"oracle"}))
def test_saved_scorers_reload_to_the_same_scores(task, name: str, tmp_path: Path) -> None:
    target, source, _ = task
    overrides = {"random": {}, "otdf": {"iterations": "5"}}.get(name, {"updates": "20"})
    scorer = make_scorer(name, overrides=overrides)
    scorer.fit(target, source)
    scorer.save(tmp_path / "model")
    files = sorted(p.name for p in (tmp_path / "model").iterdir())
    assert files == [".dynshift", "config.json", "weights.pt"]
    np.testing.assert_array_equal(
        load_scorer(tmp_path / "model").score(source), scorer.score(source)
    )


def test_select_top_keeps_exactly_round_xi_n_with_deterministic_ties() -> None:
    scores = np.array([3.0, 1.0, 3.0, 2.0, 3.0, 0.0])
    keep, threshold = select_top(scores, 0.5)
    assert keep.tolist() == [True, False, True, False, True, False] and threshold == 3.0
    keep, _ = select_top(scores, 1 / 3)
    assert keep.tolist() == [True, False, True, False, False, False]  # earlier ties first
    assert select_top(scores, 1.0)[0].all()
    for bad in (0.0, -0.1, 1.5, float("nan")):
        with pytest.raises(DynshiftError, match=r"xi must be in \(0, 1\]"):
            select_top(scores, bad)


def test_segments_end_in_truncations_unless_terminal() -> None:
    n = 8
    terminals = np.zeros(n, dtype=bool)
    terminals[3] = True
    timeouts = np.zeros(n, dtype=bool)
    timeouts[-1] = True
    obs = np.arange(n, dtype=float)[:, None]
    data = D.Transitions(obs, np.zeros((n, 1)), np.zeros(n), obs + 1, terminals, timeouts)
    keep = np.array([True, True, False, True, True, True, False, True])
    part, index = segments(data, keep)
    assert index.tolist() == [0, 1, 3, 4, 5, 7]
    assert part.terminals.tolist() == [False, False, True, False, False, False]
    assert part.timeouts.tolist() == [False, True, False, False, True, True]
    assert [b - a for a, b in part.episode_bounds()] == [2, 1, 2, 1]


def test_roc_auc_handles_ties() -> None:
    assert roc_auc(np.array([2.0, 3.0]), np.array([0.0, 1.0])) == 1.0
    assert roc_auc(np.array([1.0]), np.array([1.0])) == 0.5


# --- the command on real Minari files -----------------------------------------------------


@pytest.fixture
def real(tmp_path: Path, minari_root: Path) -> Path:
    write_random("test/hopper/random-v0", "hopper", 600, refs=(0.0, 1.0))
    write_random("test/hopper-morph/random-v0", "hopper-morph", 1500, refs=(0.0, 1.0))
    return tmp_path


ARGS = [
    "filter",
    "--source",
    "test/hopper-morph/random-v0",
    "--target",
    "test/hopper/random-v0",
    "--set",
    "updates=50",
]


def test_filter_segments_with_report_and_saved_model(real: Path) -> None:
    result = CliRunner().invoke(
        main,
        [
            *ARGS,
            "--xi",
            "0.25",
            "--output",
            "test/curated-v0",
            "--report",
            str(real / "report"),
            "--save-model",
            str(real / "model"),
        ],
    )
    assert result.exit_code == 0, result.output
    curated = minari.load_dataset("test/curated-v0")
    assert curated.total_steps == 375
    scores = step_info(curated, "igdf_score")
    prov = D.provenance(curated)["filter"]
    assert len(scores) == 375 and scores.min() >= prov["threshold"]
    assert prov["kept"] == 375 and prov["source"]["id"] == "test/hopper-morph/random-v0"
    assert prov["scorer"]["scorer"] == DEFAULT_SCORER and prov["scorer"]["updates"] == 50
    assert prov["fit"]["fit_seconds"] > 0 and len(prov["target"]["content_sha256"]) == 64
    assert {p.name for p in (real / "report").iterdir()} == {
        "scores.png",
        "kept_per_episode.png",
        "kept_per_episode.csv",
        "summary.md",
        ".dynshift",
    }
    summary = (real / "report" / "summary.md").read_text()
    assert (
        "- training: " in summary
        and "- the kept rows besides their dynamics: mean reward" in summary
    )
    assert prov["composition"]["kept"]["reward"] == pytest.approx(
        float(np.mean(np.concatenate([e.rewards for e in curated.iterate_episodes()])))
    )
    assert curated.recover_environment().unwrapped.model.geom("torso_geom").size[0] == 0.125
    again = CliRunner().invoke(
        main,
        [*ARGS, "--xi", "0.25", "--output", "test/again-v0", "--load-model", str(real / "model")],
    )
    assert again.exit_code == 0, again.output
    np.testing.assert_array_equal(
        step_info(minari.load_dataset("test/again-v0"), "igdf_score"), scores
    )


def test_filter_annotate_keeps_every_episode(real: Path) -> None:
    result = CliRunner().invoke(
        main,
        [
            *ARGS,
            "--xi",
            "0.5",
            "--mode",
            "annotate",
            "--output",
            "test/annotated-v0",
            "--scorer",
            "dara",
        ],
    )
    assert result.exit_code == 0, result.output
    annotated = minari.load_dataset("test/annotated-v0")
    source = minari.load_dataset("test/hopper-morph/random-v0")
    assert annotated.total_steps == 1500 and annotated.total_episodes == source.total_episodes
    assert step_info(annotated, "keep").sum() == 750


def test_bad_input_is_refused_before_training(real: Path, monkeypatch) -> None:
    env = dynshift.make_env("walker2d")
    walker = rollout(env, random_policy(env, 0), 100, seed=0)
    info = D.DatasetInfo(env.spec, env.spec, 0.0, 1.0, "test", {}, algorithm_name="random")
    D.write_dataset("test/walker-v0", walker, info)
    D.write_dataset("test/walker-nan-v0", walker, info)  # dynshift writes no NaN: a foreign
    path = Path(D.load("test/walker-nan-v0").storage.data_path) / "main_data.hdf5"
    with h5py.File(path, "a") as f:  # writer's dataset holds one, which filter must refuse
        f["episode_0/observations"][5, 2] = np.nan
    base = ["filter", "--target", "test/hopper/random-v0", "--output", "test/out-v0"]
    cases = [
        (["--source", "test/hopper-morph/random-v0", "--xi", "0"], "xi must be in (0, 1]"),
        (["--source", "test/hopper-morph/random-v0", "--xi", "1.5"], "xi must be in (0, 1]"),
        (["--source", "test/walker-v0"], "observation sizes differ: target 11, source 17"),
        (["--source", "test/nope-v0"], "no local dataset 'test/nope-v0'"),
        (
            ["--source", "test/hopper-morph/random-v0", "--set", "width=3"],
            "unknown scorer setting 'width'",
        ),
    ]
    for extra, message in cases:
        result = CliRunner().invoke(main, [*base, *extra])
        assert result.exit_code == 2 and message in result.stderr, result.output
    result = CliRunner().invoke(
        main,
        [
            "filter",
            "--source",
            "test/walker-nan-v0",
            "--target",
            "test/walker-v0",
            "--output",
            "test/out-v0",
        ],
    )
    assert result.exit_code == 2 and "NaN or inf in observations" in result.stderr
    assert not D.dataset_exists("test/out-v0")
    ok = CliRunner().invoke(main, [*ARGS, "--output", "test/out-v0"])
    assert ok.exit_code == 0
    exists = CliRunner().invoke(main, [*ARGS, "--output", "test/out-v0"])
    assert exists.exit_code == 2 and "exists; pass --force" in exists.stderr
    meta = json.loads(minari.load_dataset("test/out-v0").storage.metadata["dynshift"])
    assert meta["filter"]["xi"] == 0.25


def _quantiles(median: float, q05: float, q95: float) -> dict[str, float]:
    return {"median": median, "q05": q05, "q95": q95}


def test_the_report_flags_source_scores_piled_at_one_value() -> None:
    saturated = {  # the reduced reproduction's igdf scorer: all source scores near 1/e
        "scores": _quantiles(0.36796, 0.36791, 0.36808),
        "target_scores": _quantiles(2.71825, 2.71803, 2.71827),
    }
    graded = {
        "scores": _quantiles(0.9, 0.4, 2.2),
        "target_scores": _quantiles(2.5, 1.0, 2.7),
    }
    assert "saturated" in saturation_note(saturated)
    assert saturation_note(graded) is None


def test_near_perfect_separation_names_the_behaviour_gap_and_its_remedy() -> None:
    note = separation_note({"separation_auc": 0.998})
    assert note is not None and "behaviour gap" in note and "states the shift" in note
    assert "--behaviour-from" in separation_note({"separation_auc": 0.998})
    assert separation_note({"separation_auc": 0.97}) is None
    scores = np.array([0.9, 0.1, 0.5, 0.2])
    measured = label_agreement(scores, gaps=np.array([0.0, 0.3, 0.0, 0.2]), keep=scores > 0.4)
    assert measured["precision"] == 1.0 and measured["kept_mean_gap"] == 0.0
    assert measured["spearman_score_vs_negative_gap"] == pytest.approx(0.9486832980505138)


def test_the_report_says_what_the_kept_rows_hold_besides_their_dynamics() -> None:
    data = random_data(4, "hopper", 0)
    data.rewards[:] = [1.0, 2.0, 3.0, 6.0]
    data.terminals[:] = [False, False, True, True]
    held = composition(data, np.array([False, False, True, True]), data)
    assert held["kept"] == {"reward": 4.5, "terminal": 1.0}
    assert held["source"] == held["target"] == {"reward": 3.0, "terminal": 0.5}
    line = composition_line({"composition": held})
    assert line is not None and "mean reward 4.5 (source 3, target 3)" in line
    assert "terminal share 100.00% (source 50.00%, target 50.00%)" in line
    assert composition_line({}) is None  # a record made before it was kept
