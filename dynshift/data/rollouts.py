"""Policy rollouts into flat transitions, with D4RL-correct episode flags."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, cast

import gymnasium
import numpy as np
from gymnasium.spaces import Box

from dynshift.core.transitions import Transitions
from dynshift.data.sim_state import SimStates, get_state, state_size

if TYPE_CHECKING:
    from dynshift.data.labels import Labeller

Policy = Callable[[np.ndarray], np.ndarray]


def random_policy(env: gymnasium.Env, seed: int) -> Policy:
    """Uniform random actions from a seeded generator (the D4RL 'random' quality)."""
    rng = np.random.default_rng(seed)
    space = cast(Box, env.action_space)
    return lambda _obs: rng.uniform(space.low, space.high).astype(space.dtype)


def rollout(env: gymnasium.Env, policy: Policy, n_steps: int, seed: int) -> Transitions:
    """Steps `policy` in `env` for exactly `n_steps` transitions.

    A time limit ends an episode as a timeout, never a terminal; the episode still running at
    the end of the budget also ends as a timeout. Actions are recorded as the policy chose them,
    so an action-noise env's perturbation is not in the data.
    """
    return _rollout(env, policy, n_steps, seed, False)[0]


def recorded_rollout(
    env: gymnasium.Env,
    policy: Policy,
    n_steps: int,
    seed: int,
    labeller: Labeller | None = None,
) -> tuple[Transitions, SimStates]:
    """`rollout`, plus the MuJoCo state before and after every step (`dynshift.data.sim_state`).

    With a `labeller`, every `LABEL_CHUNK` finished steps go to it as they are recorded.
    """
    data, states = _rollout(env, policy, n_steps, seed, True, labeller)
    assert states is not None
    return data, states


LABEL_CHUNK = 2048


def _rollout(
    env: gymnasium.Env,
    policy: Policy,
    n_steps: int,
    seed: int,
    record_states: bool,
    labeller: Labeller | None = None,
) -> tuple[Transitions, SimStates | None]:
    obs_dim = cast(Box, env.observation_space).shape[0]
    act_dim = cast(Box, env.action_space).shape[0]
    observations = np.empty((n_steps, obs_dim))
    next_observations = np.empty((n_steps, obs_dim))
    actions = np.empty((n_steps, act_dim), dtype=np.float32)
    rewards = np.empty(n_steps)
    terminals = np.zeros(n_steps, dtype=bool)
    timeouts = np.zeros(n_steps, dtype=bool)
    size = state_size(env) if record_states else 0
    before, after = np.empty((n_steps, size)), np.empty((n_steps, size))
    obs, _ = env.reset(seed=seed)
    for t in range(n_steps):
        action = policy(obs)
        if record_states:
            before[t] = get_state(env)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        if record_states:
            after[t] = get_state(env)
        observations[t], actions[t], rewards[t], next_observations[t] = (
            obs,
            action,
            reward,
            next_obs,
        )
        terminals[t], timeouts[t] = terminated, truncated and not terminated
        obs = env.reset()[0] if terminated or truncated else next_obs
        if labeller and ((t + 1) % LABEL_CHUNK == 0 or t + 1 == n_steps):
            lo = t - (t % LABEL_CHUNK)
            labeller.submit(before[lo : t + 1], actions[lo : t + 1])
    timeouts[-1] |= not terminals[-1]
    data = Transitions(observations, actions, rewards, next_observations, terminals, timeouts)
    return data, SimStates(before, after) if record_states else None


def episode_returns(env: gymnasium.Env, policy: Policy, episodes: int, seed: int) -> list[float]:
    """Undiscounted returns of `episodes` whole episodes, reset with seeds seed, seed+1, ..."""
    returns = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return returns
