"""Running IQL runs: one or many in one process (stacked), resumable from checkpoints.

`train_runs` trains K runs over the same target and source together (`StackedIQL`): every run
keeps its own networks, optimiser state, sampler stream, scorer and evaluation, and writes the
same run folder a solo run writes (`dynshift.offline.train`). A run is built in a hidden
``.<name>.partial`` folder beside its final one; at every evaluation each run commits
``checkpoint.pt`` there atomically (its slice of the stack, its sampler's generator state and
its metrics so far). The same command again resumes from it and ends with the results of an
uninterrupted run; when training ends the folder is renamed into place.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch

from dynshift.core.errors import DynshiftError
from dynshift.core.files import (
    atomic_file,
    check_replaceable,
    check_writable_dir,
    swap_dir,
    write_marker,
)
from dynshift.core.threads import GOVERNOR
from dynshift.data.minari_io import normalised_score
from dynshift.offline.methods import METHODS
from dynshift.offline.stacked import StackedIQL, check_stackable, load_members, member_state
from dynshift.offline.train import (
    Prepared,
    ProgressHook,
    RunData,
    TrainConfig,
    content_hashes,
    prepare,
    read_data,
    run_record,
    write_metrics,
    write_outputs,
)

CHECKPOINT = "checkpoint.pt"


@dataclass
class Member:
    """One run of a stack: its config, folders, prepared method and metrics so far."""

    config: TrainConfig
    out: Path
    work: Path
    prepared: Prepared | None = None
    rows: list[dict[str, float]] | None = None
    data: dict[str, str | None] | None = None  # content hashes of the data it trains on
    # the stacks it trained in, as its checkpoint has them (`stack_history`)
    history: list[dict[str, Any]] = field(default_factory=list)


def partial_folder(out: Path) -> Path:
    """Where a run is built and checkpointed until it is renamed to `out`."""
    return out.parent / f".{out.name}.partial"


@dataclass(frozen=True)
class Progress:
    """A run still training, as its last checkpoint has it."""

    out: Path  # the run folder it becomes
    step: int
    steps: int
    last_score: float | None  # its last evaluation's normalised score

    def __str__(self) -> str:
        last = "" if self.last_score is None else f", last evaluation {self.last_score:.1f}"
        return f"{self.out.name} at step {self.step}/{self.steps}{last}"


def in_progress(folder: Path) -> list[Progress]:
    """The runs training (or killed while training) in `folder`, read from their checkpoints.

    What `compare` reports beside its table, so a run that has not finished is never left out
    of a table in silence.
    """
    found = []
    for work in sorted(Path(folder).glob(f".*.partial/{CHECKPOINT}")):
        state = torch.load(work, map_location="cpu", weights_only=True)
        rows = state["rows"]
        out = work.parent.with_name(work.parent.name[1 : -len(".partial")])
        steps = json.loads(state["config"])["iql"]["steps"]
        last = rows[-1]["normalised_score"] if rows else None
        found.append(Progress(out, state["step"], steps, last))
    return found


def _config_text(config: TrainConfig) -> str:
    record = asdict(config)
    if not record["scorer_settings"]:  # as before the field existed: old checkpoints resume
        del record["scorer_settings"]
    return json.dumps(record, sort_keys=True, default=str)


def check_stack(configs: list[TrainConfig], outs: list[Path]) -> None:
    """What makes a set of runs one stack: same data, same IQL settings but the seed."""
    if len(configs) != len(outs) or not configs:
        raise DynshiftError("give one output folder per run")
    keys = [(c.method, c.scorer, c.iql.seed) for c in configs]
    if len(set(keys)) != len(keys):
        raise DynshiftError(f"the same method, scorer and seed twice in one stack: {keys}")
    if len({Path(o).resolve() for o in outs}) != len(outs):
        raise DynshiftError("two runs of the stack write the same folder")
    first = configs[0]
    for c in configs[1:]:
        if c.target != first.target:
            raise DynshiftError(f"stacked runs need one target; got {first.target} and {c.target}")
        sources = {x.source for x in (first, c) if METHODS.get(x.method).needs_source}
        if len(sources) > 1:
            raise DynshiftError(
                f"stacked runs need one source; methods {first.method} and {c.method} use "
                f"{' and '.join(sorted(map(str, sources)))}"
            )
        if (c.eval_every, c.eval_episodes) != (first.eval_every, first.eval_episodes):
            raise DynshiftError("stacked runs need the same --eval-every and --eval-episodes")
    check_stackable([c.iql for c in configs])


def _open(member: Member, force: bool) -> dict[str, Any] | None:
    """The member's checkpoint to resume from, or None to start afresh (checks first)."""
    check_replaceable(member.out, force)
    check_writable_dir(member.out)
    path = member.work / CHECKPOINT
    if not path.exists():
        shutil.rmtree(member.work, ignore_errors=True)  # killed before its first checkpoint
        return None
    state = torch.load(path, map_location="cpu", weights_only=True)
    if state["config"] != _config_text(member.config):
        if force:
            shutil.rmtree(member.work)
            return None
        raise DynshiftError(
            f"{member.work} holds a checkpoint of another config; rerun that config to "
            "resume it, or pass --force to start this one afresh"
        )
    return state


def _uses_source(member: Member) -> bool:
    return METHODS.get(member.config.method).needs_source


def _same_data(member: Member, state: dict[str, Any] | None, force: bool) -> dict[str, Any] | None:
    """The checkpoint, if it trained on the data the datasets hold now (checkpoints written
    before the hashes were recorded resume as before); --force starts a changed one afresh."""
    hashes = member.data
    assert hashes is not None
    if state is None or state.get("data", hashes) == hashes:
        return state
    if force:
        shutil.rmtree(member.work)
        return None
    ids = {"target": member.config.target, "source": member.config.source}
    changed = [f"{role} {ids[role]}" for role in hashes if state["data"].get(role) != hashes[role]]
    raise DynshiftError(
        f"{member.work} holds a checkpoint trained on other data than {' and '.join(changed)} "
        f"now {'hold' if len(changed) > 1 else 'holds'} (written again since); pass --force "
        "to start afresh"
    )


def _checkpoint(
    member: Member, model: StackedIQL, k: int, step: int, history: list[dict[str, Any]]
) -> None:
    assert member.prepared is not None and member.rows is not None
    rows = member.rows
    state = {
        "config": _config_text(member.config),
        "step": step,
        "model": member_state(model, k),
        "sampler": member.prepared.sampler.gen.get_state(),
        "rows": rows,
        "data": member.data,
        "history": history,
    }
    atomic_file(member.work / CHECKPOINT, lambda path: torch.save(state, path))
    # the curve so far, readable while the run trains (the final one replaces it)
    atomic_file(member.work / "metrics.csv", lambda path: write_metrics(path, rows))


def evaluate_stack(
    model: StackedIQL, envs: list[list[gymnasium.Env]], prepared: list[Prepared], seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Returns and lengths (K, episodes) of every member's deterministic policy, all episodes
    stepped together.

    Member k's episode e starts from ``reset(seed=seed + e)``, as a solo evaluation; each step
    is one batched forward of every member's policy over all running episodes.
    """
    k_runs, episodes = len(envs), len(envs[0])
    obs_dim = prepared[0].norm.mean.shape[0]
    mean = torch.stack([torch.as_tensor(p.norm.mean, dtype=torch.float32) for p in prepared])
    std = torch.stack([torch.as_tensor(p.norm.std, dtype=torch.float32) for p in prepared])
    obs = np.zeros((k_runs, episodes, obs_dim))
    for k, e in np.ndindex(k_runs, episodes):
        obs[k, e] = envs[k][e].reset(seed=seed + e)[0]
    returns = np.zeros((k_runs, episodes))
    lengths = np.zeros((k_runs, episodes), dtype=int)
    running = np.ones((k_runs, episodes), dtype=bool)
    while running.any():
        s = (torch.as_tensor(obs, dtype=torch.float32) - mean[:, None]) / std[:, None]
        actions = model.act(s).numpy()
        for k, e in zip(*np.nonzero(running), strict=True):
            o, r, terminated, truncated, _ = envs[k][e].step(actions[k, e])
            obs[k, e], returns[k, e] = o, returns[k, e] + float(r)
            lengths[k, e] += 1
            running[k, e] = not (terminated or truncated)
    return returns, lengths


def _train_stack(
    members: list[Member],
    data: RunData,
    model: StackedIQL,
    start: int,
    progress: ProgressHook | None,
    stop: int | None = None,
) -> None:
    """The steps from `start` to `stop` (default: the end): stacked updates, evaluations and
    checkpoints."""
    config = members[0].config
    prepared = [m.prepared for m in members]
    assert all(p is not None for p in prepared)
    ready: list[Prepared] = [p for p in prepared if p is not None]
    envs = [[gymnasium.make(data.eval_spec) for _ in range(config.eval_episodes)] for _ in members]
    keys = ("s", "a", "r", "s_next", "done", "weight")
    names = [m.out.name for m in members]
    GOVERNOR.start()
    for step in range(start + 1, (stop or config.iql.steps) + 1):
        GOVERNOR.tick()
        batches = [p.sampler.sample() for p in ready]
        if len({len(b["s"]) for b in batches}) > 1:
            raise DynshiftError(
                f"stacked methods draw batches of different sizes {[len(b['s']) for b in batches]}"
                " (igdf with this xi); run them separately"
            )
        losses = model.update({key: torch.stack([b[key] for b in batches]) for key in keys})
        _check_finite(members, losses, step)
        if step % config.eval_every == 0 or step == config.iql.steps:
            returns, lengths = evaluate_stack(model, envs, ready, 10_000 + step)
            for k, member in enumerate(members):
                score = normalised_score(returns[k], data.ref_min, data.ref_max)
                assert member.rows is not None
                member.rows.append(
                    {
                        "step": step,
                        "normalised_score": float(score.mean()),
                        "normalised_std": float(score.std()),
                        "return": float(returns[k].mean()),
                        "return_std": float(returns[k].std()),
                        "length_mean": float(lengths[k].mean()),
                        "length_min": int(lengths[k].min()),
                        **losses[k],
                    }
                )
                _checkpoint(member, model, k, step, stack_history(member, names, start, step))
        if progress and (step % 100 == 0 or step == config.iql.steps):
            last = [m.rows[-1]["normalised_score"] for m in members if m.rows]
            progress(step, config.iql.steps, float(np.mean(last)) if last else None)
    for m in members:  # what their records say (a catch-up's are read back from checkpoints)
        m.history = stack_history(m, names, start, stop or config.iql.steps)


def _check_finite(members: list[Member], losses: list[dict[str, float]], step: int) -> None:
    """Stops the stack at the first non-finite loss, before it reaches a checkpoint: every
    run's last checkpoint stays the last good one."""
    for member, row in zip(members, losses, strict=True):
        bad = [name for name, value in row.items() if not math.isfinite(value)]
        if bad:
            last = member.rows[-1]["step"] if member.rows else None
            kept = f"its checkpoint of step {last} is kept" if last else "no checkpoint yet"
            raise DynshiftError(
                f"run {member.out}: {', '.join(bad)} turned non-finite at step {step} "
                f"({kept} in {member.work}); lower lr or scale the rewards"
            )


def check_until(until: int | None, config: TrainConfig) -> None:
    """A stop before the end must fall on an evaluation, where every run checkpoints."""
    steps, every = config.iql.steps, config.eval_every
    if until is not None and not (0 < until <= steps and (until % every == 0 or until == steps)):
        raise DynshiftError(
            f"the stop step must be a multiple of --eval-every ({every}) in 1..{steps}, got {until}"
        )


def train_runs(
    configs: list[TrainConfig],
    outs: list[Path],
    force: bool = False,
    progress: ProgressHook | None = None,
    until: int | None = None,
) -> list[dict[str, Any]]:
    """Trains every run of `configs` as one stack and writes run folder `outs[k]` for each.

    Every check that can fail runs before any training and leaves existing folders as they
    are; a run with a checkpoint of the same config resumes from it.

    `until` stops every run at that step (an evaluation step) of its `iql.steps` schedule:
    the runs stay checkpointed in their partial folders, to be continued by the same call
    with a later `until`, and the records returned are of the runs so far (``stopped_at``).
    This is how a long schedule is trained in pieces that each finish: the learning rate
    follows the whole schedule, so the pieces add up to one uninterrupted run.
    """
    check_stack(configs, outs)
    check_until(until, configs[0])
    members = [
        Member(c, Path(o), partial_folder(Path(o))) for c, o in zip(configs, outs, strict=True)
    ]
    states = [_open(m, force) for m in members]
    users = [c for c in configs if METHODS.get(c.method).needs_source]
    data = read_data(users[0] if users else configs[0], with_source=bool(users))
    hashes = content_hashes(data)
    for m in members:  # what each run reads: a target-only run's record names no source
        m.data = {**hashes, "source": hashes["source"] if _uses_source(m) else None}
    states = [_same_data(m, s, force) for m, s in zip(members, states, strict=True)]
    for m in members:
        m.work.mkdir(parents=True, exist_ok=True)
        m.prepared = prepare(m.config, data, m.work)
    states = _catch_up(members, states, data, force, progress)
    model = _stack(members, data)
    start = _resume(model, members, states)
    stop = configs[0].iql.steps if until is None else until
    if start > stop:
        raise DynshiftError(
            f"{members[0].work} holds a checkpoint at step {start}, past the stop step {stop}"
        )
    began = time.perf_counter()
    _train_stack(members, data, model, start, progress, stop=stop)
    seconds = time.perf_counter() - began
    if stop < configs[0].iql.steps:
        return [_so_far(m, len(members), data, seconds, (start, stop), hashes) for m in members]
    return [_finish(m, k, model, data, seconds, start, hashes) for k, m in enumerate(members)]


def _so_far(
    member: Member,
    runs: int,
    data: RunData,
    seconds: float,
    span: tuple[int, int],
    hashes: dict[str, str | None],
) -> dict[str, Any]:
    """The record of a run stopped at `stop` (its checkpoint and metrics.csv stay in its
    partial folder)."""
    assert member.prepared is not None and member.rows is not None
    start, stop = span
    record = run_record(
        member.config, data, member.prepared, member.rows, seconds, stop - start, hashes
    )
    record["stack"] = {"runs": runs, "resumed_from_step": start, "history": member.history}
    record["stopped_at"] = stop
    return record


def _step(state: dict[str, Any] | None) -> int:
    return state["step"] if state else 0


def _resume(model: StackedIQL, members: list[Member], states: list[dict[str, Any] | None]) -> int:
    """Loads every member's checkpoint (all at one step) into `model`; that step, 0 afresh."""
    for m in members:
        m.rows, m.history = [], []
    if not all(states):
        return 0
    load_members(model, [s["model"] for s in states if s])
    for m, s in zip(members, states, strict=True):
        assert m.prepared is not None and s is not None
        m.prepared.sampler.gen.set_state(s["sampler"])
        m.rows = list(s["rows"])
        # a checkpoint written before histories were kept: its stacks are not known
        m.history = list(s.get("history") or [{"from": 0, "to": s["step"], "stack": None}])
    return _step(states[0])


def stack_history(member: Member, names: list[str], start: int, step: int) -> list[dict[str, Any]]:
    """The stacks the run trained in up to `step`: what its checkpoint had, then this call's
    stack (`names`, its runs) from `start`; a run continued in the same stack stays one entry.

    A stack's runs share their schedule but not their float rounding, so where a run trained
    alone or beside others is part of what its curve is (docs/offline.md, "Training in
    pieces").
    """
    earlier = member.history
    if step == start:  # nothing trained (the runs already stood at the stop)
        return earlier
    if earlier and earlier[-1]["stack"] == names and earlier[-1]["to"] == start:
        return [*earlier[:-1], {**earlier[-1], "to": step}]
    return [*earlier, {"from": start, "to": step, "stack": names}]


def _catch_up(
    members: list[Member],
    states: list[dict[str, Any] | None],
    data: RunData,
    force: bool,
    progress: ProgressHook | None,
) -> list[dict[str, Any] | None]:
    """Trains the members that stand behind the others, as a stack of their own, to the step
    of the next ones, until all stand at one step; returns their checkpoints then.

    So a stack can take a run it lacked (a method added, one run's folder removed to redo it)
    and still resume the others. The leaders' step is an evaluation step of every member (one
    --eval-every), so each catch-up ends on a checkpoint, read back as a resume would.
    """
    while len(steps := sorted({_step(s) for s in states})) > 1:
        behind = [k for k, s in enumerate(states) if _step(s) == steps[0]]
        group = [members[k] for k in behind]
        model = _stack(group, data)
        start = _resume(model, group, [states[k] for k in behind])
        _train_stack(group, data, model, start, progress, stop=steps[1])
        for k in behind:
            states[k] = _open(members[k], force)
    return states


def _stack(members: list[Member], data: RunData) -> StackedIQL:
    cloning = [METHODS.get(m.config.method).cloning for m in members]
    return StackedIQL([m.config.iql for m in members], *_dims(data), cloning=cloning)


def _dims(data: RunData) -> tuple[int, int]:
    return data.target.observations.shape[1], data.target.actions.shape[1]


def _finish(
    member: Member,
    k: int,
    model: StackedIQL,
    data: RunData,
    seconds: float,
    start: int,
    hashes: dict[str, str | None],
) -> dict[str, Any]:
    """Writes the member's outputs and record, then renames its folder into place."""
    assert member.prepared is not None and member.rows is not None
    actor = model.member_actor(k, *_dims(data))
    write_outputs(member.work, member.rows, actor, member.prepared.norm)
    steps_done = member.config.iql.steps - start
    record = run_record(
        member.config, data, member.prepared, member.rows, seconds, steps_done, hashes
    )
    record["stack"] = {"runs": model.k, "resumed_from_step": start, "history": member.history}
    (member.work / "run.json").write_text(json.dumps(record, indent=2, default=str) + "\n")
    (member.work / CHECKPOINT).unlink()
    write_marker(member.work, "iql-run")
    trash = member.work.parent / f".{member.out.name}.replaced"
    shutil.rmtree(trash, ignore_errors=True)
    swap_dir(member.work, member.out, trash)
    shutil.rmtree(trash, ignore_errors=True)
    return record


def train(
    config: TrainConfig, out: Path, force: bool = False, progress: ProgressHook | None = None
) -> dict[str, Any]:
    """One run: a stack of one (see `train_runs`)."""
    return train_runs([config], [out], force, progress)[0]
