"""Expert behaviour policies trained in units that land: one env's SAC run to its next milestone.

The shipped policies are what the leaderboard, the grid and `collect --policy-file` stand on, so
they must be what the field calls an expert: SB3 SAC with RL Zoo's MuJoCo settings
(`SACConfig`'s defaults: learning_starts 10000, SB3's defaults otherwise) in the stock v5 env
for 1e6 steps, as D4RL trained its experts. That is about 3.5 hours of one core per env here, so
a run advances in units: each trains the resumable `SACRun` (its replay buffer and checkpoints
in the work folder) to the next milestone of the same schedule and lands what a stranger needs
in `results/ENV/`: every evaluation so far with its D4RL score, and the policy at the milestone
as a policy file. The unit that reaches the end writes the shipped pair: the expert and the
medium (D4RL's rule, the first checkpoint whose evaluation reaches a third of the expert's
return). The expert is, by default (``expert_rule = "best"``), the best checkpoint by a fresh
evaluation of the run's best few by their own: SAC on Hopper swings between 30 and 100 on
D4RL's scale from one checkpoint to the next (docs/results/experts), so the final checkpoint
is a draw, and picking the single best 10-episode evaluation picks its luck as well; the fresh
episodes (`confirm_episodes`, seeds no evaluation used, actions sampled as `collect` records
them) measure the candidates without that bias, and the medium's bar is a third of that fresh
return. ``"final"`` takes the last checkpoint, as D4RL did.

Each unit also lands the SB3 checkpoint at its milestone (`resume.zip`: the actor, the critics
and their optimisers, 3 MB, without the 200 MB replay buffer), replaced by the next unit's. A
unit whose work folder is gone (another machine) warm-restarts the run from it
(`SACRun.warm_start`): the buffer refills with random actions for `learning_starts` steps,
then training goes on from the landed weights. What that costs in return is measured in
docs/benchmarks.md (`bench_warm_restart.py`); the run records the step it restarted at. Every
landed `resume.zip` stays in git's history (3 MB a unit), so a run takes few, long units, and
the last one (the run's end, writing the shipped pair) lands none and removes the one before:
nothing is left to resume.

A lost work folder also loses the checkpoints the last unit chooses the pair from, so every
unit lands, beside its milestone's, the actors (0.3 MB each) of the checkpoints that may be
chosen: the run's `confirm_top` best evaluations so far (the expert's candidates) and the
first evaluation to reach each of `MEDIUM_LEVELS` on D4RL's scale (the medium's, whatever the
expert's return turns out to be). The last unit chooses among the checkpoints still kept (the
work folder's and the landed ones), and says so; it lands no more candidates, since the two it
chooses ship as the pair. The medium is then measured on the same fresh
episodes as the expert: the first kept checkpoint past the bar whose fresh return lies in a
quarter to a half of the expert's ships (SAC's 10-episode evaluations swing by half on Hopper).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from dynshift.core.errors import DynshiftError
from dynshift.core.files import atomic_copy, atomic_write_text, sha256_of
from dynshift.core.provenance import machine, source_revision
from dynshift.core.ranges import COUNT, SEED, check_ranges, check_seed
from dynshift.data.minari_io import normalised_score, versions
from dynshift.data.policy_file import read_policy, write_policy
from dynshift.data.rollouts import episode_returns
from dynshift.data.sac import NumpyActor, ProgressHook, RunState, SACConfig, SACRun, sampling
from dynshift.envs.base import BASE_ENVS, get_base_env

MEDIUM_FRACTION = 1 / 3  # D4RL's medium: a third of the expert's return
MEDIUM_BAND = (1 / 4, 1 / 2)  # a medium's fresh return, as a share of the expert's
MEDIUM_LEVELS = tuple(range(10, 65, 5))  # D4RL scores whose first crossing every unit lands
EXPERT_RULES = ("best", "final")
CONFIRM_SEED = 20_000_000  # fresh episodes: the run's own evaluations seed from 10_000_000


@dataclass(frozen=True)
class ExpertUnit:
    """One unit of an expert's SAC run.

    Attributes:
        env: The stock env the expert acts in.
        milestone: The step this unit trains to (a multiple of the run's eval_every).
        seed: The SAC run's seed.
        sac_settings: SAC settings over RL Zoo's (key -> value as text); every unit of one run
            must give the same, or it is another run.
        expert_rule: Which checkpoint the run's last unit ships as the expert: "best" (the
            best of the `confirm_top` best evaluations by `confirm_episodes` fresh episodes)
            or "final" (the last checkpoint).
        confirm_top: Checkpoints, the best by the run's own evaluations, measured afresh.
        confirm_episodes: Fresh episodes per candidate checkpoint, its actions sampled as
            `collect` records them (the deterministic return is recorded beside).
    """

    env: str = field(metadata={"choices": tuple(BASE_ENVS)})
    milestone: int = 250_000
    seed: int = field(default=0, metadata={"range": SEED})
    sac_settings: Mapping[str, str] = field(default_factory=dict)
    expert_rule: str = field(default="best", metadata={"choices": EXPERT_RULES})
    confirm_top: int = field(default=5, metadata={"range": COUNT})
    confirm_episodes: int = field(default=50, metadata={"range": COUNT})

    def __post_init__(self) -> None:
        get_base_env(self.env)
        check_seed(self.seed)
        check_ranges(self, "expert unit", {"confirm_top": COUNT,
                                           "confirm_episodes": COUNT})  # fmt: skip
        if self.expert_rule not in EXPERT_RULES:
            raise DynshiftError(
                f"unknown expert rule {self.expert_rule!r}; valid: {', '.join(EXPERT_RULES)}"
            )

    def sac(self) -> SACConfig:
        """RL Zoo's settings, 1e6 steps and 10 evaluation episodes, then `sac_settings`."""
        return SACConfig(eval_episodes=10).with_overrides(dict(self.sac_settings))


def scored(env: str, evals: list[dict[str, float]]) -> list[dict[str, float]]:
    """Every evaluation with its D4RL-normalised return beside the raw one."""
    base = get_base_env(env)
    returns = np.array([e["return"] for e in evals])
    d4rl = normalised_score(returns, base.d4rl_random, base.d4rl_expert)
    return [{**e, "d4rl_score": float(score)} for e, score in zip(evals, d4rl, strict=True)]


def _record(unit: ExpertUnit, run: SACRun, state: RunState) -> dict[str, Any]:
    return {
        "env": unit.env,
        "shift": "",
        "seed": unit.seed,
        "sac": asdict(unit.sac()),
        "sac_run": run.folder.name,
        "steps": state.steps,
        "warm_from": state.warm_from,
        "evals": scored(unit.env, state.evals),
        "versions": versions(),
        "machine": machine(),
        "dynshift_revision": source_revision(),
    }


def _policy(
    actor: NumpyActor, record: dict[str, Any], quality: str, step: int, path: Path,
    measured: dict[str, Any] | None = None,
) -> str:  # fmt: skip
    """Writes the actor of the run's checkpoint at `step` as a policy file (with `measured`,
    its fresh evaluation, which data it records is normalised by); returns its sha256."""
    checkpoint = next(e for e in record["evals"] if e["step"] == step)
    meta = {k: record[k] for k in ("env", "shift", "seed", "sac", "sac_run")}
    if measured is not None:
        meta["measured"] = measured
    return write_policy(
        path, actor, {**meta, "quality": quality, "checkpoint": checkpoint, "trained_with": record}
    )


Actors = dict[int, Callable[[], NumpyActor]]


def kept_actors(run: SACRun, folder: Path) -> Actors:
    """The checkpoints whose actor still exists, by step: those landed in `folder` (policy
    files) and the run folder's (SB3 checkpoints; after a warm restart, only the later ones)."""
    kept: Actors = {}
    for path in folder.glob("step-*.safetensors"):
        kept[int(path.stem.removeprefix("step-"))] = partial(_landed_actor, path)
    for path in (run.folder / "checkpoints").glob("step_*.zip"):
        step = int(path.stem.removeprefix("step_"))
        kept[step] = partial(run.load_policy, step)
    return kept


def _landed_actor(path: Path) -> NumpyActor:
    return read_policy(str(path)).actor


def worth_keeping(evals: list[dict[str, float]], top: int) -> set[int]:
    """The steps the last unit may choose the pair from (module doc), by the run's evaluations
    (with their D4RL scores) so far."""
    keep = {int(e["step"]) for e in sorted(evals, key=lambda e: -e["return"])[:top]}
    for level in MEDIUM_LEVELS:
        first = next((e for e in evals if e["d4rl_score"] >= level), None)
        if first is not None:
            keep.add(int(first["step"]))
    return keep


RESUME = "resume.zip"


def _warm_restart(run: SACRun, folder: Path) -> int | None:
    """Warm-restarts `run` from what landed in `folder` when its work folder is gone and a
    unit landed before; returns the step, or None (a resume, or a fresh run)."""
    landed = folder / "run.json"
    if run.load_state().steps or not landed.exists() or run.shorter_run() is not None:
        return None  # a resume, a fresh run, or one that goes on from a shorter run's end
    record = json.loads(landed.read_text())
    if record.get("sac_run") != run.folder.name:
        raise DynshiftError(
            f"{landed} records run {record.get('sac_run')}, not {run.folder.name} (other "
            "settings or seed): move it aside to start another run"
        )
    if not (folder / RESUME).exists():
        raise DynshiftError(f"{folder} has no {RESUME} to warm-restart the run from")
    evals = [{k: e[k] for k in ("step", "return", "std")} for e in record["evals"]]
    return run.warm_start(folder / RESUME, evals).steps


def _fresh(unit: ExpertUnit, run: SACRun, actors: Actors, steps: list[int]) -> list[dict[str, Any]]:
    """Each checkpoint's return on the same fresh episodes (seeds no evaluation used), its
    actions sampled as `collect` records them (the data a user records, and the experts
    issue's bar), with the deterministic return beside it (what SAC's evaluations measure;
    on HalfCheetah sampling costs the expert about 7%, docs/collect.md)."""
    env = run.make_env()
    seed = CONFIRM_SEED + unit.seed * 1000
    try:
        measured = []
        for step in steps:
            actor = actors[step]()
            sampled = episode_returns(env, sampling(actor, seed), unit.confirm_episodes, seed)
            deterministic = episode_returns(env, actor, unit.confirm_episodes, seed)
            measured.append({"step": step, "return": float(np.mean(sampled)),
                             "std": float(np.std(sampled)),
                             "deterministic_return": float(np.mean(deterministic))})  # fmt: skip
    finally:
        env.close()
    return scored(unit.env, measured)


def _expert(
    unit: ExpertUnit, run: SACRun, actors: Actors, kept: list[dict[str, Any]]
) -> dict[str, Any]:
    """The shipped expert's checkpoint among the `kept` evaluations by `unit.expert_rule`,
    with the return its medium's bar is a third of (`expert_return`) and, for "best", every
    candidate's fresh evaluation and the chosen one's (`measured`)."""
    if unit.expert_rule == "final":
        return {**kept[-1], "rule": "final", "expert_return": kept[-1]["return"]}
    candidates = sorted(kept, key=lambda e: -e["return"])[: unit.confirm_top]
    fresh = _fresh(unit, run, actors, [int(e["step"]) for e in candidates])
    best = max(fresh, key=lambda m: m["return"])
    return {
        **next(e for e in candidates if e["step"] == best["step"]),
        "rule": f"best of the {len(candidates)} best kept evaluations by "
        f"{unit.confirm_episodes} fresh episodes of sampled actions",
        "expert_return": best["return"],
        "measured": {**best, "episodes": unit.confirm_episodes},
        "confirmed": fresh,
    }


def _medium(
    unit: ExpertUnit, run: SACRun, actors: Actors, kept: list[dict[str, Any]], expert: float
) -> dict[str, Any]:
    """D4RL's medium among the kept checkpoints (the first whose evaluation reaches a third of
    the expert's return), measured on the expert's fresh episodes: the first of the next few
    whose fresh return lies in `MEDIUM_BAND` of the expert's ships, else the first of them.
    None past the bar (a short run): the best kept checkpoint stands in."""
    past = [e for e in kept if e["return"] >= MEDIUM_FRACTION * expert][: unit.confirm_top]
    candidates = past or [max(kept, key=lambda e: e["return"])]
    fresh = _fresh(unit, run, actors, [int(e["step"]) for e in candidates])
    low, high = (share * expert for share in MEDIUM_BAND)
    chosen = next((m for m in fresh if low <= m["return"] <= high), fresh[0])
    return {
        **next(e for e in candidates if e["step"] == chosen["step"]),
        "rule": f"the first kept evaluation >= {MEDIUM_FRACTION:.4g} x the expert's whose "
        f"{unit.confirm_episodes} fresh episodes return {MEDIUM_BAND[0]:.4g}-"
        f"{MEDIUM_BAND[1]:.4g} x the expert's",
        "measured": {**chosen, "episodes": unit.confirm_episodes},
        "tried": fresh,
    }


def _land_kept(run: SACRun, record: dict[str, Any], folder: Path, top: int) -> list[int]:
    """Lands the actors worth keeping (module doc) that only the work folder holds."""
    landed = []
    for step in sorted(worth_keeping(record["evals"], top)):
        path = folder / f"step-{step}.safetensors"
        if not path.exists() and run.checkpoint(step).exists():
            _policy(run.load_policy(step), record, "checkpoint", step, path)
            landed.append(step)
    return landed


def run_expert_unit(
    unit: ExpertUnit,
    workdir: Path,
    results: Path,
    policies: Path | None = None,
    progress: ProgressHook | None = None,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Trains the env's run to `unit.milestone` and lands it (module doc); returns run.json.

    With `policies`, the unit that reaches the run's end also writes ENV-expert and ENV-medium
    there (the shipped pair).
    """
    sac = unit.sac()
    run = SACRun(Path(workdir), unit.env, "", unit.seed, sac)
    folder = Path(results) / unit.env
    warm = _warm_restart(run, folder)
    if warm is not None and log is not None:
        log(f"{run.folder} is gone: warm restart from the landed step {warm}")
    state = run.train(progress, until=unit.milestone)
    record = _record(unit, run, state)
    folder.mkdir(parents=True, exist_ok=True)
    policy = folder / f"step-{state.steps}.safetensors"
    landed: dict[str, Any] = {"step": state.steps, "policy": policy.name}
    landed["sha256"] = _policy(run.load_policy(state.steps), record, "checkpoint", state.steps,
                               policy)  # fmt: skip
    pair = Path(policies) if state.steps == sac.total_steps and policies is not None else None
    if pair is not None:  # the pair ships from the work folder's candidates: nothing to resume
        landed["kept"], landed["resume"] = [], None
        (folder / RESUME).unlink(missing_ok=True)
    else:
        landed["kept"] = _land_kept(run, record, folder, unit.confirm_top)
        atomic_copy(run.checkpoint(state.steps), folder / RESUME)
        landed["resume"], landed["resume_sha256"] = RESUME, sha256_of(folder / RESUME)
    if pair is not None:
        actors = kept_actors(run, folder)
        kept = [e for e in record["evals"] if e["step"] in actors]
        expert = _expert(unit, run, actors, kept)
        medium = _medium(unit, run, actors, kept, expert["expert_return"])
        record["expert_checkpoint"], record["medium_checkpoint"] = expert, medium
        for quality, chosen in (("expert", expert), ("medium", medium)):
            step = int(chosen["step"])
            path = pair / f"{unit.env}-{quality}.safetensors"
            _policy(actors[step](), record, quality, step, path, chosen.get("measured"))
    atomic_write_text(
        folder / "run.json", json.dumps({**record, "landed": landed}, indent=2) + "\n"
    )
    return record
