"""The scorer registry: name -> how to make, load and use a scorer.

Each scorer module registers its names at its bottom; `dynshift.scoring` imports every module
of the package, so a new scorer is one new file here (plus its test). `dynshift filter
--scorer`, `dynshift train` and their errors read the names from `SCORERS`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import torch

from dynshift.core.overrides import with_settings
from dynshift.core.registry import Registry
from dynshift.scoring.base import Scorer, read_config

C = TypeVar("C")
# Chosen by the ground-truth leaderboard (docs/leaderboard.md): over the full boards recorded
# with the shipped policies (the three envs, one recording), the first scorer that needs no
# labels by its worst case, then its mean, among those above random on every case that keep
# 0.95 of every same-behaviour mixture; a test holds the two together. The shared model learns
# what both dynamics share from the many source rows and the target's difference in a small
# head. The head reads the source's change beside s and a: a mass shift's gap follows that
# change and a broken joint's shows in it (Hopper's 0.2x joint range 0.307 to 0.680); SiLU
# networks, smooth as the dynamics are between contacts, keep more of every mass shift (the
# worst case, +0.168 to +0.218), and so does reading the residual through a linear map of the
# row's own change (+0.232), the form a mass shift's gap takes. Where the target never
# was the head knows nothing and predicts about no gap, which loses a mixture's shifted half;
# the distance from the target's rows, weighed in only where part of the source lies over
# them as the target's own rows do, puts it back (0.97 of Walker2d's morphology mixture).
DEFAULT_SCORER = "model-shared-map-change"


@dataclass(frozen=True)
class ScorerEntry:
    """One registered scorer.

    Attributes:
        name: The `--scorer` spelling, also stored as "scorer" in a saved model's config.json.
        make: A fresh, untrained scorer from (seed, ``key=value`` settings).
        load: The scorer saved by its `save` in a folder.
        estimates: What its score means to training: "similarity" (h: higher is closer,
            usable as the igdf weight) or "delta" (a log density-ratio, DARA's reward
            correction).
        summary: One line for docs and help.
        td_weight: The Q-loss weight of a kept source row from its score and alpha (igdf):
            alpha * h for the paper's h = exp(phi^T psi) (Eq. 10); a scorer whose score is a raw
            similarity maps it through exp first, so no weight is ever negative.
        trains: Whether it learns from the data, and so has settings (oracle and random do
            not).
    """

    name: str
    make: Callable[[int, Mapping[str, str]], Scorer]
    load: Callable[[Path], Scorer]
    estimates: str
    summary: str
    td_weight: Callable[[torch.Tensor, float], torch.Tensor] = lambda h, alpha: alpha * h
    trains: bool = True


SCORERS: Registry[ScorerEntry] = Registry("scorer")


def configured(config: C, settings: Mapping[str, str], fixed: tuple[str, ...] = ("seed",)) -> C:
    """`config` with a scorer's ``key=value`` settings applied (`fixed` fields excluded)."""
    return with_settings(config, settings, "scorer", fixed=fixed)


def make_scorer(name: str, seed: int = 0, overrides: Mapping[str, str] | None = None) -> Scorer:
    """A fresh, untrained scorer: its default config with `key=value` overrides applied."""
    return SCORERS.get(name).make(seed, overrides or {})


def load_scorer(path: str | Path) -> Scorer:
    """A trained scorer saved by `Scorer.save` (a folder with config.json and tensors)."""
    config: dict[str, Any] = read_config(Path(path))
    return SCORERS.get(str(config.get("scorer"))).load(Path(path))


def scorer_entry(scorer: Scorer) -> ScorerEntry:
    """The registry entry a scorer was made from."""
    return SCORERS.get(scorer.name)
