"""A rich progress bar for long stages (SAC, IQL): steps, steps/s, the last score, the ETA.

Not on a terminal (a log file, a pipeline's step), rich draws nothing until the end, so hours
of training would leave an empty log: there the bar prints one plain line per evaluation
instead (an evaluation that repeats the last one exactly shows no line), and one every ten
minutes between them (a stack sharing a core with others can take an hour from one evaluation
to the next).
"""

from __future__ import annotations

import time
from datetime import timedelta

import click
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
        self,
        label: str = "SAC",
        rate_unit: str = "steps/s",
        score_name: str = "eval",
        heartbeat_s: float = 600.0,
    ) -> None:
        self.bar = Progress(
            TextColumn(label),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn(f"{{task.fields[rate]}} {rate_unit}  {score_name} {{task.fields[eval]}}"),
            TimeRemainingColumn(),
            transient=False,
        )
        self.label, self.rate_unit, self.score_name = label, rate_unit, score_name
        self.plain = not self.bar.console.is_terminal
        self.task: TaskID | None = None
        self.last = 0
        self.start = (0.0, 0)
        self.printed: float | None = None  # the evaluation the last plain line showed
        self.heartbeat_s = heartbeat_s  # a plain line at least this often while steps advance
        self.printed_at = (time.perf_counter(), 0)  # when the last plain line was, at what step

    def __call__(self, steps: int, total: int, last_eval: float | None) -> None:
        now = time.perf_counter()
        if self.task is not None and steps < self.last:  # a new run: a new bar below
            self.task = None
        self.last = steps
        if self.task is None:
            if not self.plain:
                self.bar.start()
            self.task = self.bar.add_task("run", total=total, completed=steps, rate="-", eval="-")
            self.start, self.printed, self.printed_at = (now, steps), None, (now, steps)
        t0, s0 = self.start
        speed = (steps - s0) / (now - t0) if now > t0 and steps > s0 else None
        rate = "-" if speed is None else f"{speed:.0f}"
        shown = "-" if last_eval is None else f"{last_eval:.1f}"
        self.bar.update(self.task, completed=steps, rate=rate, eval=shown)
        evaluated = last_eval is not None and last_eval != self.printed
        quiet = now - self.printed_at[0] >= self.heartbeat_s and steps > self.printed_at[1]
        if self.plain and (evaluated or quiet):
            self.printed, self.printed_at = last_eval, (now, steps)
            left = "-" if speed is None else str(timedelta(seconds=int((total - steps) / speed)))
            click.echo(
                f"{self.label} {steps}/{total}  {rate} {self.rate_unit}  "
                f"{self.score_name} {shown}  left {left}",
                err=True,
            )

    def stop(self) -> None:
        if self.task is not None and not self.plain:
            self.bar.stop()
