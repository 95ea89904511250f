"""A rich progress bar for long stages (SAC, IQL): steps, steps/s, the last score, the ETA."""

from __future__ import annotations

import time

from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeRemainingColumn,
)


class ProgressBar:
    """Callable as a progress hook ``(steps, total, last score)``; a new run gets a new bar."""

    def __init__(
        self, label: str = "SAC", rate_unit: str = "steps/s", score_name: str = "eval"
    ) -> None:
        self.bar = Progress(
            TextColumn(label),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn(f"{{task.fields[rate]}} {rate_unit}  {score_name} {{task.fields[eval]}}"),
            TimeRemainingColumn(),
            transient=False,
        )
        self.task: TaskID | None = None
        self.last = 0
        self.start = (0.0, 0)

    def __call__(self, steps: int, total: int, last_eval: float | None) -> None:
        now = time.perf_counter()
        if self.task is not None and steps < self.last:  # a new run: a new bar below
            self.task = None
        self.last = steps
        if self.task is None:
            self.bar.start()
            self.task = self.bar.add_task("run", total=total, completed=steps, rate="-", eval="-")
            self.start = (now, steps)
        t0, s0 = self.start
        rate = f"{(steps - s0) / (now - t0):.0f}" if now > t0 and steps > s0 else "-"
        shown = "-" if last_eval is None else f"{last_eval:.1f}"
        self.bar.update(self.task, completed=steps, rate=rate, eval=shown)

    def stop(self) -> None:
        if self.task is not None:
            self.bar.stop()
