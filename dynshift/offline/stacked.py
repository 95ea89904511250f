"""K IQL runs trained together: stacked weights, one batched matmul per layer for all runs.

One IQL step at batch 256 with 2 x 256 networks is about 0.5 GFLOP spread over some 60 small
kernels and three optimiser steps: on a CPU most of its time is per-kernel and Python
overhead, not arithmetic. Stacking K runs' weights along a leading dimension ((K, in, out) per
layer, `torch.baddbmm`) pays that overhead once for all of them.

Each member is exactly a solo `dynshift.offline.iql.IQL`: its networks are initialised by the
same code under the same seed and copied into the stack; its losses are means over its own
batch, and the stacked loss is their sum, so every member's gradient is its solo gradient;
Adam, the soft update and the cosine schedule are elementwise. A member's numbers do not
depend on its place in the stack or on the other members, to the bit, in any stack of two
or more (a test trains one run in three stacks); a stack of one takes other matmul kernels
and, like solo IQL, agrees to float tolerance (another test).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import torch

from dynshift.core.errors import DynshiftError
from dynshift.offline.iql import IQL, LOG_STD_MAX, GaussianPolicy, IQLConfig

VECTOR_SPAN = 64  # a member slice of a multiple of this many floats leaves no SIMD tail


class StackedMLP(torch.nn.Module):
    """K MLPs of one shape: weights (K, in, out), ReLU between layers, none after the last."""

    def __init__(self, members: list[torch.nn.Sequential]) -> None:
        super().__init__()
        layers = [[m for m in seq if isinstance(m, torch.nn.Linear)] for seq in members]
        self.weights = torch.nn.ParameterList(
            torch.nn.Parameter(torch.stack([run[i].weight.detach().T for run in layers]))
            for i in range(len(layers[0]))
        )
        self.biases = torch.nn.ParameterList(
            torch.nn.Parameter(torch.stack([run[i].bias.detach()[None] for run in layers]))
            for i in range(len(layers[0]))
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(K, B, in) -> (K, B, out)."""
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b, x, w)
            if i < last:
                x = torch.relu(x)
        return x

    def member(self, k: int, into: torch.nn.Sequential) -> torch.nn.Sequential:
        """Member k's weights copied into a solo MLP of the same shape."""
        linear = [m for m in into if isinstance(m, torch.nn.Linear)]
        with torch.no_grad():
            for layer, w, b in zip(linear, self.weights, self.biases, strict=True):
                layer.weight.copy_(w[k].T)
                layer.bias.copy_(b[k, 0])
        return into


def check_stackable(configs: list[IQLConfig]) -> None:
    """Members may differ only in their seed (one schedule, one set of hyper-parameters)."""
    first = replace(configs[0], seed=0)
    for config in configs[1:]:
        if replace(config, seed=0) != first:
            raise DynshiftError(
                "stacked runs must share every IQL setting but the seed; "
                f"got {first} and {replace(config, seed=0)}"
            )


def adam(params: list[torch.nn.Parameter], lr: float) -> torch.optim.Adam:
    """Fused Adam, but unfused for the tensors whose members its vector loop would split.

    The CPU fused kernel runs a tensor's last (numel mod 8) elements through a scalar loop that
    rounds differently from its vector body. A stacked tensor whose member slice is a multiple
    of `VECTOR_SPAN` floats has no such tail; the others (output biases and log-std, a few
    floats per member) would leave the last member in it, and a run's result would depend on
    its place in the stack. Those go to a foreach group, which rounds every element alike.
    The grouping depends on the members' shapes only, so any stack size has the same layout.
    """
    body = [p for p in params if p[0].numel() % VECTOR_SPAN == 0]
    tail = [p for p in params if p[0].numel() % VECTOR_SPAN != 0]
    groups: list[dict[str, Any]] = [{"params": body, "fused": True}]
    if tail:
        groups.append({"params": tail, "fused": False, "foreach": True})
    return torch.optim.Adam(groups, lr=lr)


class StackedIQL:
    """K IQL runs in lockstep; `update` takes batches stacked to (K, B, ...).

    `cloning[k]` makes member k behaviour cloning (`IQL`'s `cloning`), so a `bc` run shares a
    stack with IQL runs.
    """

    def __init__(
        self,
        configs: list[IQLConfig],
        obs_dim: int,
        act_dim: int,
        cloning: list[bool] | None = None,
    ) -> None:
        check_stackable(configs)
        self.config, self.k = configs[0], len(configs)
        self.cloning = torch.tensor(cloning or [False] * self.k)[:, None]
        solos = [IQL(c, obs_dim, act_dim) for c in configs]  # each seeded as a solo run
        # Both twin Qs of every run in one stack of 2K: members 0..K-1 are q1, K..2K-1 q2.
        self.q = StackedMLP([s.q.q1 for s in solos] + [s.q.q2 for s in solos])
        twins = [s.q_target.q1 for s in solos] + [s.q_target.q2 for s in solos]
        self.q_target = StackedMLP(twins).requires_grad_(False)
        self.v = StackedMLP([s.v for s in solos])
        self.actor = StackedMLP([s.actor.net for s in solos])
        self.log_std = torch.nn.Parameter(torch.stack([s.actor.log_std.detach() for s in solos]))
        # Fused Adam: one kernel per parameter list instead of a dozen elementwise passes
        # (measured 16% faster per stacked step); the same update to float tolerance.
        self.q_opt, self.v_opt, self.actor_opt = (
            adam(params, self.config.lr) for params in _optimised(self).values()
        )
        self.actor_lr = torch.optim.lr_scheduler.CosineAnnealingLR(
            self.actor_opt, self.config.steps
        )

    def _q(self, s: torch.Tensor, a: torch.Tensor, target: bool = False) -> tuple[Any, Any]:
        """(q1, q2), each (K, B), from one batched pass of the 2K twin stack."""
        sa = torch.cat([s, a], dim=2)
        both = (self.q_target if target else self.q)(torch.cat([sa, sa]))[..., 0]
        return both[: self.k], both[self.k :]

    def update(self, batch: dict[str, torch.Tensor]) -> list[dict[str, float]]:
        """One IQL step of every member (see `IQL.update`); returns each member's losses.

        A stack of cloning members trains no critics (their policies never read them),
        so its losses are the actors' alone.
        """
        s, a = batch["s"], batch["a"]
        if bool(self.cloning.all()):
            actor_losses = self._actor_step(s, a, torch.ones(s.shape[:2]))
            return [{"actor_loss": pi} for pi in actor_losses.detach().tolist()]
        cfg = self.config
        with torch.no_grad():
            target_q = torch.minimum(*self._q(s, a, target=True))
            next_v = self.v(batch["s_next"])[..., 0]
            td_target = batch["r"] + cfg.gamma * (1.0 - batch["done"]) * next_v
        adv = target_q - self.v(s)[..., 0]
        v_weight = torch.where(adv > 0, cfg.expectile, 1.0 - cfg.expectile)
        v_losses = (v_weight * adv**2).mean(dim=1)  # `expectile_loss` of each member
        self.v_opt.zero_grad(set_to_none=True)
        v_losses.sum().backward()
        self.v_opt.step()
        q1, q2 = self._q(s, a)
        weight = batch["weight"]
        q_losses = 0.5 * (
            (weight * (q1 - td_target) ** 2).mean(dim=1)
            + (weight * (q2 - td_target) ** 2).mean(dim=1)
        )
        self.q_opt.zero_grad(set_to_none=True)
        q_losses.sum().backward()
        self.q_opt.step()
        with torch.no_grad():
            targets, params = tuple(self.q_target.parameters()), tuple(self.q.parameters())
            torch._foreach_lerp_(targets, params, cfg.tau)
        with torch.no_grad():  # the actor's advantage under the V just updated (`IQL.update`)
            adv = target_q - self.v(s)[..., 0]
        exp_adv = torch.exp(cfg.beta * adv).clamp(max=cfg.max_adv_weight)
        actor_losses = self._actor_step(s, a, torch.where(self.cloning, 1.0, exp_adv))
        rows = torch.stack([q_losses, v_losses, actor_losses]).detach().tolist()
        return [
            {"q_loss": q, "v_loss": v, "actor_loss": pi} for q, v, pi in zip(*rows, strict=True)
        ]

    def _actor_step(self, s: torch.Tensor, a: torch.Tensor, weights: torch.Tensor) -> Any:
        """Weighted regression of every member's actor on the batch's actions; its losses."""
        log_std = self.log_std.clamp(self.config.log_std_min, LOG_STD_MAX)[:, None, :]
        mean = torch.tanh(self.actor(s))
        # torch.distributions.Normal(mean, exp(log_std)).log_prob, written out (no object)
        var = torch.exp(log_std) ** 2
        log_prob = -((a - mean) ** 2) / (2 * var) - log_std - math.log(math.sqrt(2 * math.pi))
        actor_losses = (weights * -log_prob.sum(dim=2)).mean(dim=1)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_losses.sum().backward()
        self.actor_opt.step()
        self.actor_lr.step()
        return actor_losses

    @torch.inference_mode()
    def act(self, s: torch.Tensor) -> torch.Tensor:
        """The deterministic (mean) actions of every member: (K, B, obs) -> (K, B, act)."""
        return torch.tanh(self.actor(s))

    def member_actor(self, k: int, obs_dim: int, act_dim: int) -> GaussianPolicy:
        """Member k's policy as a solo `GaussianPolicy` (what policy.pt stores)."""
        actor = GaussianPolicy(obs_dim, act_dim, self.config.hidden, self.config.log_std_min)
        self.actor.member(k, actor.net)
        with torch.no_grad():
            actor.log_std.copy_(self.log_std[k])
        return actor


# --- checkpoints: a member's slice of the stack, exactly what its solo run would hold ---


def _member(value: Any, rows: list[int]) -> Any:
    """A member's rows of a stacked tensor (scalars, such as Adam's step, are shared)."""
    return value[rows].clone() if _per_member(value) else value


def _stacked(values: list[Any], name: str) -> Any:
    """The stack's tensor from its members' rows (the inverse of `_member`)."""
    first = values[0]
    if not _per_member(first):
        return first
    if name.startswith("q"):  # twins: all members' q1 rows, then all q2 rows
        return torch.cat([v[:1] for v in values] + [v[1:] for v in values])
    return torch.cat(values)


def _states(parts: list[dict[str, Any]], name: str) -> dict[int, dict[str, Any]]:
    """The stack's optimiser state from its members' (`_regrouped`).

    A member may hold none for a tensor: a `bc` run trained in a stack of `bc` runs alone,
    whose critics never stepped. It gets zero moments, what zero gradients would have left,
    at the others' step count; its policy never reads those critics.
    """
    indices = sorted({i for p in parts for i in p["state"]})
    stacked = {}
    for i in indices:
        some = next(p["state"][i] for p in parts if i in p["state"])
        blank = {k: torch.zeros_like(v) if _per_member(v) else v for k, v in some.items()}
        entries = [p["state"].get(i, blank) for p in parts]
        stacked[i] = {key: _stacked([e[key] for e in entries], name) for key in some}
    return stacked


def _per_member(value: Any) -> bool:
    """Whether a state entry has rows per member (a moment), not one shared value (a step)."""
    return isinstance(value, torch.Tensor) and value.dim() > 0


def _networks(model: StackedIQL) -> dict[str, torch.nn.Module]:
    return {"q": model.q, "q_target": model.q_target, "v": model.v, "actor": model.actor}


def _rows(model: StackedIQL, name: str, k: int) -> list[int]:
    """Member k's rows in network `name`: its twins for the Q stacks, else row k."""
    return [k, model.k + k] if name.startswith("q") else [k]


def _optimisers(model: StackedIQL) -> dict[str, torch.optim.Optimizer]:
    return {"q_opt": model.q_opt, "v_opt": model.v_opt, "actor_opt": model.actor_opt}


def _optimised(model: StackedIQL) -> dict[str, list[torch.nn.Parameter]]:
    """Each optimiser's parameters in network order (a one-group checkpoint's index order)."""
    return {
        "q_opt": list(model.q.parameters()),
        "v_opt": list(model.v.parameters()),
        "actor_opt": [*model.actor.parameters(), model.log_std],
    }


def _regrouped(
    saved: dict[str, Any], opt: torch.optim.Optimizer, order: list[torch.nn.Parameter]
) -> Any:
    """A checkpoint's optimiser state in `opt`'s groups.

    Checkpoints written before `adam` split off the tail group hold one group, indexed in
    network order; their hyper-parameters apply to every group now, and each index moves to
    its parameter's place in the groups.
    """
    if len(saved["param_groups"]) == len(opt.param_groups):
        return saved
    grouped = [p for group in opt.param_groups for p in group["params"]]
    index = {id(p): i for i, p in enumerate(grouped)}
    own = ("params", "fused", "foreach")  # what each of `adam`'s groups sets for itself
    shared = {k: v for k, v in saved["param_groups"][0].items() if k not in own}
    groups = [
        {
            **shared,
            "fused": g["fused"],
            "foreach": g["foreach"],
            "params": [index[id(p)] for p in g["params"]],
        }
        for g in opt.param_groups
    ]
    state = {index[id(order[i])]: entry for i, entry in saved["state"].items()}
    return {"state": state, "param_groups": groups}


def member_state(model: StackedIQL, k: int) -> dict[str, Any]:
    """Member k's networks, optimiser states and schedule, as plain tensors and numbers."""
    nets = {
        f"{name}.{i}": p.detach()[_rows(model, name, k)].clone()
        for name, net in _networks(model).items()
        for i, p in enumerate(net.parameters())
    }
    nets["log_std"] = model.log_std.detach()[[k]].clone()
    optimisers = {}
    for name, opt in _optimisers(model).items():
        rows = _rows(model, name, k)
        state = opt.state_dict()
        optimisers[name] = {
            "state": {
                i: {key: _member(v, rows) for key, v in entry.items()}
                for i, entry in state["state"].items()
            },
            "param_groups": state["param_groups"],
        }
    return {"nets": nets, "optimisers": optimisers, "schedule": model.actor_lr.state_dict()}


def load_members(model: StackedIQL, states: list[dict[str, Any]]) -> None:
    """Restores every member from its `member_state` (in stack order)."""
    with torch.no_grad():
        for name, net in _networks(model).items():
            for i, p in enumerate(net.parameters()):
                p.copy_(_stacked([s["nets"][f"{name}.{i}"] for s in states], name))
        model.log_std.copy_(_stacked([s["nets"]["log_std"] for s in states], "log_std"))
    order = _optimised(model)
    for name, opt in _optimisers(model).items():
        parts = [_regrouped(s["optimisers"][name], opt, order[name]) for s in states]
        groups = parts[0]["param_groups"]
        opt.load_state_dict({"state": _states(parts, name), "param_groups": groups})
    schedule = dict(states[0]["schedule"])
    for key in ("base_lrs", "_last_lr"):  # one entry per group (one-group checkpoints: copied)
        schedule[key] = schedule[key][:1] * len(model.actor_opt.param_groups)
    model.actor_lr.load_state_dict(schedule)
