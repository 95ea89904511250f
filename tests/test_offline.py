"""IQL with the IGDF add-on: losses, the sampler's exact selection, DARA's relabel, the CLI."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from dynshift import DynshiftError
from dynshift import data as D
from dynshift.cli import main
from dynshift.offline.iql import IQL, IQLConfig, reward_factor
from dynshift.offline.methods import Arrays, Sampler, dara_rewards
from dynshift.scoring import make_scorer
from tests.helpers import random_data, write_random


def hopper_data(n: int, preset: str = "hopper", seed: int = 0) -> D.Transitions:
    return random_data(n, preset, seed)


def arrays(data: D.Transitions) -> Arrays:
    return Arrays.of(data, data.observations.mean(0), data.observations.std(0) + 1e-6)


def _losses(model: IQL, v: torch.nn.Module, actor: torch.nn.Module, batch: dict) -> tuple:
    """V's expectile loss and the AWR loss of (v, actor) against `model`'s final Q."""
    from dynshift.offline.iql import expectile_loss

    with torch.no_grad():
        q = model.q_target(batch["s"], batch["a"])
        adv = q - v(batch["s"])[:, 0]
        weights = torch.exp(3.0 * (q - model.v(batch["s"])[:, 0])).clamp(max=100)
        log_prob = actor.distribution(batch["s"]).log_prob(batch["a"]).sum(1)
        return float(expectile_loss(adv, 0.7)), float((weights * -log_prob).mean())


def test_iql_losses_fall_on_a_tiny_task() -> None:
    data = hopper_data(2000)
    sampler = Sampler("target-only", arrays(data), None, batch=128, seed=0)
    model = IQL(IQLConfig(steps=600, batch=128, hidden=(64, 64)), 11, 3)
    fresh = IQL(IQLConfig(steps=600, batch=128, hidden=(64, 64), seed=1), 11, 3)
    history = [model.update(sampler.sample()) for _ in range(600)]
    first = np.mean([h["q_loss"] for h in history[:50]])
    assert np.mean([h["q_loss"] for h in history[-50:]]) < 0.5 * first
    # V and the actor chase a moving Q, so compare against untrained ones on the final Q.
    batch = sampler.sample()
    v_trained, actor_trained = _losses(model, model.v, model.actor, batch)
    v_fresh, actor_fresh = _losses(model, fresh.v, fresh.actor, batch)
    assert v_trained < 0.5 * v_fresh and actor_trained < actor_fresh


def test_igdf_sampler_keeps_the_top_xi_with_weights_alpha_h() -> None:
    target, source = arrays(hopper_data(500)), arrays(hopper_data(3000, "hopper-morph", 1))
    scores = np.random.default_rng(0).random(len(source)) + 0.5
    for xi in (0.25, 0.5, 0.75, 0.3):
        sampler = Sampler(
            "igdf", target, source, batch=256, seed=1, scores=scores, xi=xi, alpha=2.0
        )
        gen = torch.Generator().manual_seed(1)
        batch = sampler.sample()
        n_source = round(256 / (2 * xi))
        assert len(batch["weight"]) == 128 + round(xi * n_source)
        # replay the draws to know the candidates, and check the kept are the best of them
        torch.randint(len(target), (128,), generator=gen)
        candidates = torch.randint(len(source), (n_source,), generator=gen).numpy()
        kept = batch["source_index"].numpy()
        assert set(kept) <= set(candidates)
        assert scores[kept].min() >= np.sort(scores[candidates])[::-1][len(kept) - 1]
        np.testing.assert_allclose(batch["weight"][128:].numpy(), 2.0 * scores[kept], rtol=1e-6)
        assert (batch["weight"][:128] == 1).all()
        np.testing.assert_array_equal(batch["s"][128:].numpy(), source.s[kept].numpy())


def test_dara_relabel_matches_the_formula() -> None:
    rewards, delta = np.array([1.0, 2.0, 3.0]), np.array([-50.0, 0.5, 20.0])
    np.testing.assert_allclose(dara_rewards(rewards, delta), [1 - 1.0, 2 + 0.05, 3 + 1.0])
    np.testing.assert_allclose(dara_rewards(rewards, delta, eta=1.0, clip=1.0), [0, 2.5, 4])


def test_reward_factor_maps_the_spread_of_episode_returns_onto_the_multiplier() -> None:
    # three episodes (a terminal, a timeout, and rows cut by the end of the data)
    rewards = np.array([1.0, 2.0, 3.0, 10.0, 10.0, 10.0, 10.0, 0.5, 0.5])
    ends = np.zeros(9, dtype=bool)
    ends[[2, 6]] = True
    returns = _flat(rewards, terminals=ends & (rewards < 5), timeouts=ends & (rewards > 5))
    np.testing.assert_allclose(returns, [6.0, 40.0, 1.0])
    factor, rule = reward_factor(IQLConfig(), returns)
    assert factor == pytest.approx(1000 / 39) and "spread of the target's 3 episode" in rule
    assert reward_factor(IQLConfig(reward_multiplier=10), returns)[0] == pytest.approx(10 / 39)
    assert reward_factor(IQLConfig(reward_scaling="none"), returns)[0] == 1.0
    # one episode (or equal returns): no spread, so no scaling, and the rule says so
    ends = np.array([False, True, False, True])
    factor, rule = reward_factor(IQLConfig(), _flat(np.ones(4), ends, np.zeros(4, dtype=bool)))
    assert factor == 1.0 and "no spread to scale by" in rule
    with pytest.raises(DynshiftError, match="valid: none, returns"):
        IQLConfig(reward_scaling="minmax")
    with pytest.raises(DynshiftError, match="log_std_min"):
        IQLConfig(log_std_min=-30)


def _flat(rewards: np.ndarray, terminals: np.ndarray, timeouts: np.ndarray) -> np.ndarray:
    """The episode returns of flat rows with these rewards and episode ends."""
    n = len(rewards)
    data = D.Transitions(
        np.zeros((n, 11)), np.zeros((n, 3), dtype=np.float32), rewards, np.zeros((n, 11)),
        terminals, timeouts,
    )  # fmt: skip
    return data.episode_returns()


def test_bc_is_the_actor_update_with_every_weight_one() -> None:
    data = hopper_data(500)
    batch = {**arrays(data).rows(torch.arange(64)), "weight": torch.ones(64)}
    config = IQLConfig(steps=10, batch=64, hidden=(32, 32))
    bc, iql = IQL(config, 11, 3, cloning=True), IQL(config, 11, 3)
    with torch.no_grad():
        expected = float(-bc.actor.distribution(batch["s"]).log_prob(batch["a"]).sum(1).mean())
    assert bc.update(batch)["actor_loss"] == pytest.approx(expected, rel=1e-6)
    assert iql.update(batch)["actor_loss"] != pytest.approx(expected, rel=1e-3)


def test_the_actor_is_weighted_by_the_advantage_under_the_updated_v() -> None:
    """The original (V, then the actor, then Q) and d3rlpy (Q and V, then the actor) both weigh
    the actor's regression by Q_target - V with V already stepped on the batch."""
    data = hopper_data(500)
    batch = {**arrays(data).rows(torch.arange(64)), "weight": torch.ones(64)}
    config = IQLConfig(steps=10, batch=64, hidden=(32, 32), lr=1e-2, beta=10.0)
    model = IQL(config, 11, 3)
    with torch.no_grad():
        target_q = model.q_target(batch["s"], batch["a"])
        log_prob = model.actor.distribution(batch["s"]).log_prob(batch["a"]).sum(1)

    def actor_loss() -> float:
        with torch.no_grad():
            adv = target_q - model.v(batch["s"])[:, 0]
        weight = torch.exp(config.beta * adv).clamp(max=config.max_adv_weight)
        return float((weight * -log_prob).mean())

    before = actor_loss()  # V as initialised: the weights of the order before this fix
    reported = model.update(batch)["actor_loss"]  # V steps once, the actor after it
    assert reported == pytest.approx(actor_loss(), rel=1e-5)
    assert reported != pytest.approx(before, rel=1e-3)


@pytest.fixture
def data_root(tmp_path: Path, minari_root: Path) -> Path:
    write_random("test/hopper/random-v0", "hopper", 400, refs=(-20.0, 3000.0))
    write_random("test/hopper-morph/random-v0", "hopper-morph", 800, refs=(-20.0, 3000.0))
    return tmp_path


ARGS = [
    "train",
    "--target",
    "test/hopper/random-v0",
    "--steps",
    "40",
    "--eval-every",
    "20",
    "--eval-episodes",
    "1",
    "--iql",
    "hidden=32,32",
    "--iql",
    "batch=32",
]


@pytest.mark.parametrize("method", ["target-only", "bc", "mix", "balanced", "igdf", "dara"])
def test_train_writes_a_run_scored_in_the_target_env(data_root: Path, method: str) -> None:
    out = data_root / f"run-{method}"
    alone = method in ("target-only", "bc")
    source = [] if alone else ["--source", "test/hopper-morph/random-v0"]
    if method in ("igdf", "dara"):  # a tiny saved scorer, as `dynshift filter` would leave
        scorer = make_scorer(method, overrides={"updates": "20"})
        scorer.fit(hopper_data(400), hopper_data(800, "hopper-morph"))
        scorer.save(data_root / f"scorer-{method}")
        source += ["--scorer-model", str(data_root / f"scorer-{method}")]
    result = CliRunner().invoke(main, [*ARGS, *source, "--method", method, "--out", str(out)])
    assert result.exit_code == 0, result.output
    run = json.loads((out / "run.json").read_text())
    assert run["eval_env"] == "Hopper-v5" and run["method"] == method
    assert run["machine"]["arch"] and run["machine"]["torch_threads"] >= 1
    assert {"metrics.csv", "policy.pt", "curve.png", "run.json"} <= {p.name for p in out.iterdir()}
    rows = (out / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("step,normalised_score") and len(rows) == 3
    assert {"return_std", "length_mean", "length_min"} <= set(rows[0].split(","))
    if method in ("igdf", "dara"):
        assert run["config"]["scorer_model"].endswith(f"scorer-{method}")
    assert (run["source_shares"]["rows"] > 0) == (not alone)
    # the reward factor is the target's own: 1000 over the spread of its episode returns
    target = D.read_transitions(D.load("test/hopper/random-v0"))
    spread = np.ptp(target.episode_returns())
    assert run["reward_factor"] == pytest.approx(1000 / spread)
    assert run["config"]["iql"]["reward_scaling"] == "returns"
    policy = torch.load(out / "policy.pt", weights_only=True)  # states enter raw by default
    assert not policy["state_mean"].any() and (policy["state_std"] == 1).all()
    table = CliRunner().invoke(main, ["compare", str(out)]).stdout
    assert method in table and "(n=1)" in table


def test_compare_puts_every_method_of_a_task_on_one_row(data_root: Path) -> None:
    runs = []
    for method, seed in (("target-only", 0), ("mix", 0), ("mix", 1)):
        out = data_root / f"{method}-{seed}"
        args = [
            *ARGS,
            "--source",
            "test/hopper-morph/random-v0",
            "--method",
            method,
            "--seed",
            str(seed),
            "--out",
            str(out),
        ]
        assert CliRunner().invoke(main, args).exit_code == 0
        runs.append(str(out))
    table = CliRunner().invoke(main, ["compare", *runs, "--baseline", "mix"]).stdout
    lines = table.strip().splitlines()
    assert lines[0] == "| task | target-only | mix |" and len(lines) == 3
    assert "(n=2)" in lines[2] and "vs mix" in lines[2]


def test_compare_scores_the_last_evaluations_against_either_reference(data_root: Path) -> None:
    from dynshift.envs.base import get_base_env
    from dynshift.offline.compare import evaluations

    out = data_root / "run"
    args = [*ARGS, "--method", "target-only", "--out", str(out)]
    assert CliRunner().invoke(main, args).exit_code == 0
    run = json.loads((out / "run.json").read_text())
    assert run["reference_scores"] == {"ref_min_score": -20.0, "ref_max_score": 3000.0}
    rows = evaluations(out)
    hopper = get_base_env("hopper")

    def cell(*options: str) -> float:
        result = CliRunner().invoke(main, ["compare", str(out), *options])
        assert result.exit_code == 0, result.output
        return float(result.stdout.splitlines()[2].split("|")[2].split("+-")[0])

    assert cell() == pytest.approx(rows[-1]["normalised_score"], abs=0.05)
    both = np.mean([r["normalised_score"] for r in rows])
    assert cell("--last", "2") == pytest.approx(both, abs=0.05)
    d4rl = (
        100 * (rows[-1]["return"] - hopper.d4rl_random) / (hopper.d4rl_expert - hopper.d4rl_random)
    )
    assert cell("--reference", "d4rl") == pytest.approx(d4rl, abs=0.05)
    too_many = CliRunner().invoke(main, ["compare", str(out), "--last", "3"])
    assert too_many.exit_code == 2 and "has 2 evaluation(s)" in too_many.stderr


def test_compare_never_averages_runs_of_different_settings(data_root: Path) -> None:
    runs = []
    for steps, seed in (("40", 0), ("60", 1), ("60", 2)):
        out = data_root / f"mix-{steps}-{seed}"
        args = [*ARGS, "--source", "test/hopper-morph/random-v0", "--method", "mix"]
        args += ["--steps", steps, "--seed", str(seed), "--out", str(out)]
        assert CliRunner().invoke(main, args).exit_code == 0
        runs.append(str(out))
    lines = CliRunner().invoke(main, ["compare", *runs]).stdout.splitlines()
    assert lines[0] == "| task | mix (iql.steps=40) | mix (iql.steps=60) |", lines
    assert "(n=1)" in lines[2].split("|")[2] and "(n=2)" in lines[2].split("|")[3]
    mixed = CliRunner().invoke(main, ["compare", *runs, "--baseline", "mix"])
    assert mixed.exit_code == 2 and "mix (iql.steps=40), mix (iql.steps=60)" in mixed.stderr


def test_bootstrap_intervals_hold_the_mean_and_repeat() -> None:
    from dynshift.offline.compare import bootstrap_difference, bootstrap_interval

    assert bootstrap_interval(np.array([4.0])) == (4.0, 4.0)
    values = np.array([10.0, 20.0, 30.0])
    low, high = bootstrap_interval(values)
    assert 10.0 <= low < 20.0 < high <= 30.0
    assert bootstrap_interval(values) == (low, high)
    assert bootstrap_interval(values, confidence=0.5)[0] > low  # a narrower interval
    d_low, d_high, p = bootstrap_difference(values + 100, values)
    assert 80 <= d_low < 100 < d_high <= 120 and p == 1.0
    assert bootstrap_difference(values, values + 100)[2] == 0.0


def test_igdf_static_runs_share_the_row_of_the_source_they_were_curated_from(
    data_root: Path,
) -> None:
    source, curated = "test/hopper-morph/random-v0", "test/hopper-morph/random-igdf-v0"
    runner = CliRunner()
    target = "test/hopper/random-v0"
    args = ["filter", "--source", source, "--target", target, "--output", curated]
    filtered = runner.invoke(main, [*args, "--set", "updates=20"])
    assert filtered.exit_code == 0, filtered.output
    runs = []
    for method, src in (("mix", source), ("igdf-static", curated)):
        out = data_root / method
        args = [*ARGS, "--source", src, "--method", method, "--out", str(out)]
        assert runner.invoke(main, args).exit_code == 0
        runs.append(str(out))
    assert (
        json.loads((data_root / "igdf-static" / "run.json").read_text())["source"]["id"] == curated
    )
    lines = runner.invoke(main, ["compare", *runs]).stdout.strip().splitlines()
    assert lines[0] == "| task | mix | igdf-static |" and len(lines) == 3
    assert lines[2].startswith(f"| {source} -> ")


def test_scorer_settings_reach_the_scorer_each_run_trains(data_root: Path) -> None:
    out = data_root / "stack"
    methods = ["--method", "igdf", "--method", "dara", "--method", "mix"]
    source = ["--source", "test/hopper-morph/random-v0", "--scorer-set", "updates=7"]
    result = CliRunner().invoke(main, [*ARGS, *source, *methods, "--out", str(out)])
    assert result.exit_code == 0, result.output
    for method in ("igdf", "dara"):
        config = json.loads((out / f"{method}-s0" / "scorer" / "config.json").read_text())
        assert config["updates"] == 7, config
        run = json.loads((out / f"{method}-s0" / "run.json").read_text())
        assert run["config"]["scorer_settings"] == {"updates": "7"}
    for method in ("mix",):  # no scorer, so no settings
        run = json.loads((out / f"{method}-s0" / "run.json").read_text())
        assert run["config"]["scorer_settings"] == {}
    table = CliRunner().invoke(main, ["compare", str(out)])  # a folder of runs: all of them
    assert table.exit_code == 0 and all(m in table.stdout for m in ("igdf", "dara", "mix"))
    empty = CliRunner().invoke(main, ["compare", str(data_root)])
    assert empty.exit_code == 2 and "nor a folder of runs" in empty.stderr


def test_bad_train_input(data_root: Path) -> None:
    runner = CliRunner()
    result = runner.invoke(main, [*ARGS, "--method", "mix", "--out", str(data_root / "r")])
    assert result.exit_code == 2 and "needs --source" in result.stderr
    result = runner.invoke(
        main, [*ARGS, "--method", "mix", "--source", "test/none-v0", "--out", str(data_root / "r")]
    )
    assert result.exit_code == 2 and "no local dataset" in result.stderr
    assert not (data_root / "r").exists()


def test_a_run_whose_losses_diverge_stops_at_the_step_and_keeps_its_good_checkpoint(
    data_root: Path,
) -> None:
    data = random_data(400)
    data.rewards[123] = 1e30  # finite, but its squared TD error is not: once a batch draws it
    write_random("test/hopper/huge-v0", data=data)
    out = data_root / "r"
    args = [*ARGS, "--target", "test/hopper/huge-v0", "--method", "target-only", "--out", str(out)]
    args += ["--iql", "reward_scaling=none", "--eval-every", "1"]  # a checkpoint every step
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2 and result.stderr.count("\n") == 1, result.output
    found = re.search(
        r"q_loss turned non-finite at step (\d+) \(its checkpoint of step (\d+)", result.stderr
    )
    assert found and int(found[2]) == int(found[1]) - 1 > 0, result.stderr
    checkpoint = torch.load(data_root / ".r.partial" / "checkpoint.pt", weights_only=True)
    assert checkpoint["step"] == int(found[2])
    assert all(torch.isfinite(w).all() for w in _tensors(checkpoint["model"]))
    assert not out.exists()


def _tensors(state: object) -> list[torch.Tensor]:
    if isinstance(state, torch.Tensor):
        return [state]
    if isinstance(state, dict):
        return [t for v in state.values() for t in _tensors(v)]
    if isinstance(state, list | tuple):
        return [t for v in state for t in _tensors(v)]
    return []


def test_a_scorer_of_the_wrong_kind_is_refused(data_root: Path) -> None:
    scorer = make_scorer("igdf", overrides={"updates": "5"})
    scorer.fit(hopper_data(100), hopper_data(100, "hopper-morph"))
    scorer.save(data_root / "igdf-scorer")
    result = CliRunner().invoke(
        main,
        [
            *ARGS,
            "--method",
            "dara",
            "--source",
            "test/hopper-morph/random-v0",
            "--scorer-model",
            str(data_root / "igdf-scorer"),
            "--out",
            str(data_root / "r"),
        ],
    )
    assert result.exit_code == 2 and "holds a igdf scorer" in result.stderr


def test_igdf_binary_td_weights_are_exp_alpha_cosine_never_negative(data_root: Path) -> None:
    from dynshift.offline.train import TrainConfig, prepare, read_data

    scorer = make_scorer("igdf-binary", overrides={"updates": "30"})
    scorer.fit(hopper_data(400), hopper_data(800, "hopper-morph"))
    scorer.save(data_root / "binary")
    config = TrainConfig(
        target="test/hopper/random-v0",
        source="test/hopper-morph/random-v0",
        method="igdf",
        scorer_model=data_root / "binary",
        alpha=2.0,
        iql=IQLConfig(steps=1, batch=64),
    )
    sampler = prepare(config, read_data(config), data_root / "unused").sampler
    cosine = scorer.score(hopper_data(800, "hopper-morph"))
    assert cosine.min() < 0  # the old weight alpha * cosine would have been negative here
    for _ in range(20):
        batch = sampler.sample()
        kept = sampler.scores[batch["source_index"]]
        np.testing.assert_allclose(batch["weight"][32:], torch.exp(2.0 * kept), rtol=1e-6)
        assert (batch["weight"] > 0).all()


def test_igdf_shuffled_keeps_igdfs_weights_and_drops_its_choice(data_root: Path) -> None:
    from dynshift.offline.train import TrainConfig, prepare, read_data

    make_scorer("random", seed=3).save(data_root / "uniform")  # scores U(0, 1), known per row
    samplers = {}
    for method in ("igdf", "igdf-shuffled"):
        config = TrainConfig(
            target="test/hopper/random-v0",
            source="test/hopper-morph/random-v0",
            method=method,
            scorer_model=data_root / "uniform",
            iql=IQLConfig(steps=1, batch=64, seed=5),
        )
        samplers[method] = prepare(config, read_data(config), data_root / "unused").sampler
    scores = samplers["igdf"].scores
    assert scores is not None and samplers["igdf-shuffled"].scores is not None
    # the same scores in another order: the kept weights keep their distribution
    assert not torch.equal(samplers["igdf-shuffled"].scores, scores)
    torch.testing.assert_close(samplers["igdf-shuffled"].scores.sort().values, scores.sort().values)
    kept, weights = {}, {}
    for method, sampler in samplers.items():
        batches = [sampler.sample() for _ in range(300)]
        kept[method] = torch.cat([b["source_index"] for b in batches])
        weights[method] = torch.cat([b["weight"][32:] for b in batches])
    # igdf keeps the rows its scorer ranks high (top quarter of U(0, 1): mean 7/8); the control
    # keeps rows whatever their own score (mean 1/2), with weights of the same distribution
    assert scores[kept["igdf"]].mean() > 0.85
    assert abs(float(scores[kept["igdf-shuffled"]].mean()) - 0.5) < 0.02
    assert abs(float(weights["igdf-shuffled"].mean() / weights["igdf"].mean()) - 1) < 0.01


def test_source_shares_measure_how_much_each_method_trains_on_the_source() -> None:
    target, source = arrays(hopper_data(300)), arrays(hopper_data(900, "hopper-morph", 1))
    h = np.full(len(source), np.exp(-1.0))  # a saturated paper scorer: every source h = e^-1

    def sampler(method: str, seed: int = 0) -> Sampler:
        scores = h if method.startswith("igdf") else None
        return Sampler(
            method, target, None if method == "target-only" else source, 256, seed, scores
        )

    expected = {  # (rows, Q-loss weight)
        "target-only": (0.0, 0.0),
        "mix": (0.75, 0.75),  # 900 of 1200 rows
        "balanced": (0.5, 0.5),
        "igdf": (0.5, np.exp(-1) / (1 + np.exp(-1))),  # kept rows weigh e^-1 against 1
    }
    for method, (rows, weight) in expected.items():
        shares = sampler(method).source_shares(draws=400)
        assert shares["rows"] == pytest.approx(rows, abs=0.01), method
        assert shares["q_weight"] == pytest.approx(weight, abs=0.01), method
    # measuring leaves the run's own batches as they were
    measured, fresh = sampler("mix", seed=4), sampler("mix", seed=4)
    measured.source_shares(draws=10)
    torch.testing.assert_close(measured.sample(), fresh.sample())


def test_drawn_source_is_judged_against_the_labels() -> None:
    target, source = arrays(hopper_data(300)), arrays(hopper_data(1000, "hopper-morph", 1))
    gaps = np.random.default_rng(0).permutation(np.arange(1000.0))  # row i's rank: gaps[i]

    def gaps_of(method: str, scores: np.ndarray | None) -> dict[str, float]:
        sampler = Sampler(method, target, source, 256, seed=2, scores=scores)
        return sampler.drawn_source(gaps, draws=300)

    uniform = gaps_of("balanced", None)
    assert uniform["random_precision"] == 0.25  # the 250 smallest of 1000 distinct gaps
    assert uniform["precision"] == pytest.approx(0.25, abs=0.02)
    assert uniform["gap_ratio"] == pytest.approx(1.0, abs=0.02)
    assert uniform["reward_ratio"] == pytest.approx(1.0, abs=0.05)
    assert uniform["terminal_share"] == pytest.approx(uniform["source_terminal_share"], abs=0.02)
    # ranking by the labels themselves keeps each batch's best quarter: well above
    # random, though not all 1 (a batch's top quarter of 512 draws reaches past the global one)
    ranked = gaps_of("igdf", 1 - gaps / 1000)  # h in (0, 1], the best rows highest
    assert ranked["precision"] > 0.85 and ranked["gap_ratio"] < 0.3
    # the paper's weights alpha * h favour the smaller gaps further
    assert ranked["weighted_gap_ratio"] < ranked["gap_ratio"]
    with pytest.raises(DynshiftError, match="draws no source rows"):
        Sampler("target-only", target, source, 256, seed=2).drawn_source(gaps)


def test_balanced_draws_half_target_half_uniform_source() -> None:
    target, source = arrays(hopper_data(300)), arrays(hopper_data(900, "hopper-morph", 1))
    sampler = Sampler("balanced", target, source, batch=256, seed=0)
    counts = torch.zeros(len(source))
    for _ in range(200):
        batch = sampler.sample()
        assert len(batch["weight"]) == 256 and (batch["weight"] == 1).all()
        torch.testing.assert_close(batch["s"][128:], source.s[batch["source_index"]])
        first = batch["s"][:128]
        exact = "donot_use_mm_for_euclid_dist"
        assert torch.cdist(first, target.s, compute_mode=exact).min(dim=1).values.max() == 0
        counts += torch.bincount(batch["source_index"], minlength=len(source))
    # uniform over the source: every row drawn about 200 * 128 / 900 = 28 times
    assert counts.min() > 5 and counts.max() < 60
    with pytest.raises(DynshiftError, match="needs a source"):
        Sampler("balanced", target, None, batch=256, seed=0)


def test_grid_report_reads_the_runs_it_is_given(data_root: Path) -> None:
    import importlib.util

    from dynshift.offline.compare import evaluation_scores, run_score

    spec = importlib.util.spec_from_file_location(
        "grid_report", Path(__file__).parents[1] / "pipelines" / "grid_report.py"
    )
    assert spec is not None and spec.loader is not None
    grid_report = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(grid_report)
    three = ["--steps", "60", "--eval-every", "20"]  # three evaluations: last-3 is defined
    source = ["--source", "test/hopper-morph/random-v0"]
    stack = [*ARGS, *three, *source, "--method", "target-only", "--method", "mix", "--seeds", "0,1"]
    assert CliRunner().invoke(main, [*stack, "--out", str(data_root / "grid")]).exit_code == 0
    full = [*ARGS, *three, "--method", "target-only", "--out", str(data_root / "full")]
    assert CliRunner().invoke(main, full).exit_code == 0
    # a run recorded before run.json had its source shares: measured on its method again
    old = data_root / "grid" / "mix-s1" / "run.json"
    recorded = json.loads(old.read_text())
    old.write_text(json.dumps({k: v for k, v in recorded.items() if k != "source_shares"}))
    text = grid_report.report([data_root / "grid"], [data_root / "full"], data_root / "report")
    record = json.loads((data_root / "report" / "grid.json").read_text())
    mix_shares = record["source_shares"]["mix"]
    assert mix_shares[1] == pytest.approx(recorded["source_shares"], abs=0.02)
    assert 0 < mix_shares[0]["rows"] == mix_shares[0]["q_weight"] < 1
    assert record["source_shares"]["target-only"][0] == {"rows": 0.0, "q_weight": 0.0}
    mix = record["last-3/target"]["mix"]
    assert mix["seeds"] == [0, 1]
    assert mix["scores"] == [run_score(data_root / "grid" / f"mix-s{s}", 3) for s in (0, 1)]
    assert "| target-only (100% target) |" in text and "| mix >= target-only |" in text
    assert "### Orderings (last-3 score, measured expert = 100)" in text  # the default reference
    # the second half's window: the evaluations past step 30 of 60
    steps, values = evaluation_scores(data_root / "grid" / "mix-s0")
    assert steps.tolist() == [20, 40, 60]
    late = record["second-half/target"]["mix"]["scores"][0]
    assert late == pytest.approx(values[1:].mean()) and late != pytest.approx(values.mean())
    assert "### Orderings (second-half score, measured expert = 100)" in text
    curve = record["curves"]["mix"]["mean"]
    assert curve[-1] == pytest.approx(np.mean(record["final/target"]["mix"]["scores"]))
    assert len(record["curves"]["mix"]["step"]) == 3
    assert (data_root / "report" / "curves.png").stat().st_size > 0
