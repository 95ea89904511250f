"""A model of the source's dynamics plus a small head for the target's difference.

A residual scorer's score is the true gap plus the model's own error at the source's states,
and on a mass shift that error is the larger part: with the board's 1e4 target rows, a target
model trained for 7000 updates errs by 0.041 (in the label's units) on the source's rows of
Hopper's foot at half mass, where the lighter foot moves s' by 0.009 (docs/leaderboard.md,
"Where the error comes from"). More target rows would cut that error. The source has ten
times as many, from dynamics that differ only a little. So one MLP
f_S(s, a) learns the source's state change, and a small head h(s, a) the target's difference:
the target's prediction is f_S + h. Each update draws `batch` rows of each dataset, f_S fits
the source's and f_S + h the target's. The many source rows train what both dynamics share;
the few target rows only train the small difference, which needs fewer of them. A source
transition scores, in the units of the ground-truth labels (`dynshift.scoring.residual`):

* ``score_by = "residual"``: minus the residual of its s' under f_S + h;
* ``"whitened"``: the same residual with each dimension divided by the model's held-out
  error there (relative to their mean, so a target row's score keeps its size): a dimension
  the model predicts precisely (positions, a few velocities) speaks louder than one it cannot
  (the torso's angular velocity, whose error is several times its gap);
* ``"predicted-gap"``: minus the RMS of h(s, a), the difference the model believes there
  is, blind to the row's own s';
* ``"mapped-gap"``: minus the RMS of the part of the residual that a linear map of the row's
  own change explains (below);
* ``"supported-gap"``: the predicted gap plus the row's distance from the target's rows
  (below);
* ``"supported-map"``: the mapped gap plus that distance, weighed the same way.

The mapped gap reads a mass shift's structure. Masses enter the dynamics through the inertia
matrix, so for one (s, a) the target's velocity change is about (M_T^-1 M_S) times the source's:
the gap is close to a linear function of the row's own change dv = (s' - s) / sigma. After
training, one least-squares fit over every source row maps the features [dv, h, dv * |h|]
(|h| the row's predicted gap relative to its mean over the source) to the row's residual r
under f_S + h, and the row scores minus the RMS of the fitted value. The fit averages the
model's own error out of r over 1e5 or more rows, where h carries it row by row; h and
dv * |h| let the map follow a source that is partly target-like (a same-behaviour mixture:
there the map alone keeps about random, docs/leaderboard.md measures it).

The supported gap reads where the head has been trained. h learns the target's difference
only at the target's (s, a); at a state the target never visits it extrapolates, and f_S + h
is then about f_S, the source's own dynamics. A same-behaviour mixture's shifted half visits
such states (another body walks differently), so its rows look target-like to the predicted
gap: on Walker2d's morphology mixture it keeps about 0.90 of the target-like rows where `igdf`
keeps 0.99. The score adds the row's mean distance to its `support_k` nearest target rows
(in the networks' input units, [normalised s, a]): -(|h| + w * distance), w in the label's
units per unit of distance. The distance only speaks where the source leaves the target's
support. On HalfCheetah's mass shift the source lies as close to the target's rows as the
target's own held-out rows do, and there the distance does not follow the gap (Spearman
-0.06) and only adds noise. So w = support * outside * inside * alike * std |h| / std
distance, the stds over the source, where `outside` is the share of source rows farther from
the support than 90% of the held-out target rows are, beyond the 10% a target-like source
would have there, as a fraction of the 90% it could have. The distance also needs some of
the source inside the support to tell from the rest. A broken joint changes the whole gait:
95-99% of the source lies beyond the held-out rows' 90th percentile, the distance then ranks
shifted rows among themselves, and it does not follow their gap there (Spearman -0.22 on
Walker2d's paper joint, +0.05 on Hopper's; the weight of an outside-only rule cost both,
0.46 to 0.37 and 0.63 to 0.53). So `inside` rises from 0 where at most 10% of the source is
within that percentile to 1 where 20% is; the same-behaviour mixtures have 43-60% there, the
mass shifts 46-90%, the broken joints 1-5%. Last, the part inside must look like the target's
rows. A mixture's target-like part is spread over the support as the target's own held-out rows
are, so of the source rows within their 90th percentile 5/9 are within their median
(`likeness`, that share over 5/9, is 0.66-1.02 on the mixtures). A source that is all
shifted but grazes the support (Hopper's foot at 0.25x, its thinner limbs) piles up at its
edge (`likeness` 0.29-0.52), and there the distance ranks rows by how new their state is, not
by their gap (it cost 0.07-0.09). `alike` rises from 0 at a likeness of 0.4 to 1 at 0.6.
`support`, `support_k` and the outside rule were chosen on seed 0's draws of six board cases
(the paper mass shifts of the three envs and three mixtures), `inside` on that draw of the
broken joints, `alike` on that draw of Hopper's whole-source shifts; docs/leaderboard.md
judges it on the boards.

The supported map adds the same distance, by the same rule (the map's spread in place of the
predicted gap's), to the mapped gap. The map reads a mass shift better than h does (Walker2d's
left foot at half mass: 0.432 and 0.396 of the low-gap rows on the board's two draws, against
0.373 and 0.353), but it gives a mixture's shifted half a small gap where the target never was
just as h does (0.877 and 0.871 of Walker2d's morphology mixture); the distance puts that back.

Two settings aim the predicted gap at a mass shift's small difference (docs/leaderboard.md
measures them): ``heads`` trains several heads on the one f_S and averages them, so that
what one head's initialisation and batches put into h cancels (a head costs a tenth of f_S
per row); ``gap_scale = "held-out"`` reads h in units of each dimension's held-out error, as
the whitened residual does, so a difference in a dimension the model predicts badly counts
for less.

``head_input = "with-change"`` lets the heads read the source's change at (s, a) beside s and
a: on a source row being scored its own change (s' - s, standardised as f_S's output), and on
a target row, which has none, f_S's prediction of it (detached, so the heads' loss does not
train f_S). A mass shift's gap follows the source's change (the map above), and a broken
joint's shows where the change has the joint at its stop. Given the labelled gap itself, a
network that reads (s, a, dv) keeps 0.729 of Walker2d's left foot at half mass from 1e4 rows,
against 0.593 from (s, a); on the boards the head that reads the change takes Hopper's 0.2x
joint range from 0.307 to 0.680 (docs/leaderboard.md, "A head that reads the source's
change"). The heads train on f_S's predicted changes, and a scored source row gives its exact
one, which carries none of f_S's error.

The target's rows train f_S too (through f_S + h): with ``shared_fit = "source"`` they train
the heads alone, and Hopper's foot at half mass falls from 0.530 to 0.398 of the low-gap rows;
``target_weight`` weighs their loss against the source's (docs/leaderboard.md, "The target's
rows in f_S").

Its defaults (1.5e4 updates, the step size 3e-3 decaying to 0 on a cosine, Adam's fused
step) were chosen to fit within twice `igdf`'s time (`benchmarks/bench_filter.py --fits`):
each update passes two batches through the 2 x 256 network, and 2.5e4 updates, the most
precise setting measured (docs/leaderboard.md), cost 3.6 times `igdf`'s fit. With SiLU, the
map and the distance the default has measured 2.0-2.3 times; 1.2e4 updates (1.54 times in one
run) keep 0.053 less of Hopper's foot at a quarter mass, under the default's worst case.

`model-shared-map-change`, the supported map with ``head_input = "with-change"`` and
``activation = "silu"``, is the default scorer (docs/leaderboard.md, "The default's rule"):
the residual scores (`model-shared`, `model-shared-white`) read a row's own s' through
f_S + h and keep fewer of a same-behaviour mixture's target-like rows (0.87-0.92 on Hopper's
big-head mixture, 0.998 for the predicted gap), the predicted gap alone loses a mixture whose
shifted half walks where the target never was (above), and the head that reads (s, a) alone
keeps 0.307 of Hopper's 0.2x joint range where the head that reads the change keeps 0.680
(ReLU) and 0.771 (SiLU). The map over the supported gap of the same head
(`model-shared-change`) adds 0.011-0.024 on every mass shift and moves no other case by more
than 0.01.

SiLU (smooth, as a simulator's dynamics are between contacts) keeps more of every mass shift
than ReLU with the same inputs, and less of Walker2d's broken joints. With a head that reads
(s, a) alone it falls below random on Hopper's 0.2x joint range, so the dataclass's default
stays ReLU, which keeps the meaning of every config saved before the field
(docs/leaderboard.md, "A smooth activation" and "A head that reads the source's change").

A kept row's Q-loss weight is alpha * exp(score), as for the other residual scorers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch

from dynshift.core.errors import DynshiftError
from dynshift.core.nets import ACTIVATIONS, as_tensor, mlp
from dynshift.core.ranges import NON_NEGATIVE, OPEN_UNIT, Range, check_ranges
from dynshift.core.transitions import Transitions
from dynshift.scoring.base import LR_SCHEDULES, SCORER_RANGES, check_lr_schedule
from dynshift.scoring.residual import LabelUnitScorer, register_score_by, rms

SCORE_BY = (
    "residual", "whitened", "predicted-gap", "mapped-gap", "supported-gap", "supported-map"
)  # fmt: skip
MAPPED = ("mapped-gap", "supported-map")  # the ways of scoring that fit the linear map
SUPPORTED = ("supported-gap", "supported-map")  # those that add the distance from the support
GAP_SCALES = ("label", "held-out")  # the units the predicted gap is read in
HEAD_INPUTS = ("state-action", "with-change")  # what the head h reads
SHARED_FITS = ("both", "source")  # the datasets whose rows train f_S
HEADS = Range(1, 64)
SUPPORT_K = Range(1, 1000)
SUPPORT_ROWS = Range(1, 10_000_000)
POSITIVE_WEIGHT = Range(0, 1e6, low_open=True)
FLOOR = 0.01  # a dimension's error scale at least this share of the mean: no division by ~0
SPREAD_ROWS = 20_000  # source rows that measure the supported gap's two spreads
OWN_QUANTILE = 0.9  # the held-out target's distance quantile a source row is "outside" beyond
INSIDE = (0.1, 0.2)  # shares of the source within that quantile where `inside` is 0 and 1
ALIKE = (0.4, 0.6)  # the inside part's likeness to the target's rows where `alike` is 0 and 1
NEAREST_BLOCK = 1024  # rows per distance matrix against the support (1024 x 1e4 floats)


@dataclass(frozen=True)
class SharedModelConfig:
    """Settings of the shared model and its target head.

    Attributes:
        score_by: What a source row scores: "residual", "whitened", "predicted-gap",
            "mapped-gap", "supported-gap" or "supported-map" (module doc).
        hidden: Hidden layers of f_S, the source's model.
        head: Hidden layers of h, the target's difference.
        activation: The nonlinearity of both networks: "relu", or "silu" (smooth, as a
            simulator's dynamics are between contacts).
        heads: Heads h trained on the one f_S (each its own initialisation); the target's
            difference is their mean.
        head_input: What h reads: "state-action" (the normalised s and a), or "with-change"
            (those and the source's change at them: the row's own where it is a source row,
            f_S's prediction elsewhere; module doc).
        gap_scale: The units of the predicted gap: "label" (the labels'), or "held-out" (each
            dimension in units of the model's held-out error there).
        shared_fit: The rows whose loss trains f_S: "both" (the source's, and the target's
            through f_S + h), or "source" (the target's train the heads alone; f_S is then
            the source's model and h all of the difference: docs/leaderboard.md measures
            what the target's rows are worth to f_S).
        target_weight: The target's loss's weight against the source's (each the mean over
            its batch).
        support: The weight on the distance from the target's rows, in units of the
            source's spread of the distance and of the score it is added to (the predicted or
            the mapped gap), where the three gates (outside, inside, alike: module doc) are
            fully open.
        support_k: The target rows nearest a row whose mean distance a supported score adds.
        support_rows: At most this many of the target's training rows (a seeded draw) are
            the support: it bounds the scoring's cost and the saved model's size.
        updates: Adam updates (each fits both datasets).
        lr: Adam step size.
        lr_schedule: "constant", or "cosine" (the step size decays to 0 over the updates).
        batch: Rows of each dataset per update.
        holdout: Fraction of target transitions kept out of training (the whitening scale,
            target scores, reports).
        seed: Seeds initialisation, batches and the hold-out split.
        score_batch: Transitions per forward pass when scoring.
        train_threads: Torch threads while training.
    """

    score_by: str = "residual"
    hidden: tuple[int, ...] = (256, 256)
    head: tuple[int, ...] = (64, 64)
    activation: str = field(default="relu", metadata={"choices": tuple(ACTIVATIONS)})
    heads: int = 1
    head_input: str = field(default="state-action", metadata={"choices": HEAD_INPUTS})
    gap_scale: str = field(default="label", metadata={"choices": GAP_SCALES})
    shared_fit: str = field(default="both", metadata={"choices": SHARED_FITS})
    target_weight: float = 1.0
    support: float = 1.0
    support_k: int = 10
    support_rows: int = 10_000
    updates: int = 15_000
    lr: float = 3e-3
    lr_schedule: str = field(default="cosine", metadata={"choices": LR_SCHEDULES})
    batch: int = 256
    holdout: float = 0.1
    seed: int = 0
    score_batch: int = 4096
    train_threads: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))
        object.__setattr__(self, "head", tuple(self.head))
        ranges = {
            **SCORER_RANGES,
            "head": SCORER_RANGES["hidden"],
            "heads": HEADS,
            "holdout": OPEN_UNIT,
            "support": NON_NEGATIVE,
            "support_k": SUPPORT_K,
            "support_rows": SUPPORT_ROWS,
            "target_weight": POSITIVE_WEIGHT,
        }
        check_ranges(self, "scorer", ranges)
        check_lr_schedule(self.lr_schedule)
        if self.score_by not in SCORE_BY:
            raise DynshiftError(f"unknown score_by {self.score_by!r}; valid: {', '.join(SCORE_BY)}")
        if self.activation not in ACTIVATIONS:
            raise DynshiftError(
                f"unknown activation {self.activation!r}; valid: {', '.join(ACTIVATIONS)}"
            )
        if self.head_input not in HEAD_INPUTS:
            raise DynshiftError(
                f"unknown head_input {self.head_input!r}; valid: {', '.join(HEAD_INPUTS)}"
            )
        if self.shared_fit not in SHARED_FITS:
            raise DynshiftError(
                f"unknown shared_fit {self.shared_fit!r}; valid: {', '.join(SHARED_FITS)}"
            )
        if self.gap_scale not in GAP_SCALES:
            raise DynshiftError(
                f"unknown gap_scale {self.gap_scale!r}; valid: {', '.join(GAP_SCALES)}"
            )


NAMES = {
    "residual": "model-shared",
    "whitened": "model-shared-white",
    "predicted-gap": "model-shared-gap",
    "mapped-gap": "model-shared-map",
    "supported-gap": "model-shared-support",
    "supported-map": "model-shared-map-support",
}
# registered names of a score with settings of their own (a config with those is named so)
CHANGE_SILU = {"head_input": "with-change", "activation": "silu"}
PRESETS: dict[str, tuple[str, dict[str, str]]] = {
    "model-shared-change": ("supported-gap", CHANGE_SILU),
    "model-shared-map-change": ("supported-map", CHANGE_SILU),
}


def scorer_name(config: SharedModelConfig) -> str:
    """The registered name of a config built by hand: a preset's where it has all of the
    preset's settings, else its score's (a scorer made from the registry keeps the name it
    was made under, settings and all: `register_score_by`)."""
    for name, (by, settings) in PRESETS.items():
        if config.score_by == by and all(str(getattr(config, k)) == v for k, v in settings.items()):
            return name
    return NAMES[config.score_by]


class SharedModelScorer(LabelUnitScorer):
    """f_S(s, a) of the source's state change and a head h: the target's is f_S + h."""

    config_class = SharedModelConfig

    def __init__(
        self, config: SharedModelConfig, obs_dim: int | None = None, act_dim: int | None = None
    ) -> None:
        self.name = scorer_name(config)
        self.error_scale: torch.Tensor | None = None
        self.gap_map: torch.Tensor | None = None  # "mapped-gap": (3 obs_dim, obs_dim)
        self.gap_size: torch.Tensor | None = None  # "mapped-gap": the source's mean |h|
        self.support_x: torch.Tensor | None = None  # "supported-gap": target rows' inputs
        self.support_scale: torch.Tensor | None = None  # "supported-gap": the distance's weight
        super().__init__(config, obs_dim, act_dim)

    def make_networks(self, obs_dim: int, act_dim: int) -> dict[str, torch.nn.Module]:
        cfg = self.config
        # f_S first, then the heads: a one-head model draws its initial weights as before
        x, act = obs_dim + act_dim, cfg.activation
        nets: dict[str, torch.nn.Module] = {"shared": mlp(x, cfg.hidden, obs_dim, act)}
        head_x = x + obs_dim if cfg.head_input == "with-change" else x
        for k in range(cfg.heads):
            nets[_head_name(k)] = mlp(head_x, cfg.head, obs_dim, act)
        return nets

    def _head_x(
        self,
        x: torch.Tensor,
        shared: torch.Tensor,
        s: torch.Tensor | None = None,
        s_next: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """What the heads read: the inputs, and with "with-change" the source's standardised
        change there: a source row's own (`s`, `s_next` given), else f_S's prediction
        `shared` (detached: the heads' loss does not train f_S)."""
        if self.config.head_input != "with-change":
            return x
        if s_next is None:
            return torch.cat([x, shared.detach()], dim=1)
        assert self.scale is not None and s is not None
        return torch.cat([x, self.scale.standard_delta(s, s_next)], dim=1)

    def _difference(self, head_x: torch.Tensor) -> torch.Tensor:
        """h: the mean of the heads' predictions of the target's difference."""
        heads = [self.nets[_head_name(k)](head_x) for k in range(self.config.heads)]
        return heads[0] if len(heads) == 1 else torch.stack(heads).mean(dim=0)

    def optimiser(self, params: list[torch.nn.Parameter]) -> torch.optim.Optimizer:
        # the fused step takes about half the per-tensor one's time: a tenth off each update
        # (1 thread, 2 x 256, measured on an idle core)
        return torch.optim.Adam(params, lr=self.config.lr, fused=True)

    def _inputs(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.normalise(s), a], dim=1)

    def training_data(
        self, target: Transitions, source: Transitions, gen: torch.Generator
    ) -> dict[str, Any]:
        return self.both_domains(target, source, gen, lambda s, a, _: self._inputs(s, a))

    def loss(self, data: dict[str, Any], gen: torch.Generator) -> torch.Tensor:
        n = self.config.batch
        t = torch.randint(len(data["target_x"]), (n,), generator=gen)
        s = torch.randint(len(data["source_x"]), (n,), generator=gen)
        x_t, f_s = data["target_x"][t], self.nets["shared"]
        if self.config.shared_fit == "source":  # the target's rows train the heads alone
            with torch.no_grad():
                shared_t = f_s(x_t)
            shared_s = f_s(data["source_x"][s])
        else:
            shared = f_s(torch.cat([x_t, data["source_x"][s]]))
            shared_t, shared_s = shared[:n], shared[n:]
        head_x = self._head_x(x_t, shared_t)
        # every head fits the target on its own (the mean of their losses), not their mean
        on_target = sum(
            (shared_t + self.nets[_head_name(k)](head_x) - data["target_y"][t]).pow(2).mean()
            for k in range(self.config.heads)
        )
        on_target = self.config.target_weight * on_target / self.config.heads
        return on_target + (shared_s - data["source_y"][s]).pow(2).mean()

    def _predict(
        self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The predicted next state under the target's and the source's dynamics, in label
        units. `s_next` is a source row's own: a "with-change" head reads its change."""
        assert self.scale is not None
        x = self._inputs(s, a)
        shared = self.nets["shared"](x)
        on_target = self.scale.next_state(
            s, shared + self._difference(self._head_x(x, shared, s, s_next))
        )
        return on_target / self.scale.sigma, self.scale.next_state(s, shared) / self.scale.sigma

    def _target_residuals(self, data: Transitions) -> torch.Tensor:
        """(rows, dims) s' less the target's prediction, in label units."""
        assert self.scale is not None
        with torch.inference_mode():
            s, a = as_tensor(data.observations), as_tensor(data.actions)
            return as_tensor(data.next_observations) / self.scale.sigma - self._predict(s, a)[0]

    def after_fit(self, data: dict[str, Any], source: Transitions) -> dict[str, float]:
        """The held-out residual (label units) and, from it, each dimension's error scale; the
        mapped gap's map; a supported score's support and weight."""
        self.held_out = data["held_out"]
        if self.config.score_by in MAPPED:
            self.gap_map, self.gap_size = self._fit_gap_map(source)
        metrics: dict[str, float] = {}
        if self.held_out is None:  # too few target rows to hold any out: no whitening
            self.error_scale = torch.ones(self.obs_dim)
        else:
            residuals = self._target_residuals(self.held_out)
            per_dim = residuals.pow(2).mean(dim=0).sqrt()
            mean = rms(per_dim)
            self.error_scale = (per_dim / mean).clamp(min=FLOOR) if mean > 0 else per_dim + 1
            metrics["held_out_residual_mean"] = float(rms(residuals).mean())
        if self.config.score_by in SUPPORTED:
            metrics |= self._fit_support(data["target_x"], source, self.held_out)
        return metrics

    def _gap_size(self, on_target: torch.Tensor, on_source: torch.Tensor) -> torch.Tensor:
        """The RMS of the predicted gap, in the units `gap_scale` names."""
        assert self.error_scale is not None
        gap = on_source - on_target
        return rms(gap / self.error_scale if self.config.gap_scale == "held-out" else gap)

    def _map_parts(
        self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """A block's change dv, predicted gap h and residual r under f_S + h, in label units."""
        assert self.scale is not None
        on_target, on_source = self._predict(s, a, s_next)
        sigma = self.scale.sigma
        return (s_next - s) / sigma, on_source - on_target, s_next / sigma - on_target

    @staticmethod
    def _map_features(dv: torch.Tensor, h: torch.Tensor, h_scale: torch.Tensor) -> torch.Tensor:
        """[dv, h, dv * |h| / h_scale] in float64 (the map's inputs, module doc)."""
        size = (rms(h) / h_scale).unsqueeze(1)
        return torch.cat([dv, h, dv * size], dim=1).double()

    @torch.inference_mode()
    def _fit_gap_map(self, source: Transitions) -> tuple[torch.Tensor, torch.Tensor]:
        """The least-squares map from the source rows' features to their residuals, and the
        mean predicted gap |h| that scales the features. The normal equations are summed block
        by block: a million rows' float64 features never sit in memory at once."""
        blocks = []
        for lo in range(0, len(source), self.config.score_batch):
            rows = slice(lo, lo + self.config.score_batch)
            s, a, s_next = (
                as_tensor(x[rows])
                for x in (source.observations, source.actions, source.next_observations)
            )
            blocks.append(self._map_parts(s, a, s_next))
        h_scale = torch.cat([rms(h) for _, h, _ in blocks]).mean().clamp(min=1e-12)
        width = 3 * self.obs_dim
        xtx = torch.zeros(width, width, dtype=torch.float64)
        xty = torch.zeros(width, self.obs_dim, dtype=torch.float64)
        for dv, h, r in blocks:
            x = self._map_features(dv, h, h_scale)
            xtx += x.T @ x
            xty += x.T @ r.double()
        # contiguous, as a loaded map is: the same matmul kernel, the same scores to the bit
        return torch.linalg.lstsq(xtx, xty).solution.float().contiguous(), h_scale

    def _nearest(self, x: torch.Tensor) -> torch.Tensor:
        """Each input row's mean distance to its `support_k` nearest support rows."""
        assert self.support_x is not None
        k = min(self.config.support_k, len(self.support_x))
        return torch.cat([
            torch.cdist(x[lo : lo + NEAREST_BLOCK], self.support_x)
            .topk(k, largest=False).values.mean(dim=1)
            for lo in range(0, len(x), NEAREST_BLOCK)
        ])  # fmt: skip

    @torch.inference_mode()
    def _fit_support(
        self, target_x: torch.Tensor, source: Transitions, held_out: Transitions | None
    ) -> dict[str, float]:
        """The support (at most `support_rows` of the target's training inputs) and the
        distance's weight (module doc), from a seeded draw of at most `SPREAD_ROWS` source
        rows; for the fit's metrics, the share of them beyond the held-out target's 90th
        percentile, the likeness and the gates they gave."""
        gen = torch.Generator().manual_seed(self.config.seed)
        pick = torch.randperm(len(target_x), generator=gen)[: self.config.support_rows]
        self.support_x = target_x[pick.sort().values].contiguous()
        rows = torch.randperm(len(source), generator=gen)[:SPREAD_ROWS].sort().values.numpy()
        s, a, s_next = (
            as_tensor(x[rows])
            for x in (source.observations, source.actions, source.next_observations)
        )
        gap, distance = self._unsupported(s, a, s_next), self._nearest(self._inputs(s, a))
        # no held-out target rows: nothing measures the source against the target's own spread
        beyond, outside, inside, likeness, alike = 1.0, 1.0, 1.0, 1.0, 1.0
        if held_out is not None:
            inputs = self._inputs(as_tensor(held_out.observations), as_tensor(held_out.actions))
            median, edge = torch.quantile(self._nearest(inputs), torch.tensor([0.5, OWN_QUANTILE]))
            beyond = float((distance > edge).float().mean())
            outside = _ramp(beyond, 1 - OWN_QUANTILE, 1.0)
            inside = _ramp(1 - beyond, *INSIDE)
            within_median = float((distance <= median).float().mean())
            likeness = within_median / max(1 - beyond, 1e-12) / (0.5 / OWN_QUANTILE)
            alike = _ramp(likeness, *ALIKE)
        gates = outside * inside * alike
        weight = self.config.support * gates * gap.std() / distance.std().clamp(min=1e-12)
        self.support_scale = weight.reshape(1)
        return {
            "support_beyond": beyond,
            "support_outside": outside,
            "support_inside": inside,
            "support_likeness": likeness,
            "support_alike": alike,
        }

    def extra_tensors(self) -> dict[str, torch.Tensor]:
        assert self.error_scale is not None
        extra = {**super().extra_tensors(), "error_scale": self.error_scale}
        if self.gap_map is not None and self.gap_size is not None:
            extra |= {"gap_map": self.gap_map, "gap_size": self.gap_size}
        if self.support_x is not None and self.support_scale is not None:
            extra |= {"support_x": self.support_x, "support_scale": self.support_scale}
        return extra

    def load_extra(self, tensors: dict[str, torch.Tensor]) -> None:
        super().load_extra(tensors)
        self.error_scale = tensors["error_scale"]
        self.gap_map, self.gap_size = tensors.get("gap_map"), tensors.get("gap_size")
        self.support_x, self.support_scale = tensors.get("support_x"), tensors.get("support_scale")

    def _unsupported(self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor) -> torch.Tensor:
        """The gap a supported score adds the distance to: the mapped one or the predicted."""
        if self.config.score_by in MAPPED:
            assert self.gap_map is not None and self.gap_size is not None
            dv, h, _ = self._map_parts(s, a, s_next)
            return rms(self._map_features(dv, h, self.gap_size).float() @ self.gap_map)
        return self._gap_size(*self._predict(s, a, s_next))

    def score_rows(self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor) -> torch.Tensor:
        assert self.scale is not None and self.error_scale is not None
        if self.config.score_by in MAPPED + SUPPORTED:
            gap = self._unsupported(s, a, s_next)
            if self.config.score_by in SUPPORTED:
                assert self.support_scale is not None
                # closed gates (weight 0) add exactly 0: skip the distances, most of the scoring
                if bool(self.support_scale.any()):
                    gap = gap + self.support_scale * self._nearest(self._inputs(s, a))
            return -gap
        on_target, on_source = self._predict(s, a, s_next)
        if self.config.score_by == "predicted-gap":
            return -self._gap_size(on_target, on_source)
        residual = s_next / self.scale.sigma - on_target
        if self.config.score_by == "whitened":
            residual = residual / self.error_scale
        return -rms(residual)


def _ramp(value: float, zero: float, one: float) -> float:
    """0 at or below `zero`, 1 at or above `one`, linear between."""
    return min(max((value - zero) / (one - zero), 0.0), 1.0)


def _head_name(k: int) -> str:
    """The k-th head's network name (the first keeps the name of a one-head model's)."""
    return "head" if k == 0 else f"head{k}"


SUMMARIES = {
    "residual": "minus the residual of s' under a source model plus a small target head",
    "whitened": "that residual with each dimension in units of the model's held-out error",
    "predicted-gap": "minus the size of the target head: the gap that model predicts",
    "mapped-gap": "minus the residual's part that a linear map of the row's own change explains",
    "supported-gap": "the predicted gap plus the row's distance from the target's rows",
    "supported-map": "the mapped gap plus the row's distance from the target's rows",
    "model-shared-change": "the supported gap of a SiLU head that also reads the source's change",
    "model-shared-map-change": "the supported map of the SiLU head that reads the source's change",
}
register_score_by(SharedModelScorer, NAMES, SUMMARIES, PRESETS)
