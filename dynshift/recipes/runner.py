"""Running a recipe: cached steps, resumable runs, one process per step.

Each step runs as its own `python -m dynshift.cli` process, so a step that crashes or is killed
cannot take the runner with it, and steps that resume on their own (SAC inside `collect`, IQL
inside `train`) continue where they stopped when the recipe is run again. The run state lives in
``<workdir>/.pipeline/``: per step a record (``ID.json``: its hash, output, timing, the command)
written only when the step succeeded, a log (``ID.log``) and, while it runs, ``ID.running``
holding the runner's pid. A step is done when its record's hash is the step's current hash and
its output exists; otherwise it runs, and a changed step makes every step downstream rerun
because its hash feeds theirs.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click

from dynshift.core.errors import DynshiftError
from dynshift.core.files import atomic_write_text
from dynshift.recipes.recipe import (
    OUTPUTS,
    Recipe,
    Step,
    option_names,
    output_of,
    resolve_refs,
    step_hash,
)

STATE = ".pipeline"


def state_dir(recipe: Recipe) -> Path:
    return recipe.workdir / STATE


def hashes(recipe: Recipe) -> dict[str, str]:
    """Every step's hash, inputs first."""
    out: dict[str, str] = {}
    for step in recipe.steps:
        out[step.id] = step_hash(recipe, step, out)
    return out


def output_exists(recipe: Recipe, step: Step) -> bool:
    output = output_of(recipe, step)
    if OUTPUTS[step.run][1] == "dataset":
        from dynshift.data.minari_io import dataset_exists, datasets_root

        with datasets_root(recipe.minari_root):
            return dataset_exists(output)
    return Path(output).exists()


@dataclass(frozen=True)
class StepState:
    """Where one step stands.

    Attributes:
        step: The step.
        status: done, running, failed, stale (done with other settings) or pending.
        output: What it makes.
        record: Its last record, if any.
    """

    step: Step
    status: str
    output: str
    record: dict[str, Any] | None


def _alive(marker: str) -> bool:
    """Whether the process a ``.running`` file names ("host pid") is alive; a process on
    another host (a Ray node) is taken to be."""
    host, _, pid = marker.partition(" ")
    if host != socket.gethostname():
        return True
    try:
        os.kill(int(pid or 0), 0)
    except (OSError, ValueError):
        return False
    return True


def _die_with_parent() -> None:
    """Linux: the step's process is killed when the process that started it dies, so a lost
    runner or Ray worker never leaves a step writing beside its retry."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def states(recipe: Recipe) -> list[StepState]:
    """Every step's state, in run order."""
    folder, current = state_dir(recipe), hashes(recipe)
    out = []
    for step in recipe.steps:
        path = folder / f"{step.id}.json"
        record = json.loads(path.read_text()) if path.exists() else None
        running = folder / f"{step.id}.running"
        if running.exists() and _alive(running.read_text()):
            status = "running"
        elif record and record["status"] == "failed" and record["hash"] == current[step.id]:
            status = "failed"
        elif record and record["status"] == "done" and output_exists(recipe, step):
            status = "done" if record["hash"] == current[step.id] else "stale"
        else:
            status = "pending"
        out.append(StepState(step, status, output_of(recipe, step), record))
    return out


def argv(recipe: Recipe, step: Step, force: bool) -> list[str]:
    """The step's command line, references and relative paths resolved."""
    options = option_names(step.run)
    line = [sys.executable, "-m", "dynshift.cli", step.run]
    line += [str(_path(recipe, resolve_refs(recipe, a), None)) for a in step.args]
    for key, value in step.options.items():
        option = options[key]
        values = value if isinstance(value, list) else [value]
        for v in values:
            v = resolve_refs(recipe, v)
            if option.is_flag:
                if v:
                    line.append(f"--{key}")
                continue
            line += [f"--{key}", str(_path(recipe, v, option))]
    in_place = step.run == "label" and "output" not in step.options  # labels: never forced
    if force and step.run != "compare" and not in_place:
        line.append("--force")
    return line


def _path(recipe: Recipe, value: Any, option: click.Option | None) -> Any:
    """A relative path option resolved in the workdir (dataset ids are left alone)."""
    is_path = option is not None and isinstance(option.type, click.Path)
    if is_path and not Path(str(value)).is_absolute():
        return recipe.workdir / str(value)
    return value


def run_step(
    recipe: Recipe, step: Step, step_hash_: str, threads: int | None = None
) -> dict[str, Any]:
    """Runs one step as its own process; returns its record (written when it succeeded).

    `threads` caps the step's torch/OpenMP threads: steps side by side that each take every
    core spin-wait against each other (a SAC step measured 100x slower that way).
    """
    folder = state_dir(recipe)
    folder.mkdir(parents=True, exist_ok=True)
    force = output_exists(recipe, step)  # a folder of ours from other settings, or a kill
    line = argv(recipe, step, force)
    running = folder / f"{step.id}.running"
    running.write_text(f"{socket.gethostname()} {os.getpid()}")
    env = {**os.environ, "MINARI_DATASETS_PATH": str(recipe.minari_root.absolute())}
    if threads is not None:
        env["OMP_NUM_THREADS"] = str(threads)
    start = time.time()
    try:
        with (folder / f"{step.id}.log").open("w") as log:
            proc = subprocess.run(
                line,
                stdout=subprocess.PIPE,
                stderr=log,
                env=env,
                text=True,
                preexec_fn=_die_with_parent,
            )
            log.write(proc.stdout)
    finally:
        running.unlink(missing_ok=True)
    if step.run == "compare" and proc.returncode == 0:
        atomic_write_text(Path(output_of(recipe, step)), proc.stdout)
    record = {
        "step": step.id,
        "hash": step_hash_,
        "status": "done" if proc.returncode == 0 else "failed",
        "exit_code": proc.returncode,
        "output": output_of(recipe, step),
        "command": line[2:],
        "started": start,
        "seconds": time.time() - start,
    }
    atomic_write_text(folder / f"{step.id}.json", json.dumps(record, indent=2) + "\n")
    return record


class LocalExecutor:
    """Steps as processes of this machine, `max_parallel` at a time, sharing the cores.

    Each step gets cores / max_parallel threads unless OMP_NUM_THREADS is set already.
    """

    def __init__(self, max_parallel: int) -> None:
        self.pool = ThreadPoolExecutor(max_parallel)
        self.threads = None
        if "OMP_NUM_THREADS" not in os.environ:
            self.threads = max(1, (os.cpu_count() or 1) // max_parallel)

    def submit(self, recipe: Recipe, step: Step, step_hash_: str) -> Future[dict[str, Any]]:
        return self.pool.submit(run_step, recipe, step, step_hash_, self.threads)

    def close(self) -> None:
        self.pool.shutdown()


def run_recipe(
    recipe: Recipe,
    max_parallel: int = 1,
    echo: Any = print,
    executor: str = "local",
    address: str | None = None,
) -> list[StepState]:
    """Runs every step not done, `max_parallel` at a time, each after its inputs.

    Raises:
        DynshiftError: naming the first step that failed and its log (the others that were
            running are let finish; nothing after a failure starts).
    """
    if max_parallel < 1:
        raise DynshiftError(f"--max-parallel must be >= 1, got {max_parallel}")
    if executor == "ray":
        from dynshift.recipes.ray_executor import RayExecutor

        pool: LocalExecutor | RayExecutor = RayExecutor(address)
    else:
        pool = LocalExecutor(max_parallel)
    try:
        return _run(recipe, max_parallel, echo, pool)
    finally:
        pool.close()


def _run(recipe: Recipe, max_parallel: int, echo: Any, pool: Any) -> list[StepState]:
    current, now = hashes(recipe), states(recipe)
    todo = {s.step.id: s.step for s in now if s.status != "done"}
    if any(s.status == "running" for s in now):
        raise DynshiftError(f"another runner is running this recipe ({state_dir(recipe)})")
    finished: set[str] = {s.id for s in recipe.steps if s.id not in todo}
    failed: list[dict[str, Any]] = []  # the records of failed steps
    running: dict[Future[dict[str, Any]], Step] = {}
    while (todo and not failed) or running:
        ready = [s for s in todo.values() if set(s.needs) <= finished and not failed]
        for step in ready[: max_parallel - len(running)]:
            echo(f"run {step.id}: dynshift {step.run}")
            running[pool.submit(recipe, step, current[step.id])] = step
            del todo[step.id]
        if not running:
            break
        done, _ = wait(running, return_when=FIRST_COMPLETED)
        for future in done:
            step = running.pop(future)
            record = future.result()
            if record["status"] == "done":
                finished.add(step.id)
                echo(f"done {step.id} in {record['seconds']:.0f} s: {record['output']}")
            else:
                failed.append(record)
    if failed:
        first = failed[0]
        log = state_dir(recipe) / f"{first['step']}.log"
        code = first["exit_code"]
        why = f"killed by signal {-code}" if code < 0 else _reason(log) or f"exit code {code}"
        raise DynshiftError(f"step {first['step']} failed ({why}); log: {log}")
    return states(recipe)


def _reason(log: Path) -> str:
    """The line of a failed step's log that says why: its `error:` line, else the last line
    that is not a progress bar (a traceback's last line)."""
    lines = [line.strip() for line in log.read_text(errors="replace").splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("error:")]
    plain = [line for line in lines if "━" not in line]
    return (errors or plain or [""])[-1]
