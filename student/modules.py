"""Student networks over the proprioceptive history: an MLP (the paper's) and a GRU."""

from __future__ import annotations

import torch
from torch import nn

from teacher.modules import EmpiricalNormalizer, MLPActor, mlp


class MLPStudent(MLPActor):
    """MLP over the stacked history of frames (obs = history x frame, newest first)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden=(512, 256, 128), frame_dim: int = 0):
        super().__init__(obs_dim, act_dim, hidden)
        self.frame_dim = frame_dim


class GRUStudent(nn.Module):
    """GRU over the newest frame of the observation; the hidden state is explicit."""

    arch = "gru"

    def __init__(
        self, obs_dim: int, act_dim: int, frame_dim: int, hidden_size: int = 128, head=(128, 64)
    ):
        super().__init__()
        self.obs_dim, self.act_dim, self.frame_dim = obs_dim, act_dim, frame_dim
        self.hidden_size = hidden_size
        self.hidden = (hidden_size, *head)
        self.normalizer = EmpiricalNormalizer(obs_dim)
        self.gru = nn.GRU(frame_dim, hidden_size, batch_first=False)
        self.head = mlp(hidden_size, act_dim, tuple(head))

    def initial_state(self, batch: int) -> torch.Tensor:
        return torch.zeros(1, batch, self.hidden_size)

    def forward(self, obs: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One step: obs (B, obs_dim), h (1, B, H) -> action (B, A), h' (1, B, H)."""
        x = self.normalizer(obs)[:, : self.frame_dim]
        y, h2 = self.gru(x.unsqueeze(0), h)
        return self.head(y[0]), h2

    def sequence(
        self, obs_seq: torch.Tensor, h: torch.Tensor, starts: torch.Tensor
    ) -> torch.Tensor:
        """Unroll over (T, B, obs_dim), zeroing the state where starts (T, B) is True."""
        x = self.normalizer(obs_seq)[..., : self.frame_dim]
        outs = []
        for t in range(x.shape[0]):
            h = h * (~starts[t]).float().view(1, -1, 1)
            y, h = self.gru(x[t : t + 1], h)
            outs.append(y[0])
        return self.head(torch.stack(outs))
