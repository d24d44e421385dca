"""Networks: observation normalizer, MLP actor with fixed std, multi-head critics."""

from __future__ import annotations

import torch
from torch import nn


class EmpiricalNormalizer(nn.Module):
    """Running mean/std of inputs; saved with the policy (its buffers are in state_dict)."""

    def __init__(self, dim: int, eps: float = 1e-2, clip: float = 10.0):
        super().__init__()
        self.eps, self.clip = eps, clip
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.clamp((x - self.mean) / torch.sqrt(self.var + self.eps), -self.clip, self.clip)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Chan's parallel update with a batch of inputs (B, dim)."""
        b = x.shape[0]
        if b == 0:
            return
        bm = x.mean(0)
        bv = x.var(0, unbiased=False)
        tot = self.count + b
        delta = bm - self.mean
        new_mean = self.mean + delta * (b / tot).float()
        m_a = self.var * self.count.float()
        m_b = bv * b
        m2 = m_a + m_b + delta**2 * (self.count * b / tot).float()
        self.mean.copy_(new_mean)
        self.var.copy_(m2 / tot.float())
        self.count.copy_(tot)


def mlp(inp: int, out: int, hidden: tuple[int, ...], act=nn.ELU) -> nn.Sequential:
    layers: list[nn.Module] = []
    last = inp
    for h in hidden:
        layers += [nn.Linear(last, h), act()]
        last = h
    layers.append(nn.Linear(last, out))
    return nn.Sequential(*layers)


class MLPActor(nn.Module):
    """Gaussian policy: normalizer -> MLP mean; a fixed (or learned) std."""

    arch = "mlp"

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden=(256, 128, 64),
        init_std: float = 1.0,
        learn_std: bool = False,
    ):
        super().__init__()
        self.obs_dim, self.act_dim, self.hidden = obs_dim, act_dim, tuple(hidden)
        self.normalizer = EmpiricalNormalizer(obs_dim)
        self.net = mlp(obs_dim, act_dim, self.hidden)
        self.log_std = nn.Parameter(
            torch.full((act_dim,), float(init_std)).log(), requires_grad=learn_std
        )
        with torch.no_grad():  # small initial actions: start near the default pose
            self.net[-1].weight.mul_(0.01)
            self.net[-1].bias.zero_()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Deterministic action (the mean)."""
        return self.net(self.normalizer(obs))

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        mean = self.forward(obs)
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))


class MultiHeadCritic(nn.Module):
    """One value output per objective (reward or cost term) on a shared trunk."""

    def __init__(self, obs_dim: int, heads: int, hidden=(256, 128, 64)):
        super().__init__()
        self.normalizer = EmpiricalNormalizer(obs_dim)
        self.net = mlp(obs_dim, heads, tuple(hidden))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(self.normalizer(obs))
