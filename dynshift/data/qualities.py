"""The dataset qualities (D4RL's, plus the whole replay buffer) as a registry.

Each quality says what it records and how, in one entry: a `record` function from the request
(config, SAC run, progress hook) to transitions with their provenance, and a one-line
description for the dataset's metadata. Adding a quality is one `QUALITIES.add` here plus its
test; `dynshift collect --quality` and its errors read the names from the table.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import gymnasium

from dynshift.core.registry import Registry
from dynshift.core.transitions import Transitions, concatenate
from dynshift.data.labels import Labeller, Labels, label, target_env
from dynshift.data.rollouts import random_policy, recorded_rollout
from dynshift.data.sac import NumpyActor, ProgressHook, RunState, SACRun, sampling
from dynshift.data.sim_state import SimStates, concatenate_states
from dynshift.envs.build import make_env

if TYPE_CHECKING:
    from dynshift.data.collect import CollectConfig


@dataclass(frozen=True)
class Collected:
    """The transitions of a quality, what produced them and their simulator states.

    `states` is None where the quality cannot have them (a SAC run begun before dynshift
    recorded states, a quality that does not record them); `labels` are there when the config
    asks for a label target.
    """

    data: Transitions
    provenance: dict[str, Any]
    algorithm: str
    states: SimStates | None = None
    labels: Labels | None = None


@dataclass(frozen=True)
class Quality:
    """One dataset quality.

    Attributes:
        name: The `--quality` spelling.
        record: Trains or reuses the SAC run as needed and returns the transitions.
        describe: What the data is, for the dataset's description (given the config).
        replay: Whether the data is the SAC run's own replay buffer (its simulator states
            exist only if the run recorded them).
    """

    name: str
    record: Callable[[CollectConfig, SACRun, ProgressHook | None], Collected]
    describe: Callable[[CollectConfig], str]
    replay: bool = False


QUALITIES: Registry[Quality] = Registry("quality")


def medium_checkpoint(
    state: RunState,
    fraction: float,
    target_return: float | None = None,
) -> dict[str, float]:
    """The first checkpoint whose evaluation reaches `fraction` of the expert's return (the
    final evaluation's), or with `target_return` the checkpoint whose evaluation is closest
    to it (earliest on ties).

    A final return below 0 (a short HalfCheetah run) makes the fraction a bar above the expert
    that no checkpoint may reach: then the best checkpoint stands in.
    """
    if target_return is not None:
        return min(state.evals, key=lambda e: abs(e["return"] - target_return))
    threshold = fraction * state.evals[-1]["return"]
    best = max(state.evals, key=lambda e: e["return"])
    return next((e for e in state.evals if e["return"] >= threshold), best)


def _trained(
    config: CollectConfig, run: SACRun, progress: ProgressHook | None
) -> tuple[RunState, dict[str, Any]]:
    """The finished run and the checkpoints that every SAC quality records in provenance."""
    state = run.train(progress)
    expert = state.evals[-1]
    medium = medium_checkpoint(state, config.medium_fraction, config.medium_return)
    rule = (
        f"the evaluation closest to return {config.medium_return:.6g}"
        if config.medium_return is not None
        else f"the first evaluation >= {config.medium_fraction:.6g} x the expert's"
    )
    info: dict[str, Any] = {
        "expert_checkpoint": expert,
        "medium_checkpoint": medium,
        "medium_rule": rule,
        "medium_threshold": config.medium_fraction * expert["return"],
        "sac_run": run.folder.name,
    }
    return state, info


def label_target(config: CollectConfig) -> gymnasium.Env | None:
    """The env the config labels against, if any."""
    if not config.label_target:
        return None
    return target_env(config.label_target, config.label_shift or None)


def _labeller(config: CollectConfig, env: gymnasium.Env) -> Labeller | None:
    target = label_target(config)
    return Labeller(env, target) if target is not None else None


def _env(config: CollectConfig) -> gymnasium.Env:
    """The env the data is recorded in (the run's own, or another: `--behaviour-from`)."""
    return make_env(config.env, shift=config.shift or None)


def _random(config: CollectConfig, run: SACRun, progress: ProgressHook | None) -> Collected:
    env = _env(config)
    labeller = _labeller(config, env)
    policy = random_policy(env, config.seed)
    data, states = recorded_rollout(env, policy, config.size, config.seed, labeller)
    labels = labeller.labels(data.next_observations) if labeller else None
    return Collected(data, {"rollout_seed": config.seed}, "random", states, labels)


def _replay(
    until_medium: bool,
) -> Callable[[CollectConfig, SACRun, ProgressHook | None], Collected]:
    """The run's replay buffer up to the medium checkpoint, or all of it."""

    def record(config: CollectConfig, run: SACRun, progress: ProgressHook | None) -> Collected:
        state, info = _trained(config, run, progress)
        end = int(info["medium_checkpoint"]["step"]) if until_medium else state.steps
        data, states = run.replay(end), run.replay_states(end)
        target = label_target(config)
        labels = None
        if target is not None and states is not None:
            labels = label(data, states, run.make_env(), target)
        return Collected(data, info, "sb3/SAC (replay buffer)", states, labels)

    return record


def _rollouts(
    plan: Callable[[int], list[tuple[str, int]]],
) -> Callable[[CollectConfig, SACRun, ProgressHook | None], Collected]:
    """Rollouts of checkpoint policies; `plan(size)` lists (medium|expert, transitions)."""

    def record(config: CollectConfig, run: SACRun, progress: ProgressHook | None) -> Collected:
        _, info = _trained(config, run, progress)
        env = _env(config)
        labeller = _labeller(config, env)
        parts, states = [], []
        for offset, (which, n) in enumerate(plan(config.size), start=1):
            step = int(info[f"{which}_checkpoint"]["step"])
            seed = config.seed + 1000 * offset
            policy = sampling(run.load_policy(step), seed)
            data, recorded = recorded_rollout(env, policy, n, seed, labeller)
            parts.append(data)
            states.append(recorded)
        info["action_sampling"] = "stochastic (the SAC policy's squashed Gaussian)"
        data = concatenate(parts)
        labels = labeller.labels(data.next_observations) if labeller else None
        return Collected(data, info, "sb3/SAC", concatenate_states(states), labels)

    return record


def policy_rollouts(
    config: CollectConfig, actor: NumpyActor, provenance: dict[str, Any]
) -> Collected:
    """`config.size` transitions of a fixed actor's stochastic policy (a policy file's)."""
    env = _env(config)
    labeller = _labeller(config, env)
    seed = config.seed + 1000  # as a medium rollout of a SAC run
    data, states = recorded_rollout(env, sampling(actor, seed), config.size, seed, labeller)
    labels = labeller.labels(data.next_observations) if labeller else None
    info = {**provenance, "action_sampling": "stochastic (the SAC policy's squashed Gaussian)"}
    return Collected(data, info, "sb3/SAC (policy file)", states, labels)


QUALITIES.add("random", Quality("random", _random, lambda c: "uniform random actions"))
QUALITIES.add(
    "medium",
    Quality(
        "medium",
        _rollouts(lambda n: [("medium", n)]),
        lambda c: (
            "a SAC policy at the first checkpoint reaching "
            f"{c.medium_fraction:.3g} of the expert's return"
        ),
    ),
)
QUALITIES.add(
    "medium-replay",
    Quality(
        "medium-replay",
        _replay(until_medium=True),
        lambda c: "the SAC replay buffer up to the medium checkpoint",
        replay=True,
    ),
)
QUALITIES.add(
    "expert",
    Quality(
        "expert",
        _rollouts(lambda n: [("expert", n)]),
        lambda c: f"the SAC policy after {c.sac.total_steps} steps",
    ),
)
QUALITIES.add(
    "medium-expert",
    Quality(
        "medium-expert",
        _rollouts(lambda n: [("medium", n // 2), ("expert", n - n // 2)]),
        lambda c: "medium and expert data, half each (medium first)",
    ),
)
QUALITIES.add(
    "replay",
    Quality(
        "replay",
        _replay(until_medium=False),
        lambda c: f"the whole SAC replay buffer ({c.sac.total_steps} steps)",
        replay=True,
    ),
)
