"""The reproduction grid in units: one seed's data and every method of it, trained to a budget.

A unit is a piece of the grid that finishes on its own and lands: one seed draws its data
from the shipped medium policy (the target at 100% and its first 10%, and a labelled source
recorded by the same policy in the shifted env, behaviour-matched), trains every method of
`RUNS` as one stack on the 10% target and the source, then `target-only` on 100% of the target,
all to the unit's budget. It has two parts, each landing on its own as it finishes: ``stack``
(the runs on the 10% target and the source) and ``full`` (the 100% target), so where one
sitting cannot hold a whole unit, its parts run in two. A part lands its small outputs (each
run's run.json, metrics.csv and curve, one rename per run) under ``RESULTS/s<seed>/b<budget>/``
and then its record (the data's ids and content hashes, times, machine) in ``unit.json``;
a unit is complete, and reported, once both parts are recorded there. Checkpoints and
datasets stay in the work folder.

Every run follows one learning-rate schedule of `UnitConfig.horizon` steps and a unit stops
at its budget on it, so where the work folder survives, the unit of the next budget continues
the same runs from their checkpoints (on the same data: the runner checks the hashes) and adds
up to one uninterrupted run; where it did not, that unit starts from step 0. A part killed
midway lands nothing, and the same call resumes it from its last evaluation. Where one
part's stack would outlast a sitting, its runs can train in several processes
(`UnitConfig.runs`), each resuming from its own checkpoints, and land together.

What stays machine-dependent: the rollouts' floating point (the policy's matmuls, MuJoCo), so
a seed drawn on another machine may give other data; `unit.json` names the hashes it drew.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from minari.storage import get_dataset_path

from dynshift.core.errors import DynshiftError
from dynshift.core.files import check_writable_dir, exclusive_lock
from dynshift.core.overrides import with_settings
from dynshift.core.provenance import machine
from dynshift.core.ranges import SEED, check_seed
from dynshift.data.collect import CollectConfig, collect
from dynshift.data.minari_io import dataset_exists, load, provenance, versions
from dynshift.data.policy_file import read_policy
from dynshift.data.subsets import subset_dataset
from dynshift.envs.build import make_env
from dynshift.envs.spec import ShiftSpec
from dynshift.offline.compare import evaluations
from dynshift.offline.iql import IQLConfig
from dynshift.offline.methods import METHODS
from dynshift.offline.runner import partial_folder, train_runs
from dynshift.offline.train import TrainConfig, trained_scorer, write_curve
from dynshift.scoring.registry import SCORERS

NAMESPACE = "dynshift-grid"
FULL_RUN = "target-only-100pct"
FULL_BC = "bc-100pct"  # behaviour cloning on the same 100%: the floor of the full part
# A unit's parts in the order `all` runs them: part -> (trains on 100% of the target, its data).
PARTS: dict[str, tuple[bool, tuple[str, ...]]] = {
    "stack": (False, ("target_full", "target", "source")),
    "full": (True, ("target_full",)),
}
# Parts a unit is complete without: ``scorers`` trains igdf with `UnitConfig.candidates` on the
# stack's data, the scorers that might replace the default, judged by the same IQL.
EXTRA_PARTS: dict[str, tuple[bool, tuple[str, ...]]] = {"scorers": (False, ("target", "source"))}
ALL_PARTS = {**PARTS, **EXTRA_PARTS}
CANDIDATES = ("model-shared-gap", "model-domain-gap")  # predicted gaps: they keep the falls
# A candidate's settings, pinned so every seed's run trains the same scorer: seed 0's fitted
# model-shared-gap with 2.5e4 updates, its default then (1.5e4 since: within 2x igdf's fit).
CANDIDATE_SETTINGS: dict[str, dict[str, str]] = {"model-shared-gap": {"updates": "25000"}}
# The leaderboard's default when the grid began, pinned so every seed trains the same runs (the
# default has moved on since: docs/leaderboard.md).
GRID_SCORER = "model-domain"
# (method, scorer) of every run on the 10% target and the source; None: the method's own.
RUNS: tuple[tuple[str, str | None], ...] = (
    ("target-only", None),
    ("bc", None),
    ("mix", None),
    ("balanced", None),
    ("dara", None),
    ("igdf", "igdf"),  # the paper's scorer
    ("igdf", GRID_SCORER),  # the scorer the leaderboard chose then
    ("oracle", None),
)
Log = Callable[[str], None]


def run_name(method: str, scorer: str | None) -> str:
    """A run's folder name: the method, and the scorer where it is not the method's name
    (``igdf`` is the paper's method with the paper's scorer)."""
    return method if scorer in (None, method) else f"{method}-{scorer}"


RUN_NAMES = tuple(run_name(m, s) for m, s in RUNS)


@dataclass(frozen=True)
class UnitConfig:
    """One unit of the grid.

    Attributes:
        seed: The grid seed: the data draw (rollouts), the scorers' and IQL's seeds.
        budget: The step every run trains to in this unit.
        horizon: The length of every run's schedule (the grid's largest budget): budgets
            below it stop on the schedule, so the next unit can continue them.
        env: The base env; its stock v5 dynamics are the target.
        shift: The source's shift spec (the paper's Hopper body-mass shift by default).
        policy_file: The policy file (or shipped name) that records target and source.
        size: Transitions of the source and of the 100% target.
        target_fraction: The small target's share of the 100% target (its first rows).
        eval_every: Steps between evaluations (every one is a checkpoint).
        eval_episodes: Episodes per evaluation.
        iql_settings: IQL settings key -> value as text (batch, hidden, ...), for every run.
        scorer_settings: Settings of every scorer a run trains (e.g. updates), as text.
        log_every: Seconds between the progress lines a unit prints while it trains.
        part: Which part to run and land: ``stack`` (every method on the 10% target and the
            source), ``full`` (target-only on 100% of the target), ``all`` (both in turn) or
            ``scorers`` (igdf with each of `candidates` on the stack's data; not in ``all``).
        candidates: The scorers the ``scorers`` part trains igdf with (registered scorers of
            igdf's kind).
        runs: Only these runs of the part (default: every one). They train to the budget and
            stay checkpointed in the work folder, and nothing lands: the part lands when a
            call without `runs` finds each of its runs there. So one part's runs can train
            in two processes, one per core, where a single stack would outlast a sitting.
    """

    seed: int = field(metadata={"range": SEED})
    budget: int = 150_000
    horizon: int = 300_000
    env: str = "hopper"
    shift: str = "mass:foot=0.5x"
    policy_file: str = "hopper-medium"
    size: int = 1_000_000
    target_fraction: float = 0.1
    eval_every: int = 10_000
    eval_episodes: int = 10
    iql_settings: Mapping[str, str] = field(default_factory=dict)
    scorer_settings: Mapping[str, str] = field(default_factory=dict)
    log_every: float = 600.0
    part: str = field(default="all", metadata={"choices": ("all", *ALL_PARTS)})
    candidates: tuple[str, ...] = CANDIDATES
    runs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        check_seed(self.seed)
        object.__setattr__(self, "candidates", tuple(self.candidates))
        object.__setattr__(self, "runs", tuple(self.runs))
        for name in self.candidates:
            if SCORERS.get(name).estimates != METHODS.get("igdf").scores:
                raise DynshiftError(
                    f"--candidate {name} is a {SCORERS.get(name).estimates} scorer; igdf needs "
                    f"a {METHODS.get('igdf').scores} one"
                )
        if not ShiftSpec.parse(self.shift).ops:
            raise DynshiftError(
                f"--shift {self.shift!r} changes nothing; the source needs a shift, e.g. "
                "mass:foot=0.5x (the paper's)"
            )
        if not 0 < self.budget <= self.horizon:
            raise DynshiftError(
                f"--budget must be in 1..{self.horizon} (the horizon), got {self.budget}"
            )
        if self.budget % self.eval_every and self.budget != self.horizon:
            raise DynshiftError(
                f"--budget must be a multiple of --eval-every ({self.eval_every}) or the "
                f"horizon, got {self.budget}"
            )
        if not 0 < self.target_fraction < 1:
            raise DynshiftError(f"--target-fraction must be in (0, 1), got {self.target_fraction}")
        if not (math.isfinite(self.log_every) and self.log_every >= 0):
            raise DynshiftError(f"--log-every must be a finite number >= 0, got {self.log_every}")
        if self.runs:
            self._check_runs()

    def _check_runs(self) -> None:
        """--run names runs of one part, stopped short of the horizon (where they stay
        checkpointed for the landing call)."""
        if self.part == "all":
            raise DynshiftError("--run needs one --part (stack, full or scorers)")
        names = self.run_names(self.part)
        unknown = [name for name in self.runs if name not in names]
        if unknown:
            raise DynshiftError(
                f"--run {unknown[0]!r} is not a run of the {self.part} part; valid: "
                + ", ".join(names)
            )
        if self.budget == self.horizon:
            raise DynshiftError(
                "--run needs a --budget below the horizon: runs that finish their schedule "
                "leave no checkpoint for the landing call"
            )

    def scored_runs(self, part: str) -> tuple[tuple[str, str | None], ...]:
        """(method, scorer) of each run of a part on the small target and the source."""
        return RUNS if part == "stack" else tuple(("igdf", s) for s in self.candidates)

    def run_names(self, part: str) -> tuple[str, ...]:
        """The names of the part's runs, in the order its stack trains them."""
        if ALL_PARTS[part][0]:
            return (FULL_RUN, FULL_BC)
        return tuple(run_name(m, s) for m, s in self.scored_runs(part))

    @property
    def parts(self) -> tuple[str, ...]:
        return tuple(PARTS) if self.part == "all" else (self.part,)

    @property
    def small_target_size(self) -> int:
        return max(2, round(self.size * self.target_fraction))

    def ids(self) -> dict[str, str]:
        """The unit's datasets: the 100% target, its first rows, the labelled source."""
        s, n = self.seed, self.size
        shift = "".join(c if c.isalnum() else "-" for c in self.shift.replace(".", ""))
        return {
            "target_full": f"{NAMESPACE}/{self.env}-target/n{n}-s{s}-v0",
            "target": f"{NAMESPACE}/{self.env}-target/n{self.small_target_size}-of-{n}-s{s}-v0",
            "source": f"{NAMESPACE}/{self.env}-{shift}/n{n}-s{s}-v0",
        }


def landed_folder(results: Path, cfg: UnitConfig) -> Path:
    return Path(results) / f"s{cfg.seed}" / f"b{cfg.budget}"


def landed_parts(folder: Path) -> list[str]:
    """The parts recorded in a unit folder's unit.json (none where there is no such file)."""
    record = Path(folder) / "unit.json"
    return list(json.loads(record.read_text())["parts"]) if record.exists() else []


def _by_seed(folders: list[Path]) -> list[Path]:
    return sorted(folders, key=lambda p: int(p.parent.name[1:]))


def landed_units(results: Path, budget: int) -> list[Path]:
    """The complete units (both parts landed) under `results` at `budget`, by seed."""
    found = [p.parent for p in Path(results).glob(f"s*/b{budget}/unit.json")]
    return _by_seed([f for f in found if set(PARTS) <= set(landed_parts(f))])


def partial_units(results: Path) -> list[Path]:
    """Unit folders under `results` with one part landed: not reported until the other is."""
    found = [p.parent for p in Path(results).glob("s*/b*/unit.json")]
    return _by_seed([f for f in found if not set(PARTS) <= set(landed_parts(f))])


def candidate_runs(folder: Path) -> list[str]:
    """The run names of a unit folder's landed ``scorers`` part (none where it has not)."""
    record = Path(folder) / "unit.json"
    parts = json.loads(record.read_text())["parts"] if record.exists() else {}
    return [run_name("igdf", s) for s in parts.get("scorers", {}).get("candidates", [])]


def budgets(results: Path) -> list[int]:
    """Every budget some complete unit under `results` has landed at, smallest first."""
    found = {int(p.parent.name[1:]) for p in Path(results).glob("s*/b*/unit.json")}
    return [b for b in sorted(found) if landed_units(results, b)]


def draw_data(cfg: UnitConfig, keys: tuple[str, ...], log: Log) -> dict[str, dict[str, str]]:
    """Records what is missing of the unit's datasets `keys`; returns each one's id and hash.

    Two processes of one unit (its runs apart) record each dataset once: the second waits
    for the first's lock, then finds it.
    """
    ids = cfg.ids()
    with exclusive_lock(get_dataset_path() / NAMESPACE / ".recording.lock"):
        _record_missing(cfg, ids, keys, log)
    records = {key: provenance(load(ids[key])) for key in keys}
    # the ids name seed, size and shift but not the policy: rows another policy recorded
    # under the same id (an older grid's, in the same MINARI_DATASETS_PATH) are refused
    wanted = read_policy(cfg.policy_file).sha256
    for key, record_of in records.items():
        recorded = record_of.get("policy", {}).get("policy_sha256")
        if recorded != wanted:
            raise DynshiftError(
                f"dataset {ids[key]!r} was recorded by policy {str(recorded)[:12]}, not by "
                f"{cfg.policy_file!r} ({wanted[:12]}): remove it or set another "
                "MINARI_DATASETS_PATH"
            )
    return {
        key: {"id": ids[key], "content_sha256": record_of["content_sha256"]}
        for key, record_of in records.items()
    }


def _record_missing(cfg: UnitConfig, ids: dict[str, str], keys: tuple[str, ...], log: Log) -> None:
    """Rollout seeds: the target the unit's seed, the source seed + 100 (no repeated
    episodes)."""

    def record(key: str, shift: str, seed: int, label: bool) -> None:
        if dataset_exists(ids[key]):
            return
        log(f"recording {ids[key]}")
        config = CollectConfig(
            env=cfg.env,
            quality="medium",
            shift=shift,
            size=cfg.size,
            seed=seed,
            policy_file=cfg.policy_file,
            label_target=cfg.env if label else "",
        )
        collect(config, ids[key], Path("workdir"))  # a policy file needs no SAC run

    record("target_full", "", cfg.seed, label=False)
    if "target" in keys and not dataset_exists(ids["target"]):
        subset_dataset(ids["target_full"], ids["target"], transitions=cfg.small_target_size)
    if "source" in keys:
        record("source", cfg.shift, cfg.seed + 100, label=True)


def configs(cfg: UnitConfig, part: str) -> tuple[list[TrainConfig], list[str]]:
    """The part's runs (`ALL_PARTS`), with their names."""
    ids = cfg.ids()
    iql = with_settings(
        IQLConfig(steps=cfg.horizon, seed=cfg.seed),
        cfg.iql_settings,
        "IQL",
        fixed=("steps", "seed"),
    )
    common: dict[str, Any] = {
        "eval_every": cfg.eval_every,
        "eval_episodes": cfg.eval_episodes,
        "iql": iql,
    }
    if ALL_PARTS[part][0]:
        whole = [
            TrainConfig(target=ids["target_full"], method=method, **common)
            for method in ("target-only", "bc")
        ]
        return whole, list(cfg.run_names(part))
    out = []
    for method, scorer in cfg.scored_runs(part):
        learns = trained_scorer(method, scorer, None) is not None
        pinned = CANDIDATE_SETTINGS.get(scorer or "", {}) if part == "scorers" else {}
        out.append(
            TrainConfig(
                target=ids["target"], method=method, scorer=scorer, source=ids["source"],
                scorer_settings={**pinned, **cfg.scorer_settings} if learns else {}, **common,
            )
        )  # fmt: skip
    return out, list(cfg.run_names(part))


class Clock:
    """Prints where the unit stands at most every `every` seconds, and its estimated end."""

    def __init__(self, log: Log, every: float, label: str, stop: int) -> None:
        self.log, self.every, self.label, self.stop = log, every, label, stop
        self.began = self.last = time.monotonic()
        self.first_step: int | None = None

    def __call__(self, step: int, total: int, score: float | None) -> None:
        now = time.monotonic()
        if self.first_step is None:
            self.first_step, self.began = step, now
        if now - self.last < self.every:
            return
        self.last = now
        done, spent = step - self.first_step, (now - self.began) / 60
        left = f", about {(self.stop - step) * spent / done:.0f} min left" if done > 0 else ""
        last = "" if score is None else f", mean last evaluation {score:.1f}"
        self.log(f"{self.label}: step {step} of {self.stop}{last}; {spent:.0f} min in{left}")


def train_stage(
    cfg: UnitConfig, work: Path, part: str, log: Log
) -> dict[str, tuple[dict[str, Any], Path]]:
    """Trains one part's stack (its `cfg.runs` where given) to the budget; each run's record
    and the folder of its files."""
    stack, names = configs(cfg, part)
    if cfg.runs:
        chosen = [k for k, name in enumerate(names) if name in cfg.runs]
        stack, names = [stack[k] for k in chosen], [names[k] for k in chosen]
    outs = [work / "runs" / f"s{cfg.seed}" / name for name in names]
    label = f"seed {cfg.seed}, {len(stack)} run{'s' * (len(stack) > 1)}"
    until = cfg.budget if cfg.budget < cfg.horizon else None
    clock = Clock(log, cfg.log_every, label, cfg.budget)
    records = train_runs(stack, outs, progress=clock, until=until)
    return {
        name: (record, out if until is None else partial_folder(out))
        for name, record, out in zip(names, records, outs, strict=True)
    }


def _write_json(path: Path, value: Any) -> None:
    temp = path.with_name(f".{path.name}.tmp")
    temp.write_text(json.dumps(value, indent=2, default=str) + "\n")
    temp.replace(path)


def land(
    results: Path,
    cfg: UnitConfig,
    part: str,
    runs: dict[str, tuple[dict[str, Any], Path]],
    record: dict[str, Any],
) -> Path:
    """Lands a part: each run's small outputs in one rename, then the part in unit.json.

    A part cut off between the two is not recorded, so it is run and landed again.
    """
    final = landed_folder(results, cfg)
    final.mkdir(parents=True, exist_ok=True)
    for name, (run, folder) in runs.items():
        temp = final / f".{name}.landing"
        shutil.rmtree(temp, ignore_errors=True)
        temp.mkdir()
        _write_json(temp / "run.json", run)
        shutil.copyfile(folder / "metrics.csv", temp / "metrics.csv")
        write_curve(temp / "curve.png", evaluations(temp))
        shutil.rmtree(final / name, ignore_errors=True)  # an unrecorded landing of this part
        temp.rename(final / name)
    unit_file = final / "unit.json"
    unit = json.loads(unit_file.read_text()) if unit_file.exists() else {"parts": {}}
    _write_json(unit_file, {"config": _config(cfg), "parts": {**unit["parts"], part: record}})
    return final


def run_part(cfg: UnitConfig, part: str, work: Path, results: Path, log: Log) -> None:
    """Draws the part's data, trains its stack to the budget and lands it."""
    keys = ALL_PARTS[part][1]
    began, start = datetime.now(timezone.utc), time.perf_counter()
    data = draw_data(cfg, keys, log)
    seconds = {"data": time.perf_counter() - start}
    which = f"runs {', '.join(cfg.runs)} of the {part} part" if cfg.runs else f"{part} part"
    log(f"training the {which} of seed {cfg.seed} to step {cfg.budget}")
    runs = train_stage(cfg, Path(work), part, log)
    if cfg.runs:
        log(
            f"trained {', '.join(cfg.runs)} to step {cfg.budget}, checkpointed in {work}: the "
            f"{part} part lands when the same call without --run finds all its runs there"
        )
        return
    seconds["train"] = time.perf_counter() - start - seconds["data"]
    record = {
        "data": data,
        "policy": read_policy(cfg.policy_file).provenance(),
        "resumed_from_step": {n: rec["stack"]["resumed_from_step"] for n, (rec, _) in runs.items()},
        "seconds": seconds,
        "began": began.isoformat(timespec="seconds"),
        "ended": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "versions": versions(),
        "machine": machine(),
    }
    if part == "scorers":
        record["candidates"] = list(cfg.candidates)
    folder = land(results, cfg, part, runs, record)
    log(f"landed the {part} part of seed {cfg.seed} at {cfg.budget} steps: {folder}")


def _config(cfg: UnitConfig) -> dict[str, Any]:
    """What a unit folder's parts must share: every setting but the part, the candidates
    (the scorers part records its own) and the runs, and the learner's resolved settings (so
    units of another IQL default never share a folder)."""
    learner = asdict(configs(cfg, "full")[0][0].iql)
    record = {k: v for k, v in asdict(cfg).items() if k not in ("part", "candidates", "runs")}
    record["iql"] = {k: v for k, v in learner.items() if k not in ("steps", "seed")}
    return json.loads(json.dumps(record))


def check_same_unit(folder: Path, cfg: UnitConfig) -> None:
    """Refuses to add a part to a unit folder whose landed part had other settings."""
    record = Path(folder) / "unit.json"
    if not record.exists():
        return
    unit = json.loads(record.read_text())
    landed = unit["config"]
    # log_every is display; the policy is compared by its bytes below, so that a unit landed
    # with a shipped name can go on from a pinned copy of the same file
    shared = {k: v for k, v in _config(cfg).items() if k not in ("log_every", "policy_file")}
    differ = sorted(k for k, v in shared.items() if landed.get(k) != v)
    policies = {part["policy"]["policy_sha256"] for part in unit["parts"].values()}
    if policies != {read_policy(cfg.policy_file).sha256}:
        differ.append("policy_file")
    if differ:
        raise DynshiftError(
            f"{folder} holds a part landed with other settings ({', '.join(differ)}); "
            "give another --results or the same settings"
        )


def run_unit(cfg: UnitConfig, work: Path, results: Path, log: Log = print) -> Path:
    """Draws, trains and lands the unit's parts (module doc); a landed part is not run again."""
    final = landed_folder(results, cfg)
    check_same_unit(final, cfg)
    todo = [p for p in cfg.parts if p not in landed_parts(final)]
    for part in set(cfg.parts) - set(todo):
        log(f"the {part} part of seed {cfg.seed} at {cfg.budget} steps has landed already")
    if not todo:
        log(f"seed {cfg.seed} at {cfg.budget} steps has landed already: {final}")
        return final
    check_writable_dir(Path(work))
    check_writable_dir(Path(results))
    make_env(cfg.env, shift=cfg.shift).close()  # a bad shift, policy or setting: now
    read_policy(cfg.policy_file)
    configs(cfg, "stack")
    for part in todo:
        run_part(cfg, part, Path(work), Path(results), log)
    return final


def commit_landed(folder: Path) -> str:
    """Commits a landed unit's folder in the git repository that holds it; git's summary."""
    folder = Path(folder)
    subject = f"Grid unit landed: {folder.parent.name} at {folder.name[1:]} steps"

    def git(*args: str) -> str:
        done = subprocess.run(
            ["git", *args], cwd=folder, capture_output=True, text=True, check=False
        )
        if done.returncode:
            raise DynshiftError(f"git {args[0]} failed for {folder}: {done.stderr.strip()}")
        return done.stdout.strip()

    git("add", "--", ".")
    return git("commit", "-m", subject, "--", ".")
