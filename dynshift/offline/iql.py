"""IQL (Kostrikov et al., 2022) as its authors ran it on MuJoCo, plus IGDF's TD weights (Eq. 10).

Readable top to bottom: config, networks, one update. The batch a step trains on (and the Q-loss
weight of each row) comes from `dynshift.offline.methods`; IQL itself only sees a weighted batch:

* V: expectile regression of min(Q_target) on the merged batch, unweighted;
* Q: TD regression to r + gamma (1 - done) V(s'), each row's squared error times its weight
  (1 for target rows, alpha * h for kept source rows under IGDF);
* policy: advantage-weighted regression exp(beta * A) * -log pi(a | s), unweighted, with the
  exponentiated advantage clipped at 100 and a cosine-decayed learning rate; behaviour cloning
  is the same update with every weight 1 (beta = 0).

Rewards reach IQL scaled as the original code scales MuJoCo locomotion data (`reward_factor`):
IQL's losses are linear in the reward scale except exp(beta * A), so unscaled Hopper rewards act
as a beta several times larger (docs/offline.md, "Why IQL fell").
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import torch

from dynshift.core.errors import DynshiftError, choices
from dynshift.core.nets import mlp
from dynshift.core.ranges import (
    BATCH,
    COUNT,
    FRACTION,
    LEARNING_RATE,
    OPEN_UNIT,
    SEED,
    WIDTH,
    Range,
    check_ranges,
)

LOG_STD_MAX = 2.0
REWARD_SCALINGS = {
    "returns": "r * reward_multiplier / (max - min episode return of the target data): the "
    "original IQL's MuJoCo scaling, d3rlpy's ReturnBasedRewardScaler",
    "none": "the rewards as recorded",
}


@dataclass(frozen=True)
class IQLConfig:
    """Every IQL hyper-parameter; the defaults are the original code's for MuJoCo locomotion
    (Kostrikov et al.'s `train_offline.py` and d3rlpy's reproduction agree on every one).

    Attributes:
        steps: Gradient steps (also the horizon of the actor's cosine decay).
        batch: Transitions per step.
        gamma: Discount.
        tau: Target Q soft-update rate.
        expectile: V's expectile (0.7).
        beta: Inverse temperature of the advantage weights (3.0).
        max_adv_weight: Clip of exp(beta * A) (100).
        lr: Adam step size of Q, V and the actor.
        hidden: Hidden layers of every network.
        reward_scaling: How rewards are scaled before training (`REWARD_SCALINGS`).
        reward_multiplier: The return range that ``returns`` scaling maps the target's
            episodes onto (1000, the original's).
        log_std_min: Lower clamp of the actor's log-std (-5, the original's and d3rlpy's).
        normalise_states: Whether states are standardised by their mean and std over the
            training data before every network (CORL's `normalize`). Off, as the original and
            d3rlpy run: on one policy's Hopper data the standardised runs fell to the
            behaviour's level where the raw ones did not (docs/offline.md, "Why IQL fell").
        seed: Seeds initialisation and sampling.
    """

    steps: int = 1_000_000
    batch: int = 256
    gamma: float = 0.99
    tau: float = 0.005
    expectile: float = 0.7
    beta: float = 3.0
    max_adv_weight: float = 100.0
    lr: float = 3e-4
    hidden: tuple[int, ...] = (256, 256)
    reward_scaling: str = field(default="returns", metadata={"choices": tuple(REWARD_SCALINGS)})
    reward_multiplier: float = 1000.0
    log_std_min: float = -5.0
    normalise_states: bool = False
    seed: int = field(default=0, metadata={"range": SEED})

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))
        check_ranges(
            self,
            "IQL",
            {
                "steps": COUNT,
                "batch": BATCH,
                "hidden": WIDTH,
                **dict.fromkeys(("gamma", "tau"), FRACTION),
                "expectile": OPEN_UNIT,
                "beta": Range(0, 100),  # exp(beta * A) overflows float32 long before 100
                "seed": SEED,
                "lr": LEARNING_RATE,
                "max_adv_weight": Range(0, 1e6, low_open=True),
                "reward_multiplier": Range(0, 1e6, low_open=True),
                "log_std_min": Range(-20.0, LOG_STD_MAX, high_open=True),
            },
        )
        if self.reward_scaling not in REWARD_SCALINGS:
            raise DynshiftError(
                f"unknown IQL reward_scaling {self.reward_scaling!r}; "
                f"valid: {choices(REWARD_SCALINGS)}"
            )


# What a run record written before these fields existed trained with.
LEGACY_SETTINGS = {"reward_scaling": "none", "log_std_min": -20.0, "normalise_states": True}


def reward_factor(config: IQLConfig, returns: np.ndarray) -> tuple[float, str]:
    """The factor every reward is multiplied by before training, and the rule that gave it,
    from the training data's episode returns (`Transitions.episode_returns`).

    ``returns``: `reward_multiplier` over the spread of the data's episode returns, the
    original's ``normalize`` for locomotion (and d3rlpy's ReturnBasedRewardScaler). Data whose
    episodes all return the same (one HalfCheetah episode, which never terminates, in a small
    target) has no spread to scale by, where the original divides by zero: the factor is then
    1 and the rule says why.
    """
    if config.reward_scaling == "none":
        return 1.0, "none: the rewards as recorded"
    spread = float(returns.max() - returns.min())
    if not spread > 0:
        return 1.0, (
            f"returns, but the target's {len(returns)} episode(s) all return {returns[0]:.6g}: "
            "no spread to scale by, so the rewards as recorded"
        )
    return config.reward_multiplier / spread, (
        f"returns: {config.reward_multiplier:g} / {spread:.6g}, the spread of the target's "
        f"{len(returns)} episode returns"
    )


class TwinQ(torch.nn.Module):
    """Two Q networks; IQL's targets use their minimum."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.q1 = mlp(obs_dim + act_dim, hidden, 1)
        self.q2 = mlp(obs_dim + act_dim, hidden, 1)

    def both(self, s: torch.Tensor, a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        sa = torch.cat([s, a], dim=1)
        return self.q1(sa)[:, 0], self.q2(sa)[:, 0]

    def forward(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return torch.minimum(*self.both(s, a))


class GaussianPolicy(torch.nn.Module):
    """IQL's actor: tanh mean, state-independent log-std; the mean acts at evaluation."""

    def __init__(
        self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], log_std_min: float = -5.0
    ) -> None:
        super().__init__()
        self.net = mlp(obs_dim, hidden, act_dim)
        self.log_std = torch.nn.Parameter(torch.zeros(act_dim))
        self.log_std_min = log_std_min

    def distribution(self, s: torch.Tensor) -> torch.distributions.Normal:
        std = torch.exp(self.log_std.clamp(self.log_std_min, LOG_STD_MAX))
        return torch.distributions.Normal(torch.tanh(self.net(s)), std)

    @torch.inference_mode()
    def act(self, s: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(s))


def expectile_loss(diff: torch.Tensor, expectile: float) -> torch.Tensor:
    weight = torch.where(diff > 0, expectile, 1.0 - expectile)
    return (weight * diff**2).mean()


class IQL:
    """The networks, optimisers and one `update` on a weighted batch.

    With `cloning`, the actor's update weighs every row 1 (behaviour cloning) and the critics
    do not train (the policy never reads them); in a stack with IQL runs they do, unused.
    """

    def __init__(
        self, config: IQLConfig, obs_dim: int, act_dim: int, cloning: bool = False
    ) -> None:
        torch.manual_seed(config.seed)
        self.config, self.cloning = config, cloning
        self.q = TwinQ(obs_dim, act_dim, config.hidden)
        self.q_target = copy.deepcopy(self.q).requires_grad_(False)
        self.v = mlp(obs_dim, config.hidden, 1)
        self.actor = GaussianPolicy(obs_dim, act_dim, config.hidden, config.log_std_min)
        self.q_opt = torch.optim.Adam(self.q.parameters(), lr=config.lr)
        self.v_opt = torch.optim.Adam(self.v.parameters(), lr=config.lr)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=config.lr)
        self.actor_lr = torch.optim.lr_scheduler.CosineAnnealingLR(self.actor_opt, config.steps)

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """One IQL step. `batch` has s, a, r, s_next, done and weight (the Q-loss weights)."""
        cfg = self.config
        s, a, s_next = batch["s"], batch["a"], batch["s_next"]
        if self.cloning:
            return {"actor_loss": self._actor_step(s, a, torch.ones(len(s)))}
        with torch.no_grad():
            target_q = self.q_target(s, a)
            next_v = self.v(s_next)[:, 0]
            td_target = batch["r"] + cfg.gamma * (1.0 - batch["done"]) * next_v
        # V: expectile of the target Q, merged batch, unweighted.
        adv = target_q - self.v(s)[:, 0]
        v_loss = expectile_loss(adv, cfg.expectile)
        self.v_opt.zero_grad(set_to_none=True)
        v_loss.backward()
        self.v_opt.step()
        # Q: TD regression, each row weighted (IGDF: alpha * h on kept source rows).
        q1, q2 = self.q.both(s, a)
        weight = batch["weight"]
        q_loss = 0.5 * (
            (weight * (q1 - td_target) ** 2).mean() + (weight * (q2 - td_target) ** 2).mean()
        )
        self.q_opt.zero_grad(set_to_none=True)
        q_loss.backward()
        self.q_opt.step()
        with torch.no_grad():
            for p, p_target in zip(self.q.parameters(), self.q_target.parameters(), strict=True):
                p_target.lerp_(p, cfg.tau)
        # Policy: advantage-weighted regression, merged batch, unweighted, its advantage under
        # the V just updated (the original's order and d3rlpy's).
        with torch.no_grad():
            adv = target_q - self.v(s)[:, 0]
        exp_adv = torch.exp(cfg.beta * adv).clamp(max=cfg.max_adv_weight)
        actor_loss = self._actor_step(s, a, exp_adv)
        return {"q_loss": q_loss.item(), "v_loss": v_loss.item(), "actor_loss": actor_loss}

    def _actor_step(self, s: torch.Tensor, a: torch.Tensor, weights: torch.Tensor) -> float:
        """Advantage-weighted regression of the actor on the batch's actions; its loss."""
        log_prob = self.actor.distribution(s).log_prob(a).sum(dim=1)
        actor_loss = (weights * -log_prob).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        self.actor_lr.step()
        return actor_loss.item()
