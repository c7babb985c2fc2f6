"""Context encoder: GRU hidden states and context inputs at 1/4, 1/7 and 1/14 from the reassembled maps."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class ChannelLayerNorm(nn.Module):
    """LayerNorm over the channels of a B×C×H×W map (eps 1e-5)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.ones(dim))
        self.bias = nn.Parameter(torch.zeros(dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.layer_norm(x.permute(0, 2, 3, 1), x.shape[1:2], self.weight, self.bias, eps=1e-5)
        return x.permute(0, 3, 1, 2)


class ResidualBlock(nn.Module):
    """relu(LN(conv1x1(x)) + relu(LN(conv3(relu(LN(conv3(x)))))))."""

    def __init__(self, in_dim: int, dim: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_dim, dim, 3, padding=1)
        self.norm1 = ChannelLayerNorm(dim)
        self.conv2 = nn.Conv2d(dim, dim, 3, padding=1)
        self.norm2 = ChannelLayerNorm(dim)
        self.shortcut = nn.Conv2d(in_dim, dim, kernel_size=1)
        self.shortcut_norm = ChannelLayerNorm(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.norm1(self.conv1(x)))
        y = F.relu(self.norm2(self.conv2(y)))
        return F.relu(self.shortcut_norm(self.shortcut(x)) + y)


class ContextHead(nn.Module):
    """Residual block then a 3×3 conv; returns the raw (pre-activation) map."""

    def __init__(self, in_dim: int, dim: int) -> None:
        super().__init__()
        self.res = ResidualBlock(in_dim, dim)
        self.out = nn.Conv2d(dim, dim, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.res(x))


class ContextScale(nn.Module):
    """The hidden-state and context heads of one scale."""

    def __init__(self, in_dim: int, dim: int) -> None:
        super().__init__()
        self.hidden = ContextHead(in_dim, dim)
        self.context = ContextHead(in_dim, dim)


class ContextEncoder(nn.Module):
    """Heads at 1/4 (from x0), 1/7 (from relu(x1)) and 1/14 (from relu(x2)), plus the z/r/q projections.

    `forward` returns per scale (fine to coarse) the raw hidden and context maps.
    """

    def __init__(self, in_dims: tuple[int, int, int], dim: int) -> None:
        super().__init__()
        self.scales = nn.ModuleList(ContextScale(c, dim) for c in in_dims)
        self.zqr = nn.ModuleList(nn.Conv2d(dim, 3 * dim, 3, padding=1) for _ in in_dims)

    def forward(self, maps: list[torch.Tensor]) -> list[tuple[torch.Tensor, torch.Tensor]]:
        return [(scale.hidden(x), scale.context(x)) for scale, x in zip(self.scales, maps, strict=True)]

    def gru_inputs(self, raw: list[tuple[torch.Tensor, torch.Tensor]]):
        """Initial hidden states tanh(hidden) and the GRU biases (cz ⊕ cr, cq) from relu(context), per scale."""
        hidden = [torch.tanh(h) for h, _ in raw]
        biases = []
        for conv, (h, c) in zip(self.zqr, raw, strict=True):
            zrq = conv(F.relu(c))
            biases.append((zrq[:, : 2 * h.shape[1]], zrq[:, 2 * h.shape[1] :]))
        return hidden, biases
