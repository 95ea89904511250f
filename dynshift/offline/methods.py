"""The training methods as a registry: the batch of every step and each row's Q-loss weight.

* ``target-only``: B target transitions.
* ``bc``: behaviour cloning on ``target-only``'s batches (the actor's every weight 1): the
  floor every offline RL table carries.
* ``mix`` (the paper's "w/o Aug"): B transitions uniformly from target and all source data.
* ``igdf-static``: ``mix`` with a source curated beforehand by `dynshift filter`.
* ``dara``: ``mix`` with source rewards relabelled r + eta * clip(delta, -10, 10).
* ``balanced``: B/2 target and B/2 uniformly drawn source transitions, weight 1 (the control
  with igdf's target share and no filter).
* ``igdf`` (Algorithm 1): B/2 target transitions and B/(2 xi) source transitions, of which the
  top xi by the frozen scorer's h are kept and weighted alpha * h in the Q loss.
* ``igdf-shuffled``: ``igdf`` with its scores shuffled over the source rows, so the kept rows
  carry igdf's weights but are a uniform choice (the control that credits the filter's choice
  of rows, apart from its down-weighting of the source).

The scorer is frozen, so h of every source transition is computed once up front; a step's
selection is then a top-k over the sampled rows' precomputed scores, identical to scoring them
on the fly. Adding a method is one `METHODS.add` here (plus its test); `dynshift train
--method`, `compare` and their errors read the names from the table.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import torch

from dynshift.core.errors import DynshiftError
from dynshift.core.registry import Registry
from dynshift.core.transitions import Transitions
from dynshift.filtering.select import best_rows
from dynshift.scoring.registry import DEFAULT_SCORER

Batch = dict[str, torch.Tensor]


@dataclass(frozen=True)
class Arrays:
    """Transitions as float32 tensors with IQL's names (states already normalised)."""

    s: torch.Tensor
    a: torch.Tensor
    r: torch.Tensor
    s_next: torch.Tensor
    done: torch.Tensor

    @classmethod
    def of(
        cls, data: Transitions, mean: np.ndarray, std: np.ndarray, rewards: np.ndarray | None = None
    ) -> Arrays:
        """`data` with states normalised by (mean, std); `rewards` replaces the data's."""

        def f32(x: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))

        return cls(
            f32((data.observations - mean) / std),
            f32(data.actions),
            f32(data.rewards if rewards is None else rewards),
            f32((data.next_observations - mean) / std),
            f32(data.terminals),
        )

    def __len__(self) -> int:
        return len(self.s)

    def rows(self, index: torch.Tensor) -> Batch:
        """The rows at `index`, keyed as IQL's update reads them."""
        return {
            "s": self.s[index],
            "a": self.a[index],
            "r": self.r[index],
            "s_next": self.s_next[index],
            "done": self.done[index],
        }


def cat(parts: list[Batch]) -> Batch:
    """Row-wise concatenation of batches with the same keys."""
    return {k: torch.cat([p[k] for p in parts]) for k in parts[0]}


def shuffled_scores(scores: np.ndarray, seed: int) -> np.ndarray:
    """`scores` permuted over the rows: each row's weight is now another row's, so a top-xi
    choice by them is uniform over the source while the kept weights keep their distribution."""
    return scores[np.random.default_rng([seed, 0x5C0E]).permutation(len(scores))]


def dara_rewards(
    rewards: np.ndarray, delta: np.ndarray, eta: float = 0.1, clip: float = 10.0
) -> np.ndarray:
    """DARA's relabelled source rewards: r + eta * clip(delta, -clip, clip)."""
    return rewards + eta * np.clip(delta, -clip, clip)


@dataclass(frozen=True)
class Method:
    """One training method.

    Attributes:
        name: The `--method` spelling.
        summary: One line for docs and help.
        needs_source: Whether it trains on source data at all.
        scores: The scorer estimate it needs per source transition: "similarity" (igdf's h),
            "delta" (DARA's correction) or None.
        default_scorer: The scorer trained per run when no saved one is given.
        fixed_scorer: The method is defined by its scorer (oracle ranks by the ground-truth
            labels): ``--scorer`` and ``--scorer-model`` cannot replace it.
        draw: One step's batch from the sampler's data, generator and settings.
        relabel: New source rewards from (rewards, scores, eta), or None to keep them.
        shuffled: The source scores are permuted over the rows (seeded by the run's seed)
            before training: the weights keep their distribution, the ranking its meaning lost.
        cloning: The actor clones the batch's actions (every advantage weight 1), IQL's
            critics unused.
    """

    name: str
    summary: str
    needs_source: bool
    draw: Callable[[Sampler], Batch]
    scores: str | None = None
    default_scorer: str | None = None
    fixed_scorer: bool = False
    relabel: Callable[[np.ndarray, np.ndarray, float], np.ndarray] | None = None
    shuffled: bool = False
    cloning: bool = False


METHODS: Registry[Method] = Registry("method")


class Sampler:
    """Draws each step's batch for one method from its own seeded generator."""

    def __init__(
        self,
        method: str,
        target: Arrays,
        source: Arrays | None,
        batch: int,
        seed: int,
        scores: np.ndarray | None = None,
        xi: float = 0.25,
        alpha: float = 1.0,
        td_weight: Callable[[torch.Tensor, float], torch.Tensor] | None = None,
    ) -> None:
        self.method = METHODS.get(method)
        if self.method.needs_source and source is None:
            raise DynshiftError(f"method {method} needs a source dataset")
        if self.method.scores is not None and scores is None:
            raise DynshiftError(f"method {method} needs the source scores ({self.method.scores})")
        if not 0 < xi <= 1:
            raise DynshiftError(f"xi must be in (0, 1], got {xi}")
        self.target, self.source, self.batch = target, source, batch
        self.xi, self.alpha = xi, alpha
        self.td_weight = td_weight or (lambda h, a: a * h)  # Eq. 10: alpha * h
        self.scores = None if scores is None else torch.as_tensor(scores, dtype=torch.float32)
        self.gen = torch.Generator().manual_seed(seed)

    def draw(self, data: Arrays, n: int) -> torch.Tensor:
        """`n` row indices of `data`, uniformly with replacement."""
        return torch.randint(len(data), (n,), generator=self.gen)

    def sample(self) -> Batch:
        """One step's batch: target rows first, then the rows of the source at
        ``source_index`` (absent for a batch of target rows only)."""
        return self.method.draw(self)

    def batches(self, draws: int) -> Iterator[Batch]:
        """`draws` batches, with the generator set back after the last, so that measuring what
        a method draws does not change the run's own batches."""
        state = self.gen.get_state()
        try:
            for _ in range(draws):
                yield self.sample()
        finally:
            self.gen.set_state(state)

    def source_shares(self, draws: int = 1000) -> dict[str, float]:
        """How much of what IQL learns from comes from the source, averaged over `draws`
        batches.

        ``rows``: the source's share of the rows, which V's expectile loss and the policy's
        AWR loss see unweighted; ``q_weight``: its share of the Q loss's weight. They tell
        methods apart by how much source they train on, whatever rows they choose: with the
        paper's h near e^-1, igdf's kept half of the rows carries about a quarter of the Q
        loss.
        """
        rows = weight = 0.0
        for batch in self.batches(draws):
            n = len(batch.get("source_index", ()))
            rows += n / len(batch["weight"])
            source_weight = float(batch["weight"][len(batch["weight"]) - n :].sum())
            weight += source_weight / float(batch["weight"].sum())
        return {"rows": rows / draws, "q_weight": weight / draws}

    def drawn_source(self, gaps: np.ndarray, draws: int = 1000) -> dict[str, float]:
        """What the source rows a method draws hold, over `draws` batches, judged by the true
        dynamics gap (one label per source row, `dynshift.data.labels`): the filter's precision
        as IQL sees it, per-batch selection and weights included, and what the choice does to
        the rewards and terminals IQL learns from.

        ``precision``: the share of drawn rows among the source's best xi by gap (the rule of
        `label_agreement`; ``random_precision`` is what a uniform draw scores); ``gap_ratio``:
        their mean gap over the source's, ``weighted_gap_ratio`` the same weighted by each
        row's Q-loss weight; ``reward_ratio``: their mean reward (as trained on: scaled, and
        relabelled for dara) over the source's; ``terminal_share`` and
        ``source_terminal_share``: how often a drawn row and a source row end an episode.
        """
        if not self.method.needs_source:
            raise DynshiftError(f"method {self.method.name} draws no source rows")
        source, gaps = _source(self), np.asarray(gaps, dtype=np.float64)
        best = best_rows(gaps, max(1, round(self.xi * len(gaps))))  # select_top's count
        drawn, weights = [], []
        for batch in self.batches(draws):
            drawn.append(batch["source_index"].numpy())
            weights.append(batch["weight"][len(batch["weight"]) - len(drawn[-1]) :].numpy())
        index, weight = np.concatenate(drawn), np.concatenate(weights)
        rewards, done = source.r.numpy().astype(np.float64), source.done.numpy()
        return {
            "precision": float(best[index].mean()),
            "random_precision": float(best.mean()),
            "gap_ratio": float(gaps[index].mean() / gaps.mean()),
            "weighted_gap_ratio": float(np.average(gaps[index], weights=weight) / gaps.mean()),
            "reward_ratio": float(rewards[index].mean() / rewards.mean()),
            "terminal_share": float(done[index].mean()),
            "source_terminal_share": float(done.mean()),
        }


def _source(sampler: Sampler) -> Arrays:
    assert sampler.source is not None  # checked when the sampler was made
    return sampler.source


def _target_only(sampler: Sampler) -> Batch:
    rows = sampler.target.rows(sampler.draw(sampler.target, sampler.batch))
    return {**rows, "weight": torch.ones(sampler.batch)}


def _uniform_union(sampler: Sampler) -> Batch:
    """B rows drawn uniformly from target and source together (the paper's "w/o Aug")."""
    source = _source(sampler)
    n_target, n_all = len(sampler.target), len(sampler.target) + len(source)
    index = torch.randint(n_all, (sampler.batch,), generator=sampler.gen)
    is_target = index < n_target
    source_index = index[~is_target] - n_target
    parts = [sampler.target.rows(index[is_target]), source.rows(source_index)]
    return {**cat(parts), "weight": torch.ones(sampler.batch), "source_index": source_index}


def _balanced(sampler: Sampler) -> Batch:
    """B/2 target rows and B/2 uniformly drawn source rows, weight 1: igdf's target share
    without its filter, the control that credits the filter alone."""
    source = _source(sampler)
    target = sampler.target.rows(sampler.draw(sampler.target, sampler.batch // 2))
    index = sampler.draw(source, sampler.batch - sampler.batch // 2)
    return {
        **cat([target, source.rows(index)]),
        "weight": torch.ones(sampler.batch),
        "source_index": index,
    }


def _igdf(sampler: Sampler) -> Batch:
    """Algorithm 1: B/2 target rows; the top xi of B/(2 xi) source rows by score, weighted by
    the scorer's TD weight (alpha * h for the paper's scorer)."""
    assert sampler.scores is not None
    source = _source(sampler)
    n_source = round(sampler.batch / (2 * sampler.xi))
    n_keep = round(sampler.xi * n_source)
    target = sampler.target.rows(sampler.draw(sampler.target, sampler.batch // 2))
    candidates = sampler.draw(source, n_source)
    h = sampler.scores[candidates]
    # The top xi by h; stable order, so ties keep the earlier draw.
    top = torch.argsort(h, descending=True, stable=True)[:n_keep]
    weight = torch.cat([torch.ones(sampler.batch // 2), sampler.td_weight(h[top], sampler.alpha)])
    return {
        **cat([target, source.rows(candidates[top])]),
        "weight": weight,
        "source_index": candidates[top],
    }


METHODS.add("target-only", Method("target-only", "B target transitions", False, _target_only))
METHODS.add(
    "bc",
    Method("bc", "behaviour cloning on B target transitions", False, _target_only, cloning=True),
)
METHODS.add(
    "mix",
    Method("mix", "B transitions uniformly from target and all source data", True, _uniform_union),
)
METHODS.add(
    "balanced",
    Method("balanced", "B/2 target rows and B/2 uniform source rows, weight 1", True, _balanced),
)
METHODS.add(
    "igdf",
    Method(
        "igdf",
        "B/2 target rows and the top xi of B/(2 xi) source rows by h, weighted alpha * h",
        True,
        _igdf,
        scores="similarity",
        default_scorer=DEFAULT_SCORER,
    ),
)
METHODS.add(
    "igdf-shuffled",
    Method(
        "igdf-shuffled",
        "igdf with its scores shuffled over the source rows: its weights, a uniform choice",
        True,
        _igdf,
        scores="similarity",
        default_scorer=DEFAULT_SCORER,
        shuffled=True,
    ),
)
METHODS.add(
    "oracle",
    Method(
        "oracle",
        "igdf's sampler ranking by the ground-truth gap label (the ceiling; labelled source)",
        True,
        _igdf,
        scores="similarity",
        default_scorer="oracle",
        fixed_scorer=True,
    ),
)
METHODS.add(
    "igdf-static",
    Method(
        "igdf-static",
        "mix with a source curated beforehand by dynshift filter",
        True,
        _uniform_union,
    ),
)
METHODS.add(
    "dara",
    Method(
        "dara",
        "mix with source rewards relabelled r + eta * clip(delta, -10, 10)",
        True,
        _uniform_union,
        scores="delta",
        default_scorer="dara",
        relabel=dara_rewards,
    ),
)
