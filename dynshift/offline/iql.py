"""IQL (Kostrikov et al., 2022) with CORL's defaults, plus the IGDF TD weighting (Eq. 10).

Readable top to bottom: config, networks, one update. The batch a step trains on (and the Q-loss
weight of each row) comes from `dynshift.offline.methods`; IQL itself only sees a weighted batch:

* V: expectile regression of min(Q_target) on the merged batch, unweighted;
* Q: TD regression to r + gamma (1 - done) V(s'), each row's squared error times its weight
  (1 for target rows, alpha * h for kept source rows under IGDF);
* policy: advantage-weighted regression exp(beta * A) * -log pi(a | s), unweighted, with the
  exponentiated advantage clipped at 100 and a cosine-decayed learning rate.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import torch

from dynshift.core.nets import mlp
from dynshift.core.ranges import (
    AT_LEAST_ONE,
    FRACTION,
    NON_NEGATIVE,
    OPEN_UNIT,
    POSITIVE,
    SEED,
    check_ranges,
)


@dataclass(frozen=True)
class IQLConfig:
    """Every IQL hyper-parameter (CORL's MuJoCo defaults).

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
    seed: int = field(default=0, metadata={"range": SEED})

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))
        check_ranges(
            self,
            "IQL",
            {
                **dict.fromkeys(("steps", "batch", "hidden"), AT_LEAST_ONE),
                **dict.fromkeys(("gamma", "tau"), FRACTION),
                "expectile": OPEN_UNIT,
                **dict.fromkeys(("beta", "seed"), NON_NEGATIVE),
                **dict.fromkeys(("max_adv_weight", "lr"), POSITIVE),
            },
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
    """CORL's IQL actor: tanh mean, state-independent log-std; the mean acts at evaluation."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp(obs_dim, hidden, act_dim)
        self.log_std = torch.nn.Parameter(torch.zeros(act_dim))

    def distribution(self, s: torch.Tensor) -> torch.distributions.Normal:
        std = torch.exp(self.log_std.clamp(-20.0, 2.0))
        return torch.distributions.Normal(torch.tanh(self.net(s)), std)

    @torch.inference_mode()
    def act(self, s: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(s))


def expectile_loss(diff: torch.Tensor, expectile: float) -> torch.Tensor:
    weight = torch.where(diff > 0, expectile, 1.0 - expectile)
    return (weight * diff**2).mean()


class IQL:
    """The networks, optimisers and one `update` on a weighted batch."""

    def __init__(self, config: IQLConfig, obs_dim: int, act_dim: int) -> None:
        torch.manual_seed(config.seed)
        self.config = config
        self.q = TwinQ(obs_dim, act_dim, config.hidden)
        self.q_target = copy.deepcopy(self.q).requires_grad_(False)
        self.v = mlp(obs_dim, config.hidden, 1)
        self.actor = GaussianPolicy(obs_dim, act_dim, config.hidden)
        self.q_opt = torch.optim.Adam(self.q.parameters(), lr=config.lr)
        self.v_opt = torch.optim.Adam(self.v.parameters(), lr=config.lr)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=config.lr)
        self.actor_lr = torch.optim.lr_scheduler.CosineAnnealingLR(self.actor_opt, config.steps)

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """One IQL step. `batch` has s, a, r, s_next, done and weight (the Q-loss weights)."""
        cfg = self.config
        s, a, s_next = batch["s"], batch["a"], batch["s_next"]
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
        # Policy: advantage-weighted regression, merged batch, unweighted.
        exp_adv = torch.exp(cfg.beta * adv.detach()).clamp(max=cfg.max_adv_weight)
        log_prob = self.actor.distribution(s).log_prob(a).sum(dim=1)
        actor_loss = (exp_adv * -log_prob).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        self.actor_lr.step()
        return {"q_loss": q_loss.item(), "v_loss": v_loss.item(), "actor_loss": actor_loss.item()}
