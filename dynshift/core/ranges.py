"""Valid ranges of numeric settings, checked when a config is built, before any work.

Each config's `__post_init__` names its fields' ranges once; `check_ranges` turns the first
value outside them (NaN and infinities included) into one line naming the field and the range,
so `--iql lr=nan` or `--set updates=-5` fail at the boundary instead of deep inside torch.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from dynshift.core.errors import DynshiftError


@dataclass(frozen=True)
class Range:
    """An interval of valid values; None leaves that side open to infinity (values stay finite).

    Attributes:
        low: The lower bound.
        high: The upper bound.
        low_open: Whether `low` itself is excluded.
        high_open: Whether `high` itself is excluded.
    """

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def holds(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            return False
        return self.high is None or not (
            value > self.high or (self.high_open and value == self.high)
        )

    def text(self) -> str:
        if self.high is None:
            assert self.low is not None
            return f"{'>' if self.low_open else '>='} {_number(self.low)}"
        left = "(" if self.low_open else "["
        right = ")" if self.high_open else "]"
        low = "-inf" if self.low is None else _number(self.low)
        return f"in {left}{low}, {_number(self.high)}{right}"


def _number(value: float) -> str:
    """A bound as a user would type it: whole numbers whole (2147483647), others short."""
    return str(int(value)) if float(value).is_integer() and abs(value) < 1e15 else f"{value:g}"


POSITIVE = Range(0, low_open=True)
AT_LEAST_ONE = Range(1)
NON_NEGATIVE = Range(0)
FRACTION = Range(0, 1, low_open=True)  # (0, 1]
OPEN_UNIT = Range(0, 1, low_open=True, high_open=True)  # (0, 1)
HALF_OPEN_UNIT = Range(0, 1, high_open=True)  # [0, 1)


def check_ranges(config: Any, what: str, ranges: Mapping[str, Range]) -> None:
    """Fails on the first field of `config` outside its range (tuples: every element).

    Raises:
        DynshiftError: ``<what> setting <field> must be <range>, got <value>``.
    """
    for name, valid in ranges.items():
        value = getattr(config, name)
        values = value if isinstance(value, tuple) else (value,)
        ok = bool(values) and all(
            isinstance(v, int | float) and not isinstance(v, bool) and valid.holds(v)
            for v in values
        )
        if not ok:
            raise DynshiftError(f"{what} setting {name} must be {valid.text()}, got {value}")


MAX_SEED = 2**32 - 1  # NumPy's and SB3's seed range
MAX_COUNT = 2**31 - 1  # sizes, steps and counts index torch and h5py arrays as int32 at most
SEED = Range(0, MAX_SEED)
COUNT = Range(1, MAX_COUNT)
# What one machine can hold, so a typo fails at the boundary instead of in the allocator:
# at most 64 threads (four per core of the largest machine dynshift is run on, 16 cores; the
# small networks here stop gaining from threads long before, and libgomp dies far above), a
# layer at most 8192 wide (8192 x 8192 floats with Adam's two moments are about 1 GB), a batch
# at most 65536 rows, a learning rate at most 1 (above it every optimiser here diverges at
# once), a loss weight or clip at most 1e6.
THREADS = Range(1, 64)
WIDTH = Range(1, 8192)
BATCH = Range(1, 65536)
LEARNING_RATE = Range(0, 1, low_open=True)
WEIGHT = Range(0, 1e6)


def check_seed(seed: int, option: str = "--seed") -> None:
    """Seeds go to NumPy, torch and SB3, which take 0 .. 2**32 - 1."""
    if not 0 <= seed <= MAX_SEED:
        raise DynshiftError(f"{option} must be in [0, {MAX_SEED}], got {seed}")
