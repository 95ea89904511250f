"""Scorers: how well a source transition follows the target dynamics (higher = closer).

Every scorer implements the small `Scorer` protocol and registers itself in `SCORERS`, so
`dynshift filter` and offline training treat them alike. One module per scorer; importing this
package imports every module in it, so a new scorer file registers itself.
"""

from __future__ import annotations

import importlib
import pkgutil

from dynshift.scoring.base import FitReport, Scorer, TorchScorer
from dynshift.scoring.registry import (
    DEFAULT_SCORER,
    SCORERS,
    ScorerEntry,
    load_scorer,
    make_scorer,
    scorer_entry,
)

for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")

__all__ = [
    "DEFAULT_SCORER",
    "SCORERS",
    "FitReport",
    "Scorer",
    "ScorerEntry",
    "TorchScorer",
    "load_scorer",
    "make_scorer",
    "scorer_entry",
]
