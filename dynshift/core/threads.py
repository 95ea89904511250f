"""How many threads torch computes with: the cores other work leaves free, measured as it runs.

Torch starts one thread per core. On a machine where another process keeps a core busy, its
threads spin and wait for each other at every operation, and a two-thread SAC update runs ten
times slower than on one thread (docs/benchmarks.md, threads). So dynshift counts the cores
that other processes leave idle (Linux's /proc/stat, less this process's own CPU time) and
gives torch that many threads, at least one; training loops ask again every `RECHECK_SECONDS`
(`Governor.tick`, a clock read between checks), so a neighbour that starts or stops midway
moves the count. ``OMP_NUM_THREADS`` or ``dynshift --threads N`` fixes the count instead;
`choice()` is what provenance records.

Where /proc/stat cannot be read (not Linux), torch's own default stands.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

RECHECK_SECONDS = 10.0
FIRST_WINDOW = 0.2  # seconds of /proc/stat sampled before the first choice


@dataclass(frozen=True)
class Sample:
    """CPU time so far: the machine's busy and total jiffies, and this process's own."""

    busy: int
    total: int
    own: int
    at: float


def sample() -> Sample | None:
    """The counters now, or None where /proc cannot be read."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
        own_fields = Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    values = [int(v) for v in fields[:8]]  # user nice system idle iowait irq softirq steal
    idle = values[3] + values[4]
    own = int(own_fields[11]) + int(own_fields[12])  # utime + stime of every thread
    return Sample(sum(values) - idle, sum(values), own, time.monotonic())


def free_cores(before: Sample, after: Sample, cores: int) -> float:
    """Cores not used by other processes between two samples (this one's own use is free)."""
    total = after.total - before.total
    if total <= 0:
        return float(cores)
    others = (after.busy - before.busy) - (after.own - before.own)
    return max(0.0, cores * (1 - max(0, others) / total))


def omp_threads() -> int | None:
    """The count ``OMP_NUM_THREADS`` fixes, if it holds a positive integer."""
    omp = os.environ.get("OMP_NUM_THREADS", "")
    return int(omp) if omp.isdigit() and int(omp) > 0 else None


def threads_for(free: float, cores: int) -> int:
    """Whole threads for `free` cores: a core counts when at least 3/4 of it is free."""
    return max(1, min(cores, int(free + 0.25)))


class Governor:
    """Keeps torch's thread count at the measured free cores (module doc)."""

    def __init__(self) -> None:
        self.requested: int | None = None
        self.fixed: int | None = None
        self.source = "torch default"
        self.last: Sample | None = None
        self.next_check = 0.0
        self.started = False
        self.current: int | None = None  # the count it set last (None: it has set none)

    def request(self, threads: int | None) -> None:
        """``dynshift --threads N``: the count every stage uses once it starts (None: measure)."""
        self.requested, self.started = threads, False

    def _fix(self, threads: int, source: str) -> None:
        import torch

        self.fixed, self.source, self.current = threads, source, threads
        torch.set_num_threads(threads)

    def start(self) -> None:
        """The first choice, once per process (a stage about to compute calls it): --threads,
        else OMP_NUM_THREADS, else a short measurement."""
        if self.started:
            return
        self.started = True
        if self.requested is not None:
            self._fix(self.requested, "--threads")
            return
        if (omp := omp_threads()) is not None:
            self._fix(omp, "OMP_NUM_THREADS")
            return
        first = sample()
        if first is None:
            return
        time.sleep(FIRST_WINDOW)
        self.last = first
        self.source = "measured"
        self._apply(force=True)

    def tick(self) -> None:
        """Called often from training loops; re-measures every `RECHECK_SECONDS`."""
        if self.fixed is not None or self.last is None or time.monotonic() < self.next_check:
            return
        self._apply()

    def _apply(self, force: bool = False) -> None:
        import torch

        now = sample()
        if now is None or self.last is None:
            return
        cores = os.cpu_count() or 1
        want = threads_for(free_cores(self.last, now, cores), cores)
        self.last, self.next_check = now, now.at + RECHECK_SECONDS
        if force or want != torch.get_num_threads():
            torch.set_num_threads(want)
        self.current = want

    def chooser(self) -> str:
        """What chooses the count: what did, or what will when a stage starts."""
        if self.started:
            return self.source
        if self.requested is not None:
            return "--threads"
        return "OMP_NUM_THREADS" if omp_threads() is not None else self.source

    def choice(self) -> dict[str, object]:
        """What provenance records: the thread count now and what chose it."""
        import torch

        return {"threads": torch.get_num_threads(), "chosen_by": self.chooser()}


GOVERNOR = Governor()
