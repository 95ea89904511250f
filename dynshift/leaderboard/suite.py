"""The labelled suite the leaderboard judges scorers on: cases, and their data, cached.

Every case is a target dataset (the stock env, recorded by the env's shipped medium policy)
and a labelled source (`dynshift.data.labels`: each step's true gap to the stock dynamics):

* ``mass`` / ``broken`` / ``morph``: the source recorded by the same policy in a shifted env
  (behaviour-matched, the paper's premise), at the paper's level and at one more;
* ``mixture``: the same policy, half the source in the stock env and half shifted (the best
  quarter is then rows of gap 0);
* ``behaviour``: the source recorded by another policy (the same SAC run's expert), half
  stock and half shifted: a behaviour gap as well as a dynamics gap.

The target holds `target_fraction` of the source's size. Each seed draws its own data (the
rollouts' seed) and trains its scorers with that seed. Every dataset is an ordinary dynshift
collect output in Minari under ``dynshift-board/``, made once and reused. Its id carries the
first hex digits of the recording policy file's sha256 (and its provenance the whole), so data
recorded with other policies is never taken for this one's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dynshift.core.files import sha256_of
from dynshift.core.transitions import Transitions, concatenate
from dynshift.data.collect import CollectConfig, collect
from dynshift.data.minari_io import dataset_exists, load, read_transitions
from dynshift.data.policy_file import resolve_policy

NAMESPACE = "dynshift-board"


@dataclass(frozen=True)
class Case:
    """One labelled source against its target.

    Attributes:
        env: The base env (its stock v5 dynamics are the target).
        family: mass, broken, morph, mixture or behaviour (module doc).
        level: The level's name, as the table shows it ("paper" for the paper's shift).
        shift: The shift spec of the shifted part of the source.
        mixed: Half the source is recorded in the stock env.
        behaviour: The shipped policy quality that records the source ("medium" = the
            target's own policy, "expert" = another one).
    """

    env: str
    family: str
    level: str
    shift: str
    mixed: bool = False
    behaviour: str = "medium"

    @property
    def name(self) -> str:
        return f"{self.env}/{self.family}-{self.level}"

    @property
    def slug(self) -> str:
        """The case in a Minari id (letters, digits and dashes)."""
        text = f"{self.family}-{self.level}".replace(".", "")
        return "".join(c if c.isalnum() or c == "-" else "-" for c in text)


@dataclass(frozen=True)
class SuiteConfig:
    """How large the suite's data is.

    Attributes:
        size: Source transitions per case and seed.
        target_fraction: The target's size as a fraction of the source's (the paper: 10%).
        seeds: Data draws and scorer seeds per case (0, 1, ...).
        xi: The kept fraction every scorer is judged at.
        policies: A folder of policy files named ``<env>-<quality>.safetensors`` to record
            with instead of the shipped ones (None: the shipped ones).
    """

    size: int = 100_000
    target_fraction: float = 0.1
    seeds: int = 2
    xi: float = 0.25
    policies: Path | None = None

    def policy(self, env: str, quality: str) -> str:
        """The policy file (or shipped name) that records `env` at `quality`."""
        name = f"{env}-{quality}"
        return name if self.policies is None else str(self.policies / f"{name}.safetensors")

    def policy_sha256(self, env: str, quality: str) -> str:
        """The content hash of the file that records `env` at `quality`."""
        return sha256_of(resolve_policy(self.policy(env, quality)))

    @property
    def target_size(self) -> int:
        return max(2, round(self.size * self.target_fraction))


# The paper's shifts (docs/shifts.md) and one more level of each family, per env.
PAPER = {
    "hopper": {
        "mass": "mass:foot=0.5x",
        "broken": "joint-range:thigh_joint=-0.15,0;joint-range:foot_joint=-18,18",
        "morph": "geom-size:torso_geom=0.125",
    },
    "walker2d": {
        "mass": "mass:foot_left=0.5x",
        "broken": "joint-range:foot_joint=-0.45,0.45",
        "morph": "geom-fromto:thigh_geom=0,0,0,0,0,-0.005;body-pos:leg=0,0,-0.005;"
        "joint-pos:leg_joint=0,0,0;geom-fromto:leg_geom=0,0,0,0,0,-0.745;"
        "body-pos:foot=0.2,0,-0.845",
    },
    "halfcheetah": {
        "mass": "mass:bfoot=0.5x",
        "broken": "joint-range:bthigh=-0.0052,0.0105",
        "morph": "geom-fromto:bthigh=0,0,0,-0.0001,0,-0.0001;body-pos:bshin=-0.0001,0,-0.0001;"
        "geom-fromto:fthigh=0,0,0,0.0001,0,0.0001;body-pos:fshin=0.0001,0,0.0001",
    },
}
SECOND = {
    "hopper": {
        "mass": ("0.25x", "mass:foot=0.25x"),
        "broken": ("range-0.2x", "joint-range:thigh_joint=0.2x;joint-range:foot_joint=0.2x"),
        "morph": ("radius-0.1", "geom-size:torso_geom=0.1"),
    },
    "walker2d": {
        "mass": ("0.25x", "mass:foot_left=0.25x"),
        "broken": ("range-0.2x", "joint-range:foot_joint=0.2x"),
        "morph": (
            "medium",
            "geom-fromto:thigh_geom=0,0,0,0,0,-0.15;body-pos:leg=0,0,-0.15;"
            "joint-pos:leg_joint=0,0,0;geom-fromto:leg_geom=0,0,0,0,0,-0.665169;"
            "body-pos:foot=0.2,0,-0.765169",
        ),
    },
    "halfcheetah": {
        "mass": ("0.25x", "mass:bfoot=0.25x"),
        "broken": ("range-0.2x", "joint-range:bthigh=0.2x"),
        "morph": (
            "medium",
            "geom-fromto:bthigh=0,0,0,0.0528,0,-0.0825;body-pos:bshin=0.0528,0,-0.0825;"
            "geom-fromto:fthigh=0,0,0,-0.0462,0,-0.0792;body-pos:fshin=-0.0462,0,-0.0792",
        ),
    },
}


def env_cases(env: str) -> tuple[Case, ...]:
    """An env's full set: three families at two levels, two mixtures, one behaviour gap."""
    paper, second = PAPER[env], SECOND[env]
    cases = []
    for family in ("mass", "broken", "morph"):
        cases.append(Case(env, family, "paper", paper[family]))
        cases.append(Case(env, family, second[family][0], second[family][1]))
    cases.append(Case(env, "mixture", "broken", paper["broken"], mixed=True))
    cases.append(Case(env, "mixture", "morph", paper["morph"], mixed=True))
    cases.append(Case(env, "behaviour", "broken", paper["broken"], mixed=True, behaviour="expert"))
    return tuple(cases)


def quick_cases() -> tuple[Case, ...]:
    """Hopper's three paper shifts and the behaviour gap (the rest is in the full suite)."""
    hopper = env_cases("hopper")
    return tuple(c for c in hopper if c.level == "paper" or c.family == "behaviour")


SUITES = {
    "quick": (quick_cases, SuiteConfig(size=50_000)),
    "full": (lambda: sum((env_cases(e) for e in PAPER), ()), SuiteConfig()),
}


def _collect(
    cfg: SuiteConfig, env: str, shift: str, quality: str, size: int, seed: int, dataset_id: str
) -> None:
    """One labelled recording with a policy file, unless its dataset exists."""
    if dataset_exists(dataset_id):
        return
    config = CollectConfig(
        env=env,
        quality=quality,
        shift=shift,
        size=size,
        seed=seed,
        policy_file=cfg.policy(env, quality),
        label_target=env,
    )
    collect(config, dataset_id, Path("workdir"))  # a policy file needs no SAC run


POLICY_DIGITS = 8  # of the policy file's sha256 in a dataset id


def target_id(env: str, cfg: SuiteConfig, seed: int) -> str:
    policy = cfg.policy_sha256(env, "medium")[:POLICY_DIGITS]
    return f"{NAMESPACE}/{env}-target/n{cfg.target_size}-s{seed}-p{policy}-v0"


def part_id(case: Case, part: str, cfg: SuiteConfig, seed: int, size: int) -> str:
    quality = f"{case.behaviour}-" if case.behaviour != "medium" else ""
    policy = cfg.policy_sha256(case.env, case.behaviour)[:POLICY_DIGITS]
    return f"{NAMESPACE}/{case.env}-{part}/{quality}n{size}-s{seed}-p{policy}-v0"


def _parts(case: Case) -> list[tuple[str, str]]:
    """(name, shift) of the source's parts: the stock half first for a mixture."""
    parts = [("shifted-" + case.slug, case.shift)]
    return [("stock", ""), *parts] if case.mixed else parts


def case_ids(case: Case, cfg: SuiteConfig, seed: int) -> list[str]:
    """The target's id, then the source parts', for one seed (recorded or not)."""
    parts = _parts(case)
    size = cfg.size // len(parts)
    return [target_id(case.env, cfg, seed)] + [
        part_id(case, part, cfg, seed, size) for part, _ in parts
    ]


def record_case(case: Case, cfg: SuiteConfig, seed: int) -> list[str]:
    """Records what is missing of a case's data for one seed; returns `case_ids` (`read_case`
    reads them).

    Rollout seeds: the target uses `seed`, the source's parts seed + 100 and seed + 200, so
    no part repeats another's episodes.
    """
    ids = case_ids(case, cfg, seed)
    _collect(cfg, case.env, "", "medium", cfg.target_size, seed, ids[0])
    parts = _parts(case)
    for k, ((_, shift), pid) in enumerate(zip(parts, ids[1:], strict=True), start=1):
        _collect(cfg, case.env, shift, case.behaviour, cfg.size // len(parts), seed + 100 * k, pid)
    return ids


def read_case(ids: list[str]) -> tuple[Transitions, Transitions]:
    """The target and the labelled source (its parts in order) that `record_case` named."""
    target = read_transitions(load(ids[0]))
    return target, concatenate([read_transitions(load(i)) for i in ids[1:]])


def case_recorded(ids: list[str]) -> bool:
    """Whether every dataset of a case's draw is recorded here."""
    return all(dataset_exists(i) for i in ids)


def case_bytes(ids: list[str]) -> tuple[str, str]:
    """The sha256 of the target's and the source's arrays, as a row's `made_with` names them.

    The ids name the policies and seeds, not the bytes: MuJoCo's last bits differ between
    CPUs, so another machine's recording under the same ids is other data.
    """
    target, source = read_case(ids)
    return target.content_hash(), source.content_hash()
