"""DPT-style fusion of the reassembled maps, from 1/14 up to 1/4.

The reference residual units start with an in-place ReLU, so their skip adds relu(input) and the input
maps themselves come out rectified; `Fusion.forward` reproduces both effects explicitly.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class ResidualConvUnit(nn.Module):
    """relu(x) + conv2(relu(conv1(relu(x)))), both convs 3×3. Takes an already rectified input."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(dim, dim, 3, padding=1)
        self.conv2 = nn.Conv2d(dim, dim, 3, padding=1)

    def forward(self, rectified: torch.Tensor) -> torch.Tensor:
        return rectified + self.conv2(F.relu(self.conv1(rectified)))


class FusionStage(nn.Module):
    """(prev + unit(skip)) → unit → bilinear ×scale (align_corners) → 1×1 conv."""

    def __init__(self, dim: int, out_dim: int, scale: float | None, with_skip: bool) -> None:
        super().__init__()
        self.scale = scale
        self.branch = ResidualConvUnit(dim) if with_skip else None
        self.trunk = ResidualConvUnit(dim)
        self.out_conv = nn.Conv2d(dim, out_dim, kernel_size=1)

    def forward(self, x: torch.Tensor, rectified_skip: torch.Tensor | None = None) -> torch.Tensor:
        if self.branch is not None:
            x = x + self.branch(rectified_skip)
        x = self.trunk(F.relu(x))
        if self.scale is not None:
            x = F.interpolate(x, scale_factor=self.scale, mode="bilinear", align_corners=True)
        return self.out_conv(x)


class Fusion(nn.Module):
    """Fuse (x1, x2, x3) into a 1/4 map with c0 + 2 channels (features, raw confidence, raw kappa)."""

    def __init__(self, dims: tuple[int, int, int, int]) -> None:
        super().__init__()
        c0, c1, c2, c3 = dims
        self.stage3 = FusionStage(c3, c2, scale=None, with_skip=False)
        self.stage2 = FusionStage(c2, c1, scale=2.0, with_skip=True)
        self.stage1 = FusionStage(c1, c0 + 2, scale=1.75, with_skip=True)

    def forward(self, x1, x2, x3) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Return the fused map and the rectified relu(x1), relu(x2) that the context encoder reads."""
        x1, x2 = F.relu(x1), F.relu(x2)
        out = self.stage3(x3)
        out = self.stage2(out, x2)
        return self.stage1(out, x1), x1, x2
