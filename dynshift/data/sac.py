"""Resumable SB3 SAC runs: one run per (env, shift, seed, SAC config) serves every quality.

The run lives in a folder of the workdir and advances in chunks of `eval_every` steps. Every
chunk, in a fresh process or not, starts the same way: load the last committed checkpoint and
replay buffer from disk, seed every generator with (seed, chunk), reset the env. A run killed at
any point and started again therefore repeats exactly what the uninterrupted run does. The price
is that an episode running at a chunk boundary is cut there (recorded as a timeout, never a
terminal), once per `eval_every` steps. `run.json` is written last, atomically: it is the commit
point, and files of an uncommitted chunk are simply overwritten.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import gymnasium
import numpy as np
from gymnasium.spaces import Box

from dynshift.core.errors import DynshiftError
from dynshift.core.files import (
    MARKER,
    atomic_copy,
    atomic_file,
    atomic_write_text,
    exclusive_lock,
    read_marker,
    write_marker,
)
from dynshift.core.overrides import with_settings
from dynshift.core.ranges import BATCH, COUNT, FRACTION, MAX_COUNT, WIDTH, Range, check_ranges
from dynshift.core.threads import GOVERNOR
from dynshift.core.transitions import Transitions
from dynshift.data.rollouts import Policy, episode_returns
from dynshift.data.sim_state import SimStates, StateRecorder
from dynshift.envs.build import make_env, resolve
from dynshift.envs.presets import PRESETS

if TYPE_CHECKING:
    from stable_baselines3 import SAC
    from stable_baselines3.common.buffers import ReplayBuffer

RUN_KIND = "sac-run"  # the marker of a run folder (`dynshift.core.files.write_marker`)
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
        counts = ("total_steps", "train_freq", "gradient_steps", "eval_every", "eval_episodes")
        check_ranges(
            self,
            "SAC",
            {
                **dict.fromkeys(counts, COUNT),
                "batch_size": BATCH,
                "net_arch": WIDTH,
                "learning_starts": Range(0, MAX_COUNT),
                **dict.fromkeys(("learning_rate", "tau", "gamma"), FRACTION),
            },
        )

    def sb3_kwargs(self) -> dict[str, Any]:
        """SB3's `SAC` keyword arguments; the buffer holds the whole run (no wrap-around)."""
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


# --- the SAC run --------------------------------------------------------------------------


@dataclass
class RunState:
    """What `run.json` commits: the steps done and every checkpoint's evaluation."""

    steps: int = 0
    evals: list[dict[str, float]] = field(default_factory=list)
    warm_from: int | None = None  # the step of a warm restart (`SACRun.warm_start`), if any
    extended_from: str | None = None  # the shorter finished run this one continues, if any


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
        """The replay buffer as plain arrays (`.npz`, read with ``allow_pickle=False``)."""
        return self.folder / f"replay_{step}.npz"

    def states_file(self, step: int) -> Path:
        """The simulator states of the buffer's transitions: (steps, 2, state_size) float64."""
        return self.folder / f"states_{step}.npy"

    def load_state(self) -> RunState:
        """What the last committed chunk recorded (nothing yet: a fresh state).

        Raises:
            DynshiftError: for a run folder dynshift did not make (no marker), or one an older
                dynshift wrote with a pickled replay buffer: neither is loaded.
        """
        path = self.folder / "run.json"
        if not path.exists():
            return RunState()
        if read_marker(self.folder) != RUN_KIND:
            raise DynshiftError(
                f"{self.folder} has no dynshift marker ({MARKER} of kind {RUN_KIND}): it is "
                "not a SAC run dynshift made, so its checkpoints are not loaded; remove it "
                "or use another --workdir"
            )
        data = json.loads(path.read_text())
        state = RunState(
            data["steps"], data["evals"], data.get("warm_from"), data.get("extended_from")
        )
        if state.steps and not self.buffer(state.steps).exists():
            raise DynshiftError(
                f"{self.folder}: no replay buffer {self.buffer(state.steps).name} (a run an "
                "older dynshift pickled, or an incomplete folder); remove it to train again"
            )
        return state

    def _commit(self, state: RunState) -> None:
        record = {**self.identity, "steps": state.steps, "evals": state.evals}
        if state.warm_from is not None:
            record["warm_from"] = state.warm_from
        if state.extended_from is not None:
            record["extended_from"] = state.extended_from
        atomic_write_text(self.folder / "run.json", json.dumps(record, indent=2) + "\n")

    def shorter_run(self) -> SACRun | None:
        """The longest finished run in the workdir that differs from this one only by a
        smaller `total_steps` (a multiple of `eval_every`), or None.

        The step size is constant and the buffer never wraps, so the budget changes nothing
        before its end: such a run's steps are this run's first ones, chunk for chunk.
        """
        best: SACRun | None = None
        prefix = self.folder.name.rsplit("-", 1)[0]
        for path in self.folder.parent.glob(f"{prefix}-*/run.json"):
            total = json.loads(path.read_text()).get("sac", {}).get("total_steps")
            if not isinstance(total, int) or not 0 < total < self.sac.total_steps:
                continue
            if total % self.sac.eval_every:
                continue  # its last chunk was short: this run's chunks would differ there
            sac = replace(self.sac, total_steps=total)
            other = SACRun(self.folder.parent, self.env_name, self.shift, self.seed, sac)
            if other.folder != path.parent or other.load_state().steps != total:
                continue  # other settings, or not finished
            if best is None or total > best.sac.total_steps:
                best = other
        return best

    def _continue_shorter(self) -> RunState | None:
        """Begins this run from the end of `shorter_run()`, if there is one: its checkpoints,
        its buffer (in this run's larger one) and its states, so the run goes on exactly as a
        run of this budget from the start would."""
        shorter = self.shorter_run()
        if shorter is None:
            return None
        before = shorter.load_state()
        write_marker(self.folder, RUN_KIND, manifest=False)
        for path in (shorter.folder / "checkpoints").glob("step_*.zip"):
            atomic_copy(path, self.folder / "checkpoints" / path.name)
        arrays = _read_buffer(shorter.buffer(before.steps))
        rows = len(arrays["observations"]) if arrays["full"] else int(arrays["pos"])
        for name in BUFFER_ARRAYS:
            grown = np.zeros((self.sac.total_steps, *arrays[name].shape[1:]), arrays[name].dtype)
            grown[:rows] = arrays[name][:rows]
            arrays[name] = grown
        arrays["pos"], arrays["full"] = np.asarray(rows, np.int64), np.asarray(False)
        atomic_file(self.buffer(before.steps), lambda tmp: _write_arrays(tmp, arrays))
        if shorter.states_file(before.steps).exists():
            atomic_copy(shorter.states_file(before.steps), self.states_file(before.steps))
        evals = [dict(e) for e in before.evals]
        state = RunState(before.steps, evals, before.warm_from, shorter.folder.name)
        self._commit(state)
        return state

    def warm_start(self, checkpoint: Path, evals: list[dict[str, float]]) -> RunState:
        """Begins this run again from a landed actor-critic checkpoint (an SB3 checkpoint
        without its replay buffer): the way back when the work folder is lost.

        The buffer starts empty and the next `learning_starts` steps refill it with random
        actions before the updates resume, as the run's own start did; the run records the
        step it was warm-restarted at, and its buffer no longer holds the run's history
        (`replay` refuses it). docs/benchmarks.md measures what the restart costs in return.
        """
        if self.load_state().steps:
            raise DynshiftError(f"{self.folder} holds this run already; it resumes from there")
        step = int(evals[-1]["step"])
        write_marker(self.folder, RUN_KIND, manifest=False)
        atomic_copy(checkpoint, self.checkpoint(step))
        model = self._load(step, self.make_env(), "cpu")  # refuses a checkpoint with pickles
        assert model.replay_buffer is not None
        _save_buffer(model.replay_buffer, self.buffer(step))  # empty
        state = RunState(step, [dict(e) for e in evals], warm_from=step)
        self._commit(state)
        return state

    def make_env(self) -> gymnasium.Env:
        """The run's training env (the shifted one), with Gymnasium's standard wrappers."""
        return make_env(self.env_name, shift=self.shift or None)

    # training
    def train(self, progress: ProgressHook | None = None, until: int | None = None) -> RunState:
        """Trains until `total_steps` (or `until`, a step on the way), resuming from the last
        committed chunk.

        `until` stops the run on its own schedule (the buffer and settings of the whole run),
        so the same call with a later `until` continues it to the same end as one call.
        One process at a time per run folder: another one asking for the same run waits, then
        resumes from (or returns) what the first committed.

        Raises:
            DynshiftError: for an `until` that is not a multiple of `eval_every` in
                1..`total_steps` (a run stops only where it commits).
        """
        stop = self.sac.total_steps if until is None else until
        every = self.sac.eval_every
        if not 0 < stop <= self.sac.total_steps or (stop % every and stop != self.sac.total_steps):
            raise DynshiftError(
                f"a SAC run stops at a multiple of eval_every ({every}) in "
                f"1..{self.sac.total_steps}, not {stop}"
            )
        with exclusive_lock(self.folder / "train.lock"):
            return self._train(progress, stop)

    def _train(self, progress: ProgressHook | None, stop: int) -> RunState:
        from stable_baselines3 import SAC
        from stable_baselines3.common.logger import Logger

        state = self.load_state()
        if not state.steps:
            state = self._continue_shorter() or state
        log = _logger(self.folder)
        if not state.steps:
            write_marker(self.folder, RUN_KIND, manifest=False)  # it fills chunk by chunk
        if state.steps:
            log.info("resuming from step %d", state.steps)
        while state.steps < stop:
            chunk = len(state.evals)
            env = StateRecorder(self.make_env())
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
                model = self._load(state.steps, env)
                assert model.replay_buffer is not None
                _restore_buffer(model.replay_buffer, _read_buffer(self.buffer(state.steps)))
                # a warm restart's buffer holds fewer steps than the run has done: random
                # actions refill it to learning_starts first (a plain resume changes nothing)
                missing = self.sac.learning_starts - model.replay_buffer.pos
                model.learning_starts = state.steps + max(0, missing)
            # A logger with no outputs: SB3's default makes an empty SB3-<time> folder in the
            # system temp dir on every learn() call.
            model.set_logger(Logger(folder=None, output_formats=[]))
            model.set_random_seed(self.seed * 100_003 + chunk)
            steps = min(self.sac.eval_every, self.sac.total_steps - state.steps)
            start = time.perf_counter()
            callback = _ProgressCallback(progress, self.sac.total_steps, state)
            GOVERNOR.start()
            model.learn(steps, reset_num_timesteps=state.steps == 0, callback=callback)
            elapsed = time.perf_counter() - start
            assert model.replay_buffer is not None
            _cut_running_episode(model.replay_buffer)
            mean, std = self.evaluate(model, chunk)
            step = int(model.num_timesteps)
            _check_finite(model, mean, step, state.steps, self.folder)
            self._save(model, step)
            self._save_states(env.states(), state.steps, step)
            previous = state.steps
            evals = [*state.evals, {"step": step, "return": mean, "std": std}]
            state = RunState(step, evals, state.warm_from, state.extended_from)
            self._commit(state)
            if previous:
                self.buffer(previous).unlink(missing_ok=True)
                self.states_file(previous).unlink(missing_ok=True)
            log.info("step %d eval %.2f +- %.2f, %.1f steps/s", step, mean, std, steps / elapsed)
            if progress:
                progress(step, self.sac.total_steps, mean)
            env.close()
        return state

    def evaluate(self, model: SAC, chunk: int) -> tuple[float, float]:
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

    def _save(self, model: SAC, step: int) -> None:
        """Writes the chunk's checkpoint and buffer atomically (committed later by run.json)."""
        atomic_file(self.checkpoint(step), model.save)
        assert model.replay_buffer is not None
        _save_buffer(model.replay_buffer, self.buffer(step))

    def _save_states(self, new: SimStates, previous: int, step: int) -> None:
        """Appends a chunk's states to the run's; a run begun before states were recorded
        (no file for `previous`) stays without them."""
        chunk = np.stack([new.before, new.after], axis=1)
        if len(chunk) != step - previous:
            return  # not one state per buffered step: record nothing rather than misalign
        if previous:
            if not self.states_file(previous).exists():
                return
            chunk = np.concatenate([np.load(self.states_file(previous)), chunk])

        def write(path: Path) -> None:
            with path.open("wb") as f:  # a file object: np.save would append ".npy" to a name
                np.save(f, chunk)

        atomic_file(self.states_file(step), write)

    def has_states(self) -> bool:
        """Whether every committed step has its simulator state (true for a fresh run)."""
        steps = self.load_state().steps
        return steps == 0 or self.states_file(steps).exists()

    def replay_states(self, end: int) -> SimStates | None:
        """The states of the first `end` buffered transitions; None for a run without them."""
        path = self.states_file(self.load_state().steps)
        if not path.exists():
            return None
        states = np.load(path, mmap_mode="r")[:end]
        return SimStates(np.array(states[:, 0]), np.array(states[:, 1]))

    def load_policy(self, step: int) -> NumpyActor:
        """The actor of the checkpoint at `step`, in NumPy."""
        self.load_state()  # refuses a folder dynshift did not make
        return NumpyActor.from_sac(self._load(step, None, "cpu"))

    def replay(self, end: int) -> Transitions:
        """The first `end` transitions the run experienced, from its final replay buffer."""
        state = self.load_state()
        if state.warm_from is not None:
            raise DynshiftError(
                f"{self.folder} was warm-restarted at step {state.warm_from}: its buffer lacks "
                "the run's first steps, so it records no replay dataset"
            )
        arrays = _read_buffer(self.buffer(state.steps))
        return _buffer_transitions(arrays, cast(Box, self.make_env().action_space), end)

    def _load(self, step: int, env: gymnasium.Env | None, device: str | None = None) -> SAC:
        """The checkpoint at `step`, loaded without unpickling anything.

        SB3 stores a few Python objects in a checkpoint's ``data`` with cloudpickle (spaces,
        classes, schedules); they are rebuilt here from the run's own settings and passed as
        `custom_objects`, so SB3 never unpickles them, and it reads the tensors with
        ``weights_only=True``. A checkpoint holding any other pickled object is refused.
        """
        from stable_baselines3 import SAC

        path = self.checkpoint(step)
        spaces = env if env is not None else self.make_env()
        objects = _checkpoint_objects(self.sac, spaces.observation_space, spaces.action_space)
        unknown = sorted(_pickled_keys(path) - objects.keys())
        if unknown:
            raise DynshiftError(
                f"{path} holds pickled objects dynshift does not rebuild ({', '.join(unknown)}); "
                "refusing to load it"
            )
        return SAC.load(path, env=env, device=device or self.device, custom_objects=objects)


def _logger(folder: Path) -> logging.Logger:
    folder.mkdir(parents=True, exist_ok=True)
    log = logging.getLogger(f"dynshift.collect.{folder}")
    if not log.handlers:
        handler = logging.FileHandler(folder / "log.txt")
        handler.setFormatter(logging.Formatter("%(asctime)s %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
    return log


def _check_finite(model: SAC, mean: float, step: int, last: int, folder: Path) -> None:
    """Stops a run whose weights or evaluation turned non-finite, before that chunk is saved:
    the last committed chunk stays the run's last good one."""
    import torch

    weights: list[torch.Tensor] = list(model.policy.parameters())
    entropy = getattr(model, "log_ent_coef", None)  # None for a fixed entropy coefficient
    if entropy is not None:
        weights.append(entropy)
    if math.isfinite(mean) and all(bool(torch.isfinite(w).all()) for w in weights):
        return
    kept = f"its chunk of step {last} is kept" if last else "nothing committed yet"
    raise DynshiftError(
        f"SAC run {folder.name}: its weights or evaluation turned non-finite by step {step} "
        f"({kept}); lower learning_rate or check the env's rewards"
    )


def _cut_running_episode(buffer: ReplayBuffer) -> None:
    """Marks the last stored step as a time-limit end: the next chunk starts a new episode."""
    last = buffer.pos - 1 if buffer.pos > 0 else buffer.buffer_size - 1
    if not buffer.dones[last, 0]:
        buffer.dones[last, 0] = 1.0
        buffer.timeouts[last, 0] = 1.0


# --- checkpoints and buffers without pickle -------------------------------------------------

BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def _checkpoint_objects(sac: SACConfig, observation_space: Any, action_space: Any) -> dict:
    """Every object SB3 2.x pickles into a SAC checkpoint, rebuilt from the settings.

    The episode bookkeeping (`_last_obs`, the info buffers) is set to None: each chunk starts
    from a reset env anyway (`set_env` discards the last observation) and SB3 recreates the
    buffers.
    """
    from stable_baselines3.common.buffers import ReplayBuffer
    from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit
    from stable_baselines3.common.utils import FloatSchedule
    from stable_baselines3.sac.policies import SACPolicy

    return {
        "policy_class": SACPolicy,
        "observation_space": observation_space,
        "action_space": action_space,
        "replay_buffer_class": ReplayBuffer,
        "train_freq": TrainFreq(sac.train_freq, TrainFrequencyUnit.STEP),
        "lr_schedule": FloatSchedule(sac.learning_rate),
        "buffer_size": sac.total_steps,  # a continued shorter run's checkpoint holds its own
        "_last_obs": None,
        "_last_original_obs": None,
        "_last_episode_starts": None,
        "ep_info_buffer": None,
        "ep_success_buffer": None,
    }


def _pickled_keys(checkpoint: Path) -> set[str]:
    """The entries of an SB3 checkpoint's ``data`` that SB3 would unpickle."""
    import zipfile

    try:
        with zipfile.ZipFile(checkpoint) as archive:
            data = json.loads(archive.read("data"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise DynshiftError(f"cannot read SAC checkpoint {checkpoint}: {exc}") from None
    return {k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v}


def _save_buffer(buffer: ReplayBuffer, path: Path) -> None:
    """The buffer's arrays and position as an `.npz` (no pickle), atomically."""

    arrays = {name: getattr(buffer, name) for name in BUFFER_ARRAYS}
    arrays |= {"pos": np.int64(buffer.pos), "full": np.bool_(buffer.full)}
    atomic_file(path, lambda tmp: _write_arrays(tmp, arrays))


def _write_arrays(tmp: Path, arrays: dict[str, Any]) -> None:
    with tmp.open("wb") as f:  # a file object: np.savez would append ".npz" to a name
        np.savez(f, **arrays)


def _read_buffer(path: Path) -> dict[str, np.ndarray]:
    """A saved buffer's arrays (``allow_pickle=False``: an object array is refused)."""
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {name: f[name] for name in (*BUFFER_ARRAYS, "pos", "full")}
    except (OSError, KeyError, ValueError) as exc:
        raise DynshiftError(f"cannot read replay buffer {path}: {exc}") from None
    return arrays


def _restore_buffer(buffer: ReplayBuffer, arrays: dict[str, np.ndarray]) -> None:
    """Fills SB3's freshly allocated buffer with the saved arrays, checked for layout."""
    for name in BUFFER_ARRAYS:
        have = getattr(buffer, name)
        if arrays[name].shape != have.shape or arrays[name].dtype != have.dtype:
            raise DynshiftError(
                f"saved replay buffer {name} is {arrays[name].dtype}{arrays[name].shape}, "
                f"the run's is {have.dtype}{have.shape}"
            )
        have[...] = arrays[name]
    buffer.pos, buffer.full = int(arrays["pos"]), bool(arrays["full"])


def _buffer_transitions(buffer: dict[str, np.ndarray], space: Box, end: int) -> Transitions:
    dones = buffer["dones"][:end, 0].astype(bool)
    timeouts = buffer["timeouts"][:end, 0].astype(bool) & dones
    low, high = space.low, space.high
    actions = low + 0.5 * (buffer["actions"][:end, 0] + 1.0) * (high - low)  # SAC: [-1, 1]
    data = Transitions(
        buffer["observations"][:end, 0].astype(np.float64),
        actions.astype(np.float32),
        buffer["rewards"][:end, 0].astype(np.float64),
        buffer["next_observations"][:end, 0].astype(np.float64),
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
                GOVERNOR.tick()
                if hook and self.num_timesteps % 200 == 0:
                    hook(self.num_timesteps, total, last)
                return True

        return Callback()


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
    def from_sac(cls, model: SAC) -> NumpyActor:
        """Copies the actor's weights out of an SB3 SAC model."""
        import torch

        actor = model.policy.actor
        linear = [m for m in actor.latent_pi if isinstance(m, torch.nn.Linear)]

        def wb(m: Any) -> tuple[np.ndarray, np.ndarray]:  # SB3 types mu as a Module
            return m.weight.detach().cpu().numpy().T.copy(), m.bias.detach().cpu().numpy().copy()

        space = cast(Box, model.action_space)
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
    """The actor's stochastic policy, its noise drawn from a generator seeded by `seed`."""
    rng = np.random.default_rng(seed)
    return lambda obs: actor(obs, rng)
