"""Behaviour-matched sources: record a shifted env with the policy that made another dataset.

The paper assumes one behaviour policy in both domains; a source recorded by another policy
differs from the target in its states and actions as well as in its dynamics, and a scorer can
learn the first instead of the second (docs/filter.md). A dataset dynshift collected names its
SAC run and checkpoints in its provenance; `behaviour_run` finds that run in the workdir so
`collect --behaviour-from` can roll its policies out in another env. `mean_return` serves
`--medium-return-from`: the medium checkpoint whose evaluation return is closest to another
dataset's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dynshift.core.errors import DynshiftError
from dynshift.data.minari_io import load, provenance, read_transitions
from dynshift.data.sac import SACConfig, SACRun
from dynshift.envs.build import make_env, space_mismatch


@dataclass(frozen=True)
class Behaviour:
    """The SAC run whose policies record the data, and what the provenance says of it.

    Attributes:
        run: The finished SAC run.
        medium_fraction: The other dataset's medium rule (the same checkpoint is chosen).
        medium_return: Its return target, if it used one.
        record: For the new dataset's provenance.
    """

    run: SACRun
    medium_fraction: float
    medium_return: float | None
    record: dict[str, Any]


def behaviour_run(dataset_id: str, workdir: Path, env: str, shift: str, device: str) -> Behaviour:
    """The SAC run that recorded `dataset_id`, found in `workdir`, checked against `env`."""
    prov = provenance(load(dataset_id))
    config = prov.get("collect_config")
    if not config or not prov.get("sac_run"):
        what = "uniform random actions" if prov.get("quality") == "random" else "no SAC policy"
        raise DynshiftError(
            f"--behaviour-from {dataset_id}: it has no recorded policy ({what} in its "
            "provenance); give a dataset dynshift collected with a SAC quality"
        )
    if prov["quality"] in ("medium-replay", "replay"):
        raise DynshiftError(
            f"--behaviour-from {dataset_id}: it is a replay buffer (many policies); give a "
            "medium, expert or medium-expert dataset"
        )
    sac = SACConfig(**{k: v for k, v in config["sac"].items()})
    run = SACRun(workdir, config["env"], config["shift"], config["seed"], sac, device)
    if run.folder.name != prov["sac_run"] or run.load_state().steps < sac.total_steps:
        raise DynshiftError(
            f"--behaviour-from {dataset_id}: its SAC run {prov['sac_run']} is not finished "
            f"in --workdir {workdir}"
        )
    _check_spaces(run, env, shift, dataset_id)
    record = {
        "dataset_id": dataset_id,
        "sac_run": run.folder.name,
        "quality": prov["quality"],
        "content_sha256": prov.get("content_sha256"),
    }
    return Behaviour(run, config["medium_fraction"], config.get("medium_return"), record)


def _check_spaces(run: SACRun, env: str, shift: str, dataset_id: str) -> None:
    mismatch = space_mismatch(make_env(env, shift or None), run.make_env())
    if mismatch:
        what, mine, theirs = mismatch
        raise DynshiftError(
            f"--behaviour-from {dataset_id}: its policy acts on {what} {theirs}, {env} has {mine}"
        )


def mean_return(dataset_id: str) -> float:
    """The mean undiscounted episode return of a dataset (its episodes as stored)."""
    return float(read_transitions(load(dataset_id)).episode_returns().mean())  # as `summary`
