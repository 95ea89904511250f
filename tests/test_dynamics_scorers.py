"""The scorers that read dynamics (residuals, ensembles, the domain model) and OTDF, on real
MuJoCo data: random actions in stock Hopper against a source half stock, half big-headed."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from dynshift import DynshiftError
from dynshift import data as D
from dynshift.core.nets import mlp
from dynshift.filtering.select import select_top
from dynshift.scoring import load_scorer, make_scorer, scorer_entry
from dynshift.scoring.otdf import OTDFConfig, transported_cost, unit_rows
from dynshift.scoring.shared_model import SharedModelScorer
from tests.helpers import random_data

DYNAMICS = ("model-delta", "model-ensemble", "model-domain", "model-domain-contrast",
            "model-shared", "model-shared-white")  # fmt: skip
GAPS = ("model-domain-gap", "model-shared-gap", "model-shared-map", "model-shared-support",
        "model-shared-map-support", "model-shared-change", "model-shared-map-change")  # fmt: skip
FEW = {"updates": "300"}


@pytest.fixture(scope="module")
def hopper() -> tuple[D.Transitions, D.Transitions, np.ndarray]:
    target = random_data(1500, "hopper", 1)
    source = D.concatenate([random_data(1000, "hopper", 2), random_data(1000, "hopper-morph", 3)])
    return target, source, np.r_[np.ones(1000, dtype=bool), np.zeros(1000, dtype=bool)]


def precision(scores: np.ndarray, truth: np.ndarray) -> float:
    keep, _ = select_top(scores, 0.5)
    return float((keep & truth).sum() / keep.sum())


@pytest.mark.parametrize("name", DYNAMICS)
def test_dynamics_scorers_keep_the_stock_half(hopper, name: str) -> None:
    target, source, truth = hopper
    scorer = make_scorer(name, overrides=FEW)
    report = scorer.fit(target, source)
    assert report.losses[-1] < report.losses[0]
    assert precision(scorer.score(source), truth) > 0.6
    assert report.metrics["held_out_residual_mean"] > 0  # a residual in label units


def test_otdf_and_the_predicted_gap_beat_random(hopper) -> None:
    target, source, truth = hopper
    for name, settings in (
        ("otdf", {"iterations": "50"}),
        ("model-domain-gap", FEW),
        ("model-shared-gap", FEW),
        ("model-shared-gap", {**FEW, "heads": "3", "gap_scale": "held-out"}),
        ("model-shared-gap", {**FEW, "activation": "silu"}),
        ("model-shared-change", {"updates": "2000"}),
        ("model-shared-map-change", {"updates": "2000"}),
        ("model-shared-map", FEW),
        ("model-shared-support", FEW),
        ("model-shared-map-support", FEW),
    ):
        scorer = make_scorer(name, overrides=settings)
        scorer.fit(target, source)
        assert precision(scorer.score(source), truth) > 0.52, name


@pytest.mark.parametrize("name", [*DYNAMICS, *GAPS, "otdf"])
def test_td_weights_lie_in_zero_alpha(hopper, name: str) -> None:
    target, source, _ = hopper
    settings = {"iterations": "5"} if name == "otdf" else FEW
    scorer = make_scorer(name, overrides=settings)
    scorer.fit(target, source)
    h = torch.as_tensor(scorer.score(source), dtype=torch.float32)
    weight = scorer_entry(scorer).td_weight(h, 0.7)
    assert float(weight.min()) > 0 and float(weight.max()) <= 0.7 + 1e-6


def test_the_ensemble_disagrees_and_the_discount_lowers_residuals(hopper) -> None:
    target, source, _ = hopper
    plain = make_scorer("model-ensemble", overrides={**FEW, "discount": "none"})
    plain.fit(target, source)
    s, a = (
        torch.as_tensor(x[:200], dtype=torch.float32) for x in (source.observations, source.actions)
    )
    with torch.no_grad():
        spread = plain.predictions(s, a).std(dim=0)
    assert float(spread.mean()) > 0  # members are trained apart
    discounted = make_scorer("model-ensemble", overrides=FEW)
    discounted.fit(target, source)
    assert (discounted.score(source) >= plain.score(source) - 1e-6).all()


def test_the_shared_model_fits_the_source_and_its_head_the_targets_difference(hopper) -> None:
    target, source, truth = hopper
    scorer = make_scorer("model-shared-white", overrides=FEW)
    scorer.fit(target, source)
    scale = scorer.error_scale
    assert scale is not None and scale.shape == (target.observations.shape[1],)
    assert abs(float(scale.pow(2).mean().sqrt()) - 1) < 1e-4  # relative to the mean error
    s, a = (torch.as_tensor(x, dtype=torch.float32) for x in (source.observations, source.actions))
    with torch.no_grad():
        on_target, on_source = scorer._predict(s, a)
    s_next = torch.as_tensor(source.next_observations, dtype=torch.float32) / scorer.scale.sigma
    stock, shifted = torch.as_tensor(truth), ~torch.as_tensor(truth)
    # f_S fits the source, so the shifted half sits closer to it than to the target's f_S + h
    assert float((s_next - on_source)[shifted].pow(2).mean()) < float(
        (s_next - on_target)[shifted].pow(2).mean()
    )
    assert float((s_next - on_target)[stock].pow(2).mean()) < float(
        (s_next - on_target)[shifted].pow(2).mean()
    )


def test_the_heads_train_apart_and_their_mean_is_the_difference(hopper, tmp_path: Path) -> None:
    """Three heads on one f_S start apart and stay apart (each fits the target on its own);
    the model's difference is their mean, and a saved scorer scores as the one it was."""
    target, source, _ = hopper
    scorer = make_scorer("model-shared-gap", overrides={**FEW, "heads": "3"})
    scorer.fit(target, source)
    x = scorer._inputs(*(torch.as_tensor(v[:300], dtype=torch.float32)
                         for v in (source.observations, source.actions)))  # fmt: skip
    with torch.no_grad():
        each = torch.stack([scorer.nets[name](x) for name in ("head", "head1", "head2")])
        assert float(each.std(dim=0).mean()) > 0
        assert torch.allclose(scorer._difference(x), each.mean(dim=0))
    scorer.save(tmp_path / "scorer")
    again = load_scorer(tmp_path / "scorer")
    assert np.array_equal(again.score(source), scorer.score(source))


def test_a_one_head_model_draws_its_weights_as_before_heads_existed() -> None:
    """f_S, then h: the order the shared model drew its initial weights in before `heads`, so
    a seed gives the fits (and the committed boards' numbers) it gave then."""
    torch.manual_seed(0)
    nets = make_scorer("model-shared-gap").make_networks(11, 3)
    torch.manual_seed(0)
    shared, head = mlp(14, (256, 256), 11), mlp(14, (64, 64), 11)
    assert list(nets) == ["shared", "head"]
    for mine, theirs in ((nets["shared"], shared), (nets["head"], head)):
        for a, b in zip(mine.parameters(), theirs.parameters(), strict=True):
            assert torch.equal(a, b)


def test_the_predicted_gap_in_held_out_units_reweighs_its_dimensions(hopper) -> None:
    target, source, _ = hopper
    scores = {}
    for units in ("label", "held-out"):
        scorer = make_scorer("model-shared-gap", overrides={**FEW, "gap_scale": units})
        scorer.fit(target, source)
        scores[units] = scorer.score(source)
    # the same fit (same seed), the gap read in other units: another ranking of the rows
    assert not np.allclose(scores["label"], scores["held-out"])


def test_the_mapped_gap_is_the_least_squares_fit_of_the_residual(hopper, tmp_path: Path) -> None:
    """The map fitted block by block from the normal equations is numpy's least squares on
    all source rows at once, and a saved scorer scores with the map it was fitted with."""
    target, source, _ = hopper
    scorer = make_scorer("model-shared-map", overrides={**FEW, "score_batch": "700"})
    scorer.fit(target, source)
    s, a, s_next = (
        torch.as_tensor(x, dtype=torch.float32)
        for x in (source.observations, source.actions, source.next_observations)
    )
    with torch.no_grad():
        dv, h, r = (v.double().numpy() for v in scorer._map_parts(s, a, s_next))
    size = np.sqrt((h**2).mean(1, keepdims=True)) / np.sqrt((h**2).mean(1)).mean()
    x = np.c_[dv, h, dv * size]
    coef, *_ = np.linalg.lstsq(x, r, rcond=None)
    expected = -np.sqrt(((x @ coef) ** 2).mean(1))
    assert np.allclose(scorer.score(source), expected, atol=1e-4)
    assert not np.allclose(expected, -np.sqrt((h**2).mean(1)))  # not the predicted gap's score
    scorer.save(tmp_path / "scorer")
    assert np.array_equal(load_scorer(tmp_path / "scorer").score(source), scorer.score(source))


def _shared_grads(scorer: SharedModelScorer, data: dict) -> dict[str, torch.Tensor]:
    """Each network's flattened gradient of one update's loss (the batches drawn from seed 0)."""
    for net in scorer.nets.values():
        net.zero_grad(set_to_none=True)
    scorer.loss(data, torch.Generator().manual_seed(0)).backward()
    return {k: torch.cat([p.grad.flatten() for p in net.parameters()])
            for k, net in scorer.nets.items()}  # fmt: skip


@pytest.mark.parametrize("shared_fit", ["both", "source"])
def test_the_targets_rows_train_f_s_unless_shared_fit_is_source(hopper, shared_fit: str) -> None:
    """Other target next states move f_S's gradient only where the target's loss trains f_S;
    the head's moves either way."""
    target, source, _ = hopper
    scorer = make_scorer("model-shared-gap", overrides={"updates": "1", "shared_fit": shared_fit})
    scorer.fit(target, source)
    data = scorer.training_data(target, source, torch.Generator().manual_seed(0))
    before = _shared_grads(scorer, data)
    after = _shared_grads(scorer, {**data, "target_y": data["target_y"] + 1.0})
    assert not torch.equal(before["head"], after["head"])
    assert torch.equal(before["shared"], after["shared"]) == (shared_fit == "source")


def test_the_target_weight_scales_the_targets_loss(hopper) -> None:
    """The loss is the target's mean square error times the weight plus the source's: linear in
    the weight, and the default weight 1 is the plain sum."""
    target, source, _ = hopper
    scorer = make_scorer("model-shared-gap", overrides={"updates": "1"})
    scorer.fit(target, source)
    data = scorer.training_data(target, source, torch.Generator().manual_seed(0))
    losses = []
    for weight in (1.0, 2.0, 3.0):
        scorer.config = replace(scorer.config, target_weight=weight)
        with torch.no_grad():
            losses.append(float(scorer.loss(data, torch.Generator().manual_seed(0))))
    assert losses[2] - losses[1] == pytest.approx(losses[1] - losses[0], rel=1e-5)
    assert losses[1] > losses[0]
    with pytest.raises(DynshiftError, match="target_weight"):
        make_scorer("model-shared-gap", overrides={"target_weight": "0"})
    with pytest.raises(DynshiftError, match=r"shared_fit.*valid: both, source"):
        make_scorer("model-shared-gap", overrides={"shared_fit": "target"})


def test_the_supported_gap_adds_the_distance_to_the_nearest_target_rows(
    hopper, tmp_path: Path
) -> None:
    """The score is minus (the predicted gap + its weight x the mean distance to the k nearest
    support rows), the neighbours found by brute force here; with weight 0 it is the default's
    score, and a saved scorer scores the same."""
    target, source, _ = hopper
    settings = {**FEW, "support_k": "3", "support_rows": "500", "score_batch": "700"}
    scorer = make_scorer("model-shared-support", overrides=settings)
    scorer.fit(target, source)
    assert scorer.support_x is not None and scorer.support_scale is not None
    assert scorer.support_x.shape == (500, source.observations.shape[1] + source.actions.shape[1])
    s, a = (torch.as_tensor(x, dtype=torch.float32) for x in (source.observations, source.actions))
    with torch.no_grad():
        on_target, on_source = scorer._predict(s, a)
        x = scorer._inputs(s, a).double().numpy()
    gap = np.sqrt(((on_source - on_target).double().numpy() ** 2).mean(1))
    support = scorer.support_x.double().numpy()
    distance = np.sqrt(((x[:, None, :] - support[None]) ** 2).sum(-1))
    nearest = np.sort(distance, axis=1)[:, :3].mean(1)
    expected = -(gap + float(scorer.support_scale) * nearest)
    assert np.allclose(scorer.score(source), expected, atol=1e-4)
    assert float(scorer.support_scale) > 0
    scorer.save(tmp_path / "scorer")
    assert np.array_equal(load_scorer(tmp_path / "scorer").score(source), scorer.score(source))
    plain = make_scorer("model-shared-gap", overrides=FEW)
    plain.fit(target, source)
    unweighted = make_scorer("model-shared-support", overrides={**FEW, "support": "0"})
    unweighted.fit(target, source)
    assert np.array_equal(unweighted.score(source), plain.score(source))


def test_a_saved_silu_model_scores_with_its_activation(hopper, tmp_path: Path) -> None:
    """The activation is part of the config a saved scorer rebuilds its networks from (SiLU
    has no weights, so only the config can tell a loaded model which to use)."""
    target, source, _ = hopper
    scorer = make_scorer("model-shared-gap", overrides={**FEW, "activation": "silu"})
    scorer.fit(target, source)
    assert any(isinstance(m, torch.nn.SiLU) for m in scorer.nets["shared"])
    scorer.save(tmp_path / "scorer")
    assert np.array_equal(load_scorer(tmp_path / "scorer").score(source), scorer.score(source))


def test_a_head_with_the_change_reads_a_source_rows_own_next_state(hopper, tmp_path: Path) -> None:
    """With head_input=with-change the predicted gap of a source row follows its own s' (the
    plain head's reads only s and a), a target row's comes from f_S's predicted change, and a
    saved scorer rebuilds the wider head from its config."""
    target, source, _ = hopper
    plain = make_scorer("model-shared-gap", overrides=FEW)
    plain.fit(target, source)
    scorer = make_scorer("model-shared-gap", overrides={**FEW, "head_input": "with-change"})
    scorer.fit(target, source)
    obs_dim, act_dim = source.observations.shape[1], source.actions.shape[1]
    assert scorer.nets["head"][0].in_features == 2 * obs_dim + act_dim
    moved = replace(source, next_observations=source.next_observations + 0.1)
    assert not np.array_equal(scorer.score(moved), scorer.score(source))
    assert np.array_equal(plain.score(moved), plain.score(source))
    s, a = (torch.as_tensor(x, dtype=torch.float32) for x in (target.observations, target.actions))
    with torch.no_grad():
        shared = scorer.nets["shared"](scorer._inputs(s, a))
        expected = scorer._difference(torch.cat([scorer._inputs(s, a), shared], dim=1))
        on_target, on_source = scorer._predict(s, a)
    assert torch.allclose((on_target - on_source) * scorer.scale.sigma,
                          expected * scorer.scale.delta_std, atol=1e-5)  # fmt: skip
    scorer.save(tmp_path / "scorer")
    assert np.array_equal(load_scorer(tmp_path / "scorer").score(source), scorer.score(source))


def test_model_shared_change_is_the_supported_gap_with_a_silu_head_on_the_change(
    hopper, tmp_path
) -> None:
    """The preset is the supported gap's config with head_input=with-change and SiLU, and
    the map's preset the same settings of the supported map. A scorer keeps the name of the
    entry it was made from, settings and all, also when saved and loaded, while a config
    built by hand is named by the preset it matches."""
    preset = make_scorer("model-shared-change", seed=3)
    both = {"head_input": "with-change", "activation": "silu"}
    spelled = make_scorer("model-shared-support", seed=3, overrides=both)
    assert preset.config == spelled.config
    assert (preset.config.head_input, preset.config.activation) == ("with-change", "silu")
    assert (preset.name, spelled.name) == ("model-shared-change", "model-shared-support")
    assert SharedModelScorer(spelled.config).name == "model-shared-change"
    mapped = make_scorer("model-shared-map-change", seed=3)
    assert mapped.config == replace(preset.config, score_by="supported-map")
    relu = make_scorer("model-shared-change", overrides={"activation": "relu", "updates": "50"})
    assert relu.name == "model-shared-change" and relu.config.activation == "relu"
    assert SharedModelScorer(relu.config).name == "model-shared-support"
    target, source, _ = hopper
    relu.fit(target, source)
    relu.save(tmp_path / "relu")
    back = load_scorer(tmp_path / "relu")
    assert back.name == "model-shared-change" and back.config == relu.config


def test_the_supported_map_adds_the_distance_to_the_mapped_gap(hopper) -> None:
    """The same fit as `model-shared-map`'s (same seed), minus its weight x the distance; with
    weight 0 the map's scores exactly."""
    target, source, _ = hopper
    mapped = make_scorer("model-shared-map", overrides=FEW)
    mapped.fit(target, source)
    both = make_scorer("model-shared-map-support", overrides=FEW)
    both.fit(target, source)
    s, a = (torch.as_tensor(x, dtype=torch.float32) for x in (source.observations, source.actions))
    with torch.no_grad():
        distance = both._nearest(both._inputs(s, a)).numpy()
    weight = float(both.support_scale)
    assert weight > 0
    assert np.allclose(both.score(source), mapped.score(source) - weight * distance, atol=1e-5)
    unweighted = make_scorer("model-shared-map-support", overrides={**FEW, "support": "0"})
    unweighted.fit(target, source)
    assert np.array_equal(unweighted.score(source), mapped.score(source))


@pytest.mark.parametrize(
    ("name", "plain_name"),
    [
        ("model-shared-support", "model-shared-gap"),
        ("model-shared-map-support", "model-shared-map"),
    ],
)
def test_the_distance_is_off_where_no_source_row_is_inside_the_support(
    hopper, name: str, plain_name: str
) -> None:
    """A source that lies wholly away from the target's rows (its states moved far off) gives
    the distance nothing to separate: its weight is 0 and the scores are those without it,
    while the half-stock source, whose stock half is spread like the target's rows, keeps it."""
    target, source, _ = hopper
    far = D.Transitions(
        source.observations + 50.0, source.actions, source.rewards,
        source.next_observations + 50.0, source.terminals, source.timeouts,
    )  # fmt: skip
    scorer = make_scorer(name, overrides=FEW)
    report = scorer.fit(target, far)
    assert report.metrics["support_beyond"] == 1.0 and report.metrics["support_inside"] == 0.0
    assert float(scorer.support_scale) == 0.0
    plain = make_scorer(plain_name, overrides=FEW)
    plain.fit(target, far)
    assert np.array_equal(scorer.score(far), plain.score(far))
    kept = make_scorer(name, overrides=FEW).fit(target, source).metrics
    # the stock half lies over the target's rows as the target's own held-out rows do
    assert kept["support_inside"] == 1.0 and kept["support_alike"] == 1.0
    assert kept["support_likeness"] > 0.6


def test_a_cosine_schedule_changes_the_fit_from_the_same_seed(hopper) -> None:
    target, source, _ = hopper
    scores = []
    for schedule in ("constant", "cosine"):
        scorer = make_scorer("model-delta", overrides={**FEW, "lr_schedule": schedule})
        scorer.fit(target, source)
        scores.append(scorer.score(source))
    assert not np.allclose(scores[0], scores[1])


def test_rows_near_the_target_set_pay_less_transport_cost() -> None:
    gen = torch.Generator().manual_seed(0)
    e1, e2 = torch.eye(4)[0], torch.eye(4)[1]
    target = unit_rows(e1 + 0.2 * torch.randn(50, 4, generator=gen))
    near = unit_rows(e1 + 0.2 * torch.randn(10, 4, generator=gen))
    far = unit_rows(e1 + 2.0 * e2 + 0.2 * torch.randn(10, 4, generator=gen))
    cost = transported_cost(torch.cat([near, far]), target, OTDFConfig(iterations=200))
    assert cost[:10].max() < cost[10:].min()
    assert torch.isfinite(cost).all() and (cost >= 0).all()


@pytest.mark.parametrize(
    ("name", "settings", "message"),
    [
        ("model-ensemble", {"discount": "bogus"}, "unknown discount 'bogus'; valid: none"),
        ("model-delta", {"discount": "subtract"}, "discount subtract needs members >= 2"),
        ("model-domain", {"batch": "1"}, "batch must be >= 2"),
        ("model-shared", {"head": "0"}, "head must be"),
        ("model-delta", {"lr_schedule": "linear"}, "unknown lr_schedule 'linear'; valid: constant"),
        ("model-shared", {"score_by": "gap"}, "score_by"),
        ("model-shared-gap", {"heads": "0"}, "setting heads must be in"),
        ("model-shared-gap", {"gap_scale": "raw"}, "unknown gap_scale 'raw'; valid: label"),
        ("model-shared-gap", {"head_input": "s"}, "unknown head_input 's'; valid: state-action"),
        (
            "model-shared-map",
            {"activation": "tanh"},
            "unknown activation 'tanh'; valid: relu, silu",
        ),
        ("otdf", {"epsilon": "0"}, "epsilon must be > 0"),
        ("otdf", {"inputs": "pixels"}, "unknown inputs 'pixels'; valid: raw, normalised"),
        ("model-ensemble", {"members": "3"}, "members"),
    ],
)
def test_bad_settings_are_one_line(name: str, settings: dict, message: str) -> None:
    with pytest.raises(DynshiftError, match=message.replace("(", r"\(")):
        make_scorer(name, overrides=settings)
