"""Judging scorers on the labelled suite: rows, the resumable results file, the ranking.

A row is one (case, scorer, seed): the scorer is made with its default settings and that seed,
fitted on the case's target and source, and its top xi of the source is judged against the
labels (precision against the best possible selection of that size, Spearman(score, -gap),
the kept set's mean gap over the source's) with its fit-and-score time. Each row names the
content hashes of its data, the versions and the machine, so a table assembled over several
sittings says what every number came from.

Scorers are ranked by their worst case first: skill = (precision - random) / (1 - random),
0 for a random filter and 1 for the labels themselves, comparable between cases whose random
precision differs (0.25 with xi = 0.25; 0.5 where half the source has gap 0); the lowest
mean skill over a scorer's cases is its worst case, ties broken by the mean.
"""

from __future__ import annotations

import importlib
import json
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import numpy as np

from dynshift.core.errors import DynshiftError
from dynshift.core.files import atomic_write_text
from dynshift.core.overrides import key_values
from dynshift.core.provenance import machine
from dynshift.core.transitions import Transitions
from dynshift.data.minari_io import versions
from dynshift.filtering.select import label_agreement, select_top
from dynshift.scoring import SCORERS, Scorer, make_scorer

ENTRY_POINTS = "dynshift.scorers"


def every_scorer() -> list[str]:
    """The registered scorers and those other packages declare as entry points."""
    plugins = [ep.name for ep in entry_points(group=ENTRY_POINTS)]
    return [*SCORERS, *sorted(set(plugins) - set(SCORERS))]


def scorer_factory(name: str) -> Callable[[int], Scorer]:
    """seed -> a fresh scorer: a registered name, an entry point, or ``module:attr``.

    An outside scorer is any callable taking ``seed`` and returning an object with the
    `Scorer` protocol's `fit` and `score`; it is judged exactly like the package's own.
    """
    if name in SCORERS:
        return lambda seed: make_scorer(name, seed=seed)
    spelled = with_spelled_settings(name)
    if spelled is not None:
        base, settings = spelled
        try:
            make_scorer(base, 0, settings)  # a bad setting fails here, before any data
        except DynshiftError as exc:
            raise DynshiftError(f"scorer {name}: {exc}") from None
        return lambda seed: make_scorer(base, seed, settings)
    for ep in entry_points(group=ENTRY_POINTS):
        if ep.name == name:
            return _checked(ep.load(), name)
    if ":" in name:
        module, _, attr = name.partition(":")
        if not all(part.isidentifier() for part in (*module.split("."), attr)):
            raise DynshiftError(
                f"scorer {name!r}: an outside scorer is module:attr, a module's dotted path "
                "and a name in it (e.g. mypackage.scorers:Nearest)"
            )
        try:
            target = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise DynshiftError(f"scorer {name}: cannot import it ({exc})") from None
        return _checked(target, name)
    raise DynshiftError(
        f"unknown scorer {name!r}; valid: {', '.join(every_scorer())}, NAME:key=value;... "
        "(a registered scorer with settings) or module:attr"
    )


def with_spelled_settings(name: str) -> tuple[str, dict[str, str]] | None:
    """A registered scorer with settings spelled in its name, ``NAME:key=value;key=value``
    (";" between settings: a tuple's value has commas), as (NAME, settings); None if `name`
    does not start with a registered scorer's name and a colon (module:attr, or a plain name),
    an error if it sets settings on a name that is not registered. A board judges a setting
    as its own scorer under that spelling, and the row's name says how to make it again."""
    base, colon, text = name.partition(":")
    if not colon or base not in SCORERS:
        if colon and "=" in text:  # settings of a name that is not registered: not module:attr
            raise DynshiftError(
                f"scorer {name}: unknown scorer {base!r} to set {text!r} on; valid: "
                f"{', '.join(SCORERS)}"
            )
        return None
    # no settings after the colon would judge the plain scorer again under another name
    return base, key_values(text.split(";"), f"scorer {name}")


def _checked(factory: Any, name: str) -> Callable[[int], Scorer]:
    """The factory, once it has made a scorer (seed 0) with the protocol's fit and score:
    a callable that is not a scorer's factory fails here, before any data is recorded."""
    if not callable(factory):
        raise DynshiftError(f"scorer {name}: {factory!r} is not callable (seed -> scorer)")
    try:
        made = factory(seed=0)
    except Exception as exc:  # an outside factory may fail any way: one line, not a traceback
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise DynshiftError(f"scorer {name}: calling it with seed=0 failed ({reason})") from None
    lacking = [m for m in ("fit", "score") if not callable(getattr(made, m, None))]
    if lacking:
        raise DynshiftError(
            f"scorer {name}: what it returns ({type(made).__name__}) has no "
            f"{' or '.join(lacking)} method; a scorer has fit(target, source) and score(data)"
        )
    return lambda seed: factory(seed=seed)


def seeded(name: str) -> bool:
    """Whether seeds change the scorer (a deterministic one is judged on seed 0 only)."""
    return name not in ("oracle", "otdf")


def measure(
    name: str, target: Transitions, source: Transitions, xi: float, seed: int
) -> dict[str, Any]:
    """One scorer fitted with `seed` and judged against the source's labels."""
    return judged(scorer_factory(name)(seed), name, target, source, xi)


def judged(
    scorer: Scorer, name: str, target: Transitions, source: Transitions, xi: float
) -> dict[str, Any]:
    """A fresh scorer (any settings) fitted on the case and judged against its labels: the
    board's measures, its fit-and-score time, its config and its fit's metrics."""
    if source.gaps is None:
        raise DynshiftError("the source has no dynamics-gap labels to judge against")
    start = time.perf_counter()
    report = scorer.fit(target, source)
    scores = np.asarray(scorer.score(source), dtype=np.float64)
    seconds = time.perf_counter() - start
    if scores.shape != (len(source),) or not np.isfinite(scores).all():
        raise DynshiftError(f"scorer {name} returned {scores.shape} scores, or NaN/inf")
    keep, _ = select_top(scores, xi)
    agreement = label_agreement(scores, source.gaps, keep)
    return {
        "precision": agreement["precision"],
        "random_precision": agreement["random_precision"],
        "spearman": agreement["spearman_score_vs_negative_gap"],
        "kept_over_source_gap": agreement["kept_over_source_gap"],
        "seconds": seconds,
        "config": _config(scorer),
        "fit_metrics": fit_metrics(report),
    }


def fit_metrics(report: Any) -> dict[str, float]:
    """The finite numbers a fit reported (a residual model's held-out target error, in the
    label's units, is what says how small a gap it can resolve); an outside scorer's fit may
    report none."""
    metrics = getattr(report, "metrics", None) or {}
    return {
        str(k): float(v)
        for k, v in metrics.items()
        if isinstance(v, (int, float)) and np.isfinite(v)
    }


def _config(scorer: Scorer) -> dict[str, Any]:
    """Every setting of the scorer (an outside one may have none to report)."""
    try:
        return dict(scorer.config_dict())
    except AttributeError:
        return {"scorer": getattr(scorer, "name", type(scorer).__name__)}


def made_with(target: Transitions, source: Transitions, ids: list[str]) -> dict[str, Any]:
    return {
        "datasets": ids,
        "target_sha256": target.content_hash(),
        "source_sha256": source.content_hash(),
        "versions": versions(),
        "machine": machine(),
    }


class Results:
    """The rows so far, in one JSON file rewritten atomically after each (a killed run
    resumes with the rows it had)."""

    def __init__(self, path: Path, fresh: bool = False) -> None:
        self.path = Path(path)
        self.rows: list[dict[str, Any]] = (
            json.loads(self.path.read_text()) if self.path.exists() and not fresh else []
        )

    def has(self, case: str, scorer: str, seed: int, datasets: list[str]) -> bool:
        """Whether a row measured `scorer` on these datasets (ids that name their policies:
        a row of data recorded with other policy files is no longer this case's)."""
        return any(
            _key(r) == (case, scorer, seed) and r["made_with"]["datasets"] == datasets
            for r in self.rows
        )

    def other_bytes(
        self, case: str, seed: int, datasets: list[str], recording: tuple[str, str]
    ) -> list[str]:
        """The scorers whose row of this draw was measured on other bytes under the same ids
        (another machine's recording, `case_bytes`)."""
        return [
            r["scorer"]
            for r in self.rows
            if (r["case"], r["seed"]) == (case, seed)
            and r["made_with"]["datasets"] == datasets
            and (r["made_with"]["target_sha256"], r["made_with"]["source_sha256"]) != recording
        ]

    def add(self, row: dict[str, Any]) -> None:
        """Adds a new measurement; it replaces a row of the same (case, scorer, seed), which
        can only be one on data that other policy files recorded (`has`)."""
        self.rows = [r for r in self.rows if _key(r) != _key(row)]
        self.rows.append(row)
        self._write()

    def take_in(self, rows: Iterable[dict[str, Any]]) -> None:
        """Adds the rows whose (case, scorer, seed) it lacks, in order, and writes the file once
        (a merge of several boards is one write, not one per row)."""
        keys, before = {_key(r) for r in self.rows}, len(self.rows)
        for row in rows:
            if _key(row) not in keys:
                keys.add(_key(row))
                self.rows.append(row)
        if len(self.rows) != before:
            self._write()

    def _write(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.path, json.dumps(self.rows, indent=1) + "\n")


def _key(row: dict[str, Any]) -> tuple[str, str, int]:
    return row["case"], row["scorer"], row["seed"]


@dataclass(frozen=True)
class Standing:
    """A scorer's record over the suite.

    Attributes:
        scorer: Its name.
        worst: Its lowest skill over the cases (mean over seeds per case).
        worst_case: The case where that happened.
        mean: Its mean skill over the cases.
        cases: How many cases it has rows for.
        seconds: Its mean fit-and-score time.
        mixtures: Its lowest precision (mean over seeds) on a same-behaviour mixture case;
            None where it has none.
    """

    scorer: str
    worst: float
    worst_case: str
    mean: float
    cases: int
    seconds: float
    mixtures: float | None = None


# On the board to bound it, never a choice for data without labels.
CONTROLS = ("oracle", "random")
# A same-behaviour mixture (half of the source in the target's own dynamics) is where the
# paper's scorer keeps nearly all the target-like rows; the default must keep this share of
# them on every one (a user whose source is partly target-like never gets worse curation from
# the default than from the paper), and be above random on every case.
MIXTURE_FAMILY = "mixture"
MIXTURE_FLOOR = 0.95


def eligible(standing: Standing) -> bool:
    """Whether it may be the default: above random on every case it was judged on and keeping
    at least MIXTURE_FLOOR of every mixture's target-like rows."""
    keeps = standing.mixtures is None or standing.mixtures >= MIXTURE_FLOOR
    return standing.worst > 0 and keeps


def best_filter(rows: list[dict[str, Any]]) -> Standing | None:
    """The default's rule: the first scorer by the ranking that is not a control and is
    `eligible`; where none is, the first that is not a control (None: only controls ran)."""
    candidates = [s for s in standings(rows) if s.scorer not in CONTROLS]
    return next((s for s in candidates if eligible(s)), candidates[0] if candidates else None)


def skill(row: dict[str, Any]) -> float:
    """0 for a random filter, 1 for the best possible selection."""
    chance = row["random_precision"]
    return (row["precision"] - chance) / (1.0 - chance) if chance < 1 else 0.0


def by_case(rows: Iterable[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """(case, scorer) -> its rows over seeds."""
    out: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault((r["case"], r["scorer"]), []).append(r)
    return out


def standings(rows: list[dict[str, Any]]) -> list[Standing]:
    """Every scorer, best first: by worst case, then mean skill (the default's rule).

    A scorer judged on fewer cases than another ranks below it whatever its skill: its worst
    case is over less of the suite, so a partial board cannot crown a partially run scorer.
    """
    groups = by_case(rows)
    out = []
    for name in sorted({s for _, s in groups}):
        mine = {c: g for (c, s), g in groups.items() if s == name}
        per_case = {c: float(np.mean([skill(r) for r in g])) for c, g in mine.items()}
        worst_case = min(per_case, key=lambda c: per_case[c])
        seconds = [r["seconds"] for g in mine.values() for r in g]
        mixtures = [
            float(np.mean([r["precision"] for r in g]))
            for g in mine.values()
            if g[0]["family"] == MIXTURE_FAMILY
        ]
        out.append(
            Standing(
                name,
                per_case[worst_case],
                worst_case,
                float(np.mean(list(per_case.values()))),
                len(per_case),
                float(np.mean(seconds)),
                min(mixtures) if mixtures else None,
            )
        )
    return sorted(out, key=lambda s: (-s.cases, -s.worst, -s.mean))
