"""`dynshift collect`: SB3 SAC training and the D4RL dataset qualities, resumable.

One SAC run per (env, shift, seed, SAC config) serves every quality. The run lives in a folder
of the workdir and advances in chunks of `eval_every` steps. Every chunk, in a fresh process or
not, starts the same way: load the last committed checkpoint and replay buffer from disk, seed
every generator with (seed, chunk), reset the env. A run killed at any point and started again
therefore repeats exactly what the uninterrupted run does. The price is that an episode running
at a chunk boundary is cut there (recorded as a timeout, never a terminal), once per
`eval_every` steps. `run.json` is written last, atomically: it is the commit point, and files of
an uncommitted chunk are simply overwritten.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from dynshift import datasets
from dynshift.datasets import DatasetInfo, Transitions
from dynshift.envs import BaseEnv, atomic_write_text, make_env, resolve
from dynshift.errors import DynshiftError
from dynshift.presets import PRESETS
from dynshift.rollouts import Policy, episode_returns, random_policy, rollout
from dynshift.settings import with_settings

QUALITIES = ("random", "medium", "medium-replay", "expert", "medium-expert", "replay")
ProgressHook = Callable[[int, int, float | None], None]  # (steps done, total, last eval)


@dataclass(frozen=True)
class SACConfig:
    """SB3 SAC with RL Zoo's MuJoCo settings (learning_starts 10000, the rest SB3's defaults).

    Attributes:
        total_steps: Environment steps of the run; the expert is the policy at the end.
        learning_starts: Random-action steps before the first update (RL Zoo: 10000).
        learning_rate: Adam step size of actor, critics and entropy coefficient.
        batch_size: Transitions per gradient step.
        tau: Target network soft-update rate.
        gamma: Discount.
        train_freq: Environment steps between updates.
        gradient_steps: Updates per `train_freq`.
        net_arch: Hidden layers of actor and critics.
        eval_every: Steps per chunk: evaluation and checkpoint period.
        eval_episodes: Deterministic evaluation episodes per checkpoint.
    """

    total_steps: int = 1_000_000
    learning_starts: int = 10_000
    learning_rate: float = 3e-4
    batch_size: int = 256
    tau: float = 0.005
    gamma: float = 0.99
    train_freq: int = 1
    gradient_steps: int = 1
    net_arch: tuple[int, ...] = (256, 256)
    eval_every: int = 10_000
    eval_episodes: int = 5

    def __post_init__(self) -> None:
        object.__setattr__(self, "net_arch", tuple(int(n) for n in self.net_arch))
        for name in ("total_steps", "batch_size", "train_freq", "eval_every", "eval_episodes"):
            if getattr(self, name) < 1:
                raise DynshiftError(f"SAC setting {name} must be >= 1, got {getattr(self, name)}")

    def sb3_kwargs(self) -> dict[str, Any]:
        return {
            "learning_starts": self.learning_starts,
            "learning_rate": self.learning_rate,
            "batch_size": self.batch_size,
            "tau": self.tau,
            "gamma": self.gamma,
            "train_freq": self.train_freq,
            "gradient_steps": self.gradient_steps,
            "buffer_size": self.total_steps,  # never wraps: medium-replay is a prefix
            "policy_kwargs": {"net_arch": list(self.net_arch)},
        }

    def with_overrides(self, overrides: dict[str, str]) -> SACConfig:
        """A copy with `key=value` strings (from the CLI or a config file) applied."""
        return with_settings(self, overrides, "SAC")


@dataclass(frozen=True)
class CollectConfig:
    """What to collect.

    Attributes:
        env: A preset (``hopper-mass``) or a stock env (``hopper``, the target domain).
        shift: A shift spec when `env` is a stock env.
        quality: One of `QUALITIES`.
        size: Transitions for random, medium and expert; medium-expert has half of each.
            Replay qualities are the buffer itself.
        medium_fraction: Medium is the first checkpoint reaching this fraction of the expert's
            evaluation return (D4RL: about 1/3).
        seed: Seeds SAC, the envs and the rollouts.
        device: Torch device for SAC ("auto", "cpu", "cuda").
        sac: SAC settings.
    """

    env: str
    quality: str
    shift: str = ""
    size: int = 1_000_000
    medium_fraction: float = 1 / 3
    seed: int = 0
    device: str = "auto"
    sac: SACConfig = field(default_factory=SACConfig)

    def __post_init__(self) -> None:
        if self.quality not in QUALITIES:
            raise DynshiftError(f"unknown quality {self.quality!r}; valid: {', '.join(QUALITIES)}")
        if self.size < 2:
            raise DynshiftError(f"--size must be >= 2, got {self.size}")
        if not 0 < self.medium_fraction <= 1:
            raise DynshiftError(f"--medium-fraction must be in (0, 1], got {self.medium_fraction}")
        resolve(self.env, self.shift or None)  # unknown env or preset fails here, before work


# --- the SAC run --------------------------------------------------------------------------


@dataclass
class RunState:
    """What `run.json` commits: the steps done and every checkpoint's evaluation."""

    steps: int = 0
    evals: list[dict[str, float]] = field(default_factory=list)


class SACRun:
    """One resumable SAC run in `folder` (see the module doc for the chunk protocol)."""

    def __init__(
        self, workdir: Path, env: str, shift: str, seed: int, sac: SACConfig, device: str = "auto"
    ) -> None:
        self.base, self.spec = resolve(env, shift or None)
        self.env_name, self.shift, self.seed, self.sac, self.device = env, shift, seed, sac, device
        identity = {
            "env": self.base.name,
            "shift": str(self.spec),
            "seed": seed,
            "sac": asdict(sac),
        }
        digest = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:10]
        label = env if env in PRESETS or not self.spec else f"{self.base.name}-shifted"
        self.folder = Path(workdir) / f"{label}-seed{seed}-{digest}"
        self.identity = identity

    # files
    def checkpoint(self, step: int) -> Path:
        return self.folder / "checkpoints" / f"step_{step}.zip"

    def buffer(self, step: int) -> Path:
        return self.folder / f"replay_{step}.pkl"

    def load_state(self) -> RunState:
        path = self.folder / "run.json"
        if not path.exists():
            return RunState()
        data = json.loads(path.read_text())
        return RunState(steps=data["steps"], evals=data["evals"])

    def _commit(self, state: RunState) -> None:
        record = {**self.identity, "steps": state.steps, "evals": state.evals}
        atomic_write_text(self.folder / "run.json", json.dumps(record, indent=2) + "\n")

    def make_env(self) -> gymnasium.Env:
        return make_env(self.env_name, shift=self.shift or None)

    # training
    def train(self, progress: ProgressHook | None = None) -> RunState:
        """Trains until `total_steps`, resuming from the last committed chunk."""
        from stable_baselines3 import SAC

        state = self.load_state()
        log = _logger(self.folder)
        if state.steps:
            log.info("resuming from step %d", state.steps)
        while state.steps < self.sac.total_steps:
            chunk = len(state.evals)
            env = self.make_env()
            if state.steps == 0:
                model = SAC(
                    "MlpPolicy",
                    env,
                    seed=self.seed,
                    device=self.device,
                    verbose=0,
                    **self.sac.sb3_kwargs(),
                )
            else:
                model = SAC.load(self.checkpoint(state.steps), env=env, device=self.device)
                model.load_replay_buffer(self.buffer(state.steps))
            model.set_random_seed(self.seed * 100_003 + chunk)
            steps = min(self.sac.eval_every, self.sac.total_steps - state.steps)
            start = time.perf_counter()
            callback = _ProgressCallback(progress, self.sac.total_steps, state)
            model.learn(steps, reset_num_timesteps=state.steps == 0, callback=callback)
            elapsed = time.perf_counter() - start
            _cut_running_episode(model.replay_buffer)
            mean, std = self.evaluate(model, chunk)
            step = int(model.num_timesteps)
            self._save(model, step)
            previous = state.steps
            state = RunState(step, [*state.evals, {"step": step, "return": mean, "std": std}])
            self._commit(state)
            if previous:
                self.buffer(previous).unlink(missing_ok=True)
            log.info("step %d eval %.2f +- %.2f, %.1f steps/s", step, mean, std, steps / elapsed)
            if progress:
                progress(step, self.sac.total_steps, mean)
            env.close()
        return state

    def evaluate(self, model: Any, chunk: int) -> tuple[float, float]:
        """Deterministic return in the training env, seeded by the chunk."""
        env = self.make_env()
        actor = NumpyActor.from_sac(model)
        returns = episode_returns(
            env,
            lambda o: actor(o),
            self.sac.eval_episodes,
            seed=10_000_000 + self.seed * 1000 + chunk,
        )
        return float(np.mean(returns)), float(np.std(returns))

    def _save(self, model: Any, step: int) -> None:
        """Writes the chunk's checkpoint and buffer under temp names, then renames them."""
        target, buffer = self.checkpoint(step), self.buffer(step)
        target.parent.mkdir(parents=True, exist_ok=True)
        model.save(target.with_name(f".{target.name}.tmp"))
        model.save_replay_buffer(buffer.with_name(f".{buffer.name}.tmp"))
        os.replace(target.with_name(f".{target.name}.tmp"), target)
        os.replace(buffer.with_name(f".{buffer.name}.tmp"), buffer)

    def load_policy(self, step: int) -> NumpyActor:
        from stable_baselines3 import SAC

        return NumpyActor.from_sac(SAC.load(self.checkpoint(step), device="cpu"))

    def replay(self, end: int) -> Transitions:
        """The first `end` transitions the run experienced, from its final replay buffer."""
        from stable_baselines3.common.save_util import load_from_pkl

        buffer = load_from_pkl(self.buffer(self.load_state().steps))
        return _buffer_transitions(buffer, end)


def _logger(folder: Path) -> logging.Logger:
    folder.mkdir(parents=True, exist_ok=True)
    log = logging.getLogger(f"dynshift.collect.{folder}")
    if not log.handlers:
        handler = logging.FileHandler(folder / "log.txt")
        handler.setFormatter(logging.Formatter("%(asctime)s %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
    return log


def _cut_running_episode(buffer: Any) -> None:
    """Marks the last stored step as a time-limit end: the next chunk starts a new episode."""
    last = buffer.pos - 1 if buffer.pos > 0 else buffer.buffer_size - 1
    if not buffer.dones[last, 0]:
        buffer.dones[last, 0] = 1.0
        buffer.timeouts[last, 0] = 1.0


def _buffer_transitions(buffer: Any, end: int) -> Transitions:
    dones = buffer.dones[:end, 0].astype(bool)
    timeouts = buffer.timeouts[:end, 0].astype(bool) & dones
    low, high = buffer.action_space.low, buffer.action_space.high
    actions = low + 0.5 * (buffer.actions[:end, 0] + 1.0) * (high - low)  # SAC stores [-1, 1]
    data = Transitions(
        buffer.observations[:end, 0].astype(np.float64),
        actions.astype(np.float32),
        buffer.rewards[:end, 0].astype(np.float64),
        buffer.next_observations[:end, 0].astype(np.float64),
        dones & ~timeouts,
        timeouts,
    )
    data.timeouts[-1] |= not data.terminals[-1]
    return data


class _ProgressCallback:
    """Adapts SB3's callback protocol to a plain `ProgressHook`, every 200 steps."""

    def __new__(cls, hook: ProgressHook | None, total: int, state: RunState) -> Any:
        from stable_baselines3.common.callbacks import BaseCallback

        last = state.evals[-1]["return"] if state.evals else None

        class Callback(BaseCallback):
            def _on_step(self) -> bool:
                if hook and self.num_timesteps % 200 == 0:
                    hook(self.num_timesteps, total, last)
                return True

        return Callback()


# --- policies and rollouts ----------------------------------------------------------------


@dataclass(frozen=True)
class NumpyActor:
    """SB3's SAC actor in NumPy: one observation costs microseconds, not a torch dispatch.

    Reproduces `Actor.forward`: MLP -> mean and log-std (clipped to [-20, 2]) -> squashed
    Gaussian -> rescaled from [-1, 1] to the action space.
    """

    layers: tuple[tuple[np.ndarray, np.ndarray], ...]
    mu: tuple[np.ndarray, np.ndarray]
    log_std: tuple[np.ndarray, np.ndarray]
    low: np.ndarray
    high: np.ndarray

    @classmethod
    def from_sac(cls, model: Any) -> NumpyActor:
        import torch

        actor = model.policy.actor
        linear = [m for m in actor.latent_pi if isinstance(m, torch.nn.Linear)]

        def wb(m: torch.nn.Linear) -> tuple[np.ndarray, np.ndarray]:
            return m.weight.detach().cpu().numpy().T.copy(), m.bias.detach().cpu().numpy().copy()

        space = model.action_space
        return cls(
            tuple(wb(m) for m in linear),
            wb(actor.mu),
            wb(actor.log_std),
            space.low.astype(np.float64),
            space.high.astype(np.float64),
        )

    def __call__(self, obs: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """The deterministic action, or a sample when `rng` is given."""
        h = np.asarray(obs, dtype=np.float32)
        for w, b in self.layers:
            h = np.maximum(h @ w + b, 0.0)
        mean = h @ self.mu[0] + self.mu[1]
        if rng is not None:
            log_std = np.clip(h @ self.log_std[0] + self.log_std[1], -20.0, 2.0)
            mean = mean + np.exp(log_std) * rng.standard_normal(mean.shape)
        squashed = np.tanh(mean)
        return (self.low + 0.5 * (squashed + 1.0) * (self.high - self.low)).astype(np.float32)


def sampling(actor: NumpyActor, seed: int) -> Policy:
    rng = np.random.default_rng(seed)
    return lambda obs: actor(obs, rng)


# --- qualities ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Collected:
    """The transitions of a quality and what produced them."""

    data: Transitions
    provenance: dict[str, Any]
    algorithm: str


def medium_checkpoint(state: RunState, fraction: float) -> dict[str, float]:
    """The first checkpoint whose evaluation reaches `fraction` of the final (expert) one."""
    expert = state.evals[-1]["return"]
    threshold = fraction * expert
    return next(e for e in state.evals if e["return"] >= threshold)


def collect_quality(config: CollectConfig, run: SACRun, progress: ProgressHook | None) -> Collected:
    """Trains (or reuses) the run as needed and returns the quality's transitions."""
    env = run.make_env()
    if config.quality == "random":
        data = rollout(env, random_policy(env, config.seed), config.size, seed=config.seed)
        return Collected(data, {"rollout_seed": config.seed}, "random")
    state = run.train(progress)
    expert = state.evals[-1]
    medium = medium_checkpoint(state, config.medium_fraction)
    info: dict[str, Any] = {
        "expert_checkpoint": expert,
        "medium_checkpoint": medium,
        "medium_threshold": config.medium_fraction * expert["return"],
        "sac_run": run.folder.name,
    }
    if config.quality == "replay":
        return Collected(run.replay(state.steps), info, "sb3/SAC (replay buffer)")
    if config.quality == "medium-replay":
        return Collected(run.replay(int(medium["step"])), info, "sb3/SAC (replay buffer)")
    parts = []
    plan = {
        "medium": [("medium", config.size)],
        "expert": [("expert", config.size)],
        "medium-expert": [("medium", config.size // 2), ("expert", config.size - config.size // 2)],
    }[config.quality]
    for offset, (which, n) in enumerate(plan, start=1):
        step = int((medium if which == "medium" else expert)["step"])
        seed = config.seed + 1000 * offset
        parts.append(rollout(env, sampling(run.load_policy(step), seed), n, seed=seed))
    info["action_sampling"] = "stochastic (the SAC policy's squashed Gaussian)"
    return Collected(datasets.concatenate(parts), info, "sb3/SAC")


def reference_scores(base: BaseEnv, run: SACRun, workdir: Path, seed: int) -> dict[str, Any]:
    """ref_min: a random policy in the target env; ref_max: a measured target expert.

    The target expert is the final evaluation of the stock env's SAC run with the same seed and
    settings in this workdir (collect the target first); without one, D4RL's constant is used
    and the metadata says so.
    """
    target = gymnasium.make(base.gym_id)
    ref_min = float(np.mean(episode_returns(target, random_policy(target, seed), 10, seed)))
    target_run = SACRun(workdir, base.name, "", seed, run.sac, run.device)
    state = target_run.load_state()
    finished = state.steps >= run.sac.total_steps
    if finished and state.evals[-1]["return"] > ref_min:
        ref_max, source = state.evals[-1]["return"], f"measured: {target_run.folder.name}"
    elif finished:  # an expert no better than random cannot normalise anything
        ref_max, source = base.d4rl_expert, "D4RL constant (the target run's expert <= random)"
    else:
        ref_max, source = base.d4rl_expert, "D4RL constant (no finished target run in workdir)"
    return {
        "ref_min_score": ref_min,
        "ref_max_score": ref_max,
        "ref_max_source": source,
        "d4rl_ref_min_score": base.d4rl_random,
        "d4rl_ref_max_score": base.d4rl_expert,
    }


def collect(
    config: CollectConfig,
    dataset_id: str,
    workdir: Path,
    force: bool = False,
    progress: ProgressHook | None = None,
) -> Any:
    """Collects a quality and writes it as a Minari dataset; returns the `MinariDataset`."""
    datasets.check_new_dataset(dataset_id, force)  # before any training
    run = SACRun(workdir, config.env, config.shift, config.seed, config.sac, config.device)
    collected = collect_quality(config, run, progress)
    refs = reference_scores(run.base, run, Path(workdir), config.seed)
    env_spec = run.make_env().spec
    provenance = {
        "quality": config.quality,
        "env": run.base.name,
        "preset": config.env if config.env in PRESETS else None,
        "shift": str(run.spec),
        "collect_config": asdict(config),
        "seed": config.seed,
        **collected.provenance,
        **refs,
        "versions": datasets.versions(),
    }
    info = DatasetInfo(
        env_spec=env_spec,
        eval_env_spec=gymnasium.make(run.base.gym_id).spec,
        ref_min_score=refs["ref_min_score"],
        ref_max_score=refs["ref_max_score"],
        description=_description(config, run),
        provenance=provenance,
        algorithm_name=collected.algorithm,
    )
    return datasets.write_dataset(dataset_id, collected.data, info, force=force)


def _description(config: CollectConfig, run: SACRun) -> str:
    what = {
        "random": "uniform random actions",
        "medium": "a SAC policy at the first checkpoint reaching "
        f"{config.medium_fraction:.3g} of the expert's return",
        "medium-replay": "the SAC replay buffer up to the medium checkpoint",
        "expert": f"the SAC policy after {config.sac.total_steps} steps",
        "medium-expert": "medium and expert data, half each (medium first)",
        "replay": f"the whole SAC replay buffer ({config.sac.total_steps} steps)",
    }[config.quality]
    shift = str(run.spec) or "none (stock dynamics)"
    return (
        f"{config.quality} data of {run.base.gym_id} with shift {shift}: {what}. "
        f"Scored on the stock {run.base.gym_id} (eval_env). Made by dynshift collect."
    )
