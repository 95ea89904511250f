"""The scorer protocol and the one training loop, batched scoring and save/load they share."""

from __future__ import annotations

import json
import time
from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar, Protocol

import numpy as np
import torch

from dynshift.core.errors import DynshiftError
from dynshift.core.files import atomic_dir
from dynshift.core.nets import Normaliser, as_tensor, seeded_generator, torch_threads
from dynshift.core.ranges import BATCH, COUNT, LEARNING_RATE, SEED, THREADS, WIDTH
from dynshift.core.threads import GOVERNOR
from dynshift.core.transitions import Transitions


@dataclass(frozen=True)
class FitReport:
    """What training a scorer measured.

    Attributes:
        losses: Training loss every 100 updates.
        seconds: Wall time of the fit.
        metrics: Scorer-specific held-out figures (I_NCE for IGDF, accuracies for DARA).
    """

    losses: tuple[float, ...] = ()
    seconds: float = 0.0
    metrics: dict[str, float] = field(default_factory=dict)


class Scorer(Protocol):
    """Scores transitions by how well they follow the target dynamics (higher is closer).

    Attributes:
        name: The registry name the scorer was made under.
        held_out: Target transitions kept out of training (None when all were used); the
            filter scores these to compare target and source scores honestly.
    """

    name: str
    held_out: Transitions | None

    def fit(self, target: Transitions, source: Transitions) -> FitReport:
        """Trains on target transitions (positives) against source transitions."""
        ...

    def score(self, data: Transitions) -> np.ndarray:
        """One float per transition."""
        ...

    def save(self, path: Path) -> None:
        """config.json (settings, sizes, metrics) and every network's tensors by name."""
        ...

    def config_dict(self) -> dict[str, Any]:
        """Every setting, for provenance."""
        ...


def target_rows(target: Transitions, holdout: float, gen: torch.Generator) -> dict[str, Any]:
    """The target's (s, a, s') tensors to train on, and the `holdout` fraction kept aside.

    The held-out rows (None for fewer than 10 transitions) give the report target scores the
    scorer never trained on.
    """
    order = torch.randperm(len(target), generator=gen).numpy()
    n_hold = round(holdout * len(target)) if len(target) >= 10 else 0
    hold, train = order[:n_hold], order[n_hold:]
    return {
        "s": as_tensor(target.observations[train]),
        "a": as_tensor(target.actions[train]),
        "s_next": as_tensor(target.next_observations[train]),
        "held_out": target.take(hold) if n_hold else None,
    }


def check_data(target: Transitions, source: Transitions) -> None:
    """Clear errors for the inputs a scorer cannot learn from."""
    for name, data in (("target", target), ("source", source)):
        if len(data) == 0:
            raise DynshiftError(f"the {name} dataset is empty")
        for field_name in ("observations", "actions", "next_observations", "rewards"):
            if not np.isfinite(getattr(data, field_name)).all():
                raise DynshiftError(f"the {name} dataset has NaN or inf in {field_name}")
    if target.observations.shape[1] != source.observations.shape[1]:
        raise DynshiftError(
            f"observation sizes differ: target {target.observations.shape[1]}, "
            f"source {source.observations.shape[1]}"
        )
    if target.actions.shape[1] != source.actions.shape[1]:
        raise DynshiftError(
            f"action sizes differ: target {target.actions.shape[1]}, "
            f"source {source.actions.shape[1]}"
        )


# The settings every torch scorer has, with their valid ranges (`dynshift.core.ranges`).
LR_SCHEDULES = ("constant", "cosine")


def check_lr_schedule(value: str) -> None:
    """One line for a learning-rate schedule that is not one of `LR_SCHEDULES`."""
    if value not in LR_SCHEDULES:
        raise DynshiftError(f"unknown lr_schedule {value!r}; valid: {', '.join(LR_SCHEDULES)}")


SCORER_RANGES = {
    "updates": COUNT,
    "hidden": WIDTH,
    **dict.fromkeys(("batch", "score_batch"), BATCH),
    "train_threads": THREADS,
    "lr": LEARNING_RATE,
    "seed": SEED,
}


def write_model(path: Path, config: dict[str, Any], tensors: dict[str, torch.Tensor]) -> None:
    """A scorer folder: config.json and the weights as plain tensors, written atomically.

    The caller checked `path` (`check_replaceable`) before training: it is new, empty or a
    scorer folder dynshift wrote.
    """

    def fill(folder: Path) -> None:
        folder.mkdir(parents=True)
        (folder / "config.json").write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
        plain = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
        torch.save(plain, folder / "weights.pt")

    atomic_dir(path, fill, replace=True, kind="scorer")


def read_config(path: Path) -> dict[str, Any]:
    """The config.json of a scorer folder, or a one-line error."""
    try:
        return json.loads((Path(path) / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise DynshiftError(f"cannot read a scorer from {path}: {exc}") from None


def read_tensors(path: Path) -> dict[str, torch.Tensor]:
    """Loads tensors only: `weights_only` refuses anything that is not plain data."""
    return torch.load(path / "weights.pt", map_location="cpu", weights_only=True)


def _prefixed(tensors: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    """The entries of one network in a flat state dict saved as ``<prefix>.<name>``."""
    start = len(prefix) + 1
    return {k[start:]: v for k, v in tensors.items() if k.startswith(prefix + ".")}


class TorchScorer(ABC):
    """A trained scorer: networks over normalised states, fitted by one shared loop.

    A subclass gives its networks (`make_networks`), the tensors an update draws from
    (`training_data`), one update's loss (`loss`), the score of a block of rows (`score_rows`)
    and optionally held-out metrics (`after_fit`) and its optimiser. Training, batched scoring
    and saving/loading as plain tensors live here, once.

    Its config must have `seed`, `lr`, `updates`, `score_batch` and `train_threads`, and may
    have `lr_schedule` ("constant" or "cosine": the step size decays to 0 over the updates).
    """

    name: str
    config_class: ClassVar[type]

    def __init__(self, config: Any, obs_dim: int | None = None, act_dim: int | None = None) -> None:
        self.config = config
        self.nets: dict[str, torch.nn.Module] = {}
        self.norm: Normaliser | None = None
        self.metrics: dict[str, float] = {}
        self.held_out: Transitions | None = None
        if obs_dim is not None and act_dim is not None:
            self._build(obs_dim, act_dim)

    # what a subclass defines ---------------------------------------------------------------

    @abstractmethod
    def make_networks(self, obs_dim: int, act_dim: int) -> dict[str, torch.nn.Module]:
        """The networks by name (the name prefixes their tensors in weights.pt)."""

    @abstractmethod
    def training_data(self, target: Transitions, source: Transitions, gen: torch.Generator) -> Any:
        """What `loss` draws its batches from (tensors, a hold-out split)."""

    @abstractmethod
    def loss(self, data: Any, gen: torch.Generator) -> torch.Tensor:
        """The loss of one update, its batch drawn from `data` with `gen`."""

    @abstractmethod
    def score_rows(self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor) -> torch.Tensor:
        """The scores of a block of rows (unnormalised states)."""

    def after_fit(self, data: Any, source: Transitions) -> dict[str, float]:
        """Held-out metrics once training ends (none by default)."""
        return {}

    def optimiser(self, params: list[torch.nn.Parameter]) -> torch.optim.Optimizer:
        return torch.optim.Adam(params, lr=self.config.lr)

    def extra_tensors(self) -> dict[str, torch.Tensor]:
        """Fitted tensors beside the networks and the normaliser (none by default)."""
        return {}

    def load_extra(self, tensors: dict[str, torch.Tensor]) -> None:
        """Restores what `extra_tensors` saved (nothing by default)."""
        del tensors

    # shared --------------------------------------------------------------------------------

    def _build(self, obs_dim: int, act_dim: int) -> None:
        torch.manual_seed(self.config.seed)
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.nets = self.make_networks(obs_dim, act_dim)

    def _set_norm(self, norm: Normaliser) -> None:
        self.norm = norm
        self._mean, self._std = as_tensor(norm.mean), as_tensor(norm.std)

    def normalise(self, s: torch.Tensor) -> torch.Tensor:
        return (s - self._mean) / self._std

    def fit(self, target: Transitions, source: Transitions) -> FitReport:
        """Builds fresh networks and trains them for `config.updates` updates."""
        check_data(target, source)
        with torch_threads(self.config.train_threads):
            start = time.perf_counter()
            self._build(target.observations.shape[1], target.actions.shape[1])
            self._set_norm(Normaliser.fit(target.observations, source.observations))
            gen = seeded_generator(self.config.seed)
            data = self.training_data(target, source, gen)
            params = [p for net in self.nets.values() for p in net.parameters()]
            optimiser = self.optimiser(params)
            decay = None  # a config's lr_schedule = "cosine": lr decays to 0 over the updates
            if getattr(self.config, "lr_schedule", "constant") == "cosine":
                decay = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, self.config.updates)
            losses = []
            for update in range(self.config.updates):
                loss = self.loss(data, gen)
                optimiser.zero_grad(set_to_none=True)
                loss.backward()
                optimiser.step()
                if decay is not None:
                    decay.step()
                if update % 100 == 0:
                    losses.append(loss.item())
            self.metrics = self.after_fit(data, source)
            return FitReport(tuple(losses), time.perf_counter() - start, dict(self.metrics))

    @torch.inference_mode()
    def score(self, data: Transitions) -> np.ndarray:
        """Scores in blocks of `config.score_batch` rows (activations stay in cache)."""
        if not self.nets:
            raise DynshiftError("the scorer is not trained; fit it or load a saved one")
        out = np.empty(len(data), dtype=np.float64)
        step = self.config.score_batch
        GOVERNOR.start()
        for lo in range(0, len(data), step):
            GOVERNOR.tick()
            hi = min(lo + step, len(data))
            out[lo:hi] = self.score_rows(
                as_tensor(data.observations[lo:hi]),
                as_tensor(data.actions[lo:hi]),
                as_tensor(data.next_observations[lo:hi]),
            ).numpy()
        return out

    def config_dict(self) -> dict[str, Any]:
        return {"scorer": self.name, **asdict(self.config)}

    def save(self, path: Path) -> None:
        if self.norm is None:
            raise DynshiftError("the scorer is not trained; nothing to save")
        tensors = {
            f"{name}.{k}": v for name, net in self.nets.items() for k, v in net.state_dict().items()
        }
        tensors |= self.norm.tensors() | self.extra_tensors()
        config = {
            **self.config_dict(),
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "metrics": self.metrics,
        }
        write_model(Path(path), config, tensors)

    @classmethod
    def load(cls, path: Path) -> TorchScorer:
        """A scorer saved by `save`: its config, networks and normaliser."""
        raw = read_config(path)
        names = {f.name for f in fields(cls.config_class)}
        config = cls.config_class(**{k: v for k, v in raw.items() if k in names})
        scorer = cls(config, raw["obs_dim"], raw["act_dim"])
        tensors = read_tensors(Path(path))
        for name, net in scorer.nets.items():
            net.load_state_dict(_prefixed(tensors, name))
        scorer._set_norm(Normaliser.from_tensors(tensors))
        scorer.load_extra(tensors)
        scorer.metrics = raw.get("metrics", {})
        scorer.name = str(raw.get("scorer", scorer.name))  # the entry it was made from
        return scorer
