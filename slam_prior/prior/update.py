"""Iterative refinement: three ConvGRUs at 1/4, 1/7, 1/14 (slow-fast schedule), heads, convex ×4 upsampling.

The 6-channel state at 1/4 is [s, confidence, nx, ny, nz, kappa] with s = (depth − 200)/100.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def pool2x(x: torch.Tensor) -> torch.Tensor:
    """3×3 average pooling, stride 2, zero padding 1 counted in the mean."""
    return F.avg_pool2d(x, 3, stride=2, padding=1)


def resize_to(x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """Bilinear resampling (align_corners=True) of x to the spatial size of `like`."""
    return F.interpolate(x, size=like.shape[2:], mode="bilinear", align_corners=True)


class ConvGRU(nn.Module):
    """Convolutional GRU with external context biases (czr = cz ⊕ cr along channels, cq)."""

    def __init__(self, hidden_dim: int, input_dim: int) -> None:
        super().__init__()
        self.convz = nn.Conv2d(hidden_dim + input_dim, hidden_dim, 3, padding=1)
        self.convr = nn.Conv2d(hidden_dim + input_dim, hidden_dim, 3, padding=1)
        self.convq = nn.Conv2d(hidden_dim + input_dim, hidden_dim, 3, padding=1)

    def forward(self, h, biases, *inputs: torch.Tensor) -> torch.Tensor:
        czr, cq = biases
        # inputs in h's dtype and memory layout: under bf16 autocast the float32 state would make the
        # concatenation float32 and row-major, and every convolution would then cast and re-lay it out
        layout = torch.channels_last if h.is_contiguous(memory_format=torch.channels_last) else torch.contiguous_format
        x = torch.cat([t.to(h.dtype).contiguous(memory_format=layout) for t in inputs], dim=1)
        hx = torch.cat([h, x], dim=1)
        # the z and r gates read the same input: one convolution with both kernels, one pass over hx
        weight = torch.cat([self.convz.weight, self.convr.weight])
        bias = torch.cat([self.convz.bias, self.convr.bias])
        z, r = torch.sigmoid(F.conv2d(hx, weight, bias, padding=1) + czr).chunk(2, dim=1)
        q = torch.tanh(self.convq(torch.cat([r * h, x], dim=1)) + cq)
        return torch.lerp(h, q, z)  # (1 − z)·h + z·q


def conv_head(in_dim: int, hidden: int, out_dim: int, out_kernel: int = 3) -> nn.Sequential:
    """conv3×3 → ReLU → conv(out_kernel)."""
    return nn.Sequential(
        nn.Conv2d(in_dim, hidden, 3, padding=1), nn.ReLU(),
        nn.Conv2d(hidden, out_dim, out_kernel, padding=out_kernel // 2),
    )


class UpdateBlock(nn.Module):
    """One refinement iteration: GRU calls (14), (14, 7), (14, 7, 4) then the delta and mask heads."""

    def __init__(self, dim: int, state_dim: int = 6, factor: int = 4) -> None:
        super().__init__()
        self.gru4 = ConvGRU(dim, state_dim + dim)
        self.gru7 = ConvGRU(dim, 2 * dim)
        self.gru14 = ConvGRU(dim, dim)
        self.depth_delta = conv_head(dim, dim, 2)
        self.normal_delta = conv_head(dim, dim, state_dim - 2)
        self.mask = conv_head(dim, dim, 9 * factor * factor, out_kernel=1)

    def forward(self, hidden: list[torch.Tensor], biases, state: torch.Tensor, with_mask: bool = True):
        """Return (new hidden states, delta 6×, convex mask ×0.25 or None) for hidden = [h4, h7, h14]."""
        h4, h7, h14 = hidden
        b4, b7, b14 = biases
        h14 = self.gru14(h14, b14, pool2x(h7))
        h14 = self.gru14(h14, b14, pool2x(h7))
        h7 = self.gru7(h7, b7, resize_to(pool2x(h4), h7), resize_to(h14, h7))
        h14 = self.gru14(h14, b14, pool2x(h7))
        h7 = self.gru7(h7, b7, resize_to(pool2x(h4), h7), resize_to(h14, h7))
        h4 = self.gru4(h4, b4, state, resize_to(h7, h4))
        delta = torch.cat([self.depth_delta(h4), self.normal_delta(h4)], dim=1)
        return [h4, h7, h14], delta, 0.25 * self.mask(h4) if with_mask else None


def convex_upsample(state: torch.Tensor, mask: torch.Tensor, factor: int = 4) -> torch.Tensor:
    """Upsample B×C×h×w by `factor` as a softmax-weighted mix of each pixel's zero-padded 3×3 neighbours.

    Output pixel (f·i + a, f·j + b) uses mask channel k·f² + a·f + b, k row-major over the 3×3.
    At least float32 (also under bf16 autocast): the depth state needs more than bf16's 8 mantissa bits.
    """
    b, c, h, w = state.shape
    dtype = torch.promote_types(state.dtype, torch.float32)
    with torch.autocast(state.device.type, enabled=False):
        # pixel-major operands (B·hw batches of small matrices): one (C×9)·(9×f²) product per pixel, so
        # that forward and backward are batched matmuls (~2× faster on CPU than broadcast multiply-adds,
        # whose backward reduces over broadcast axes). A channels_last mask is pixel-major already, and the
        # softmax then runs on it in place of a transposed copy (ViT-S: 2 copies of 9·16·hw values saved)
        mask = mask.to(dtype).permute(0, 2, 3, 1).reshape(b, h * w, 9, factor * factor)
        weights = torch.softmax(mask, dim=2)
        patches = F.unfold(state.to(dtype), kernel_size=3, padding=1).view(b, c, 9, h * w)
        # contiguous: on permuted views a batch of one image falls into a per-pixel loop (27 ms instead of
        # 1.3 ms at 49×161, measured on the 2-core CPU)
        up = torch.matmul(patches.permute(0, 3, 1, 2).contiguous(), weights.contiguous())  # B×hw×C×f²
    up = up.view(b, h, w, c, factor, factor)
    return up.permute(0, 3, 1, 4, 2, 5).reshape(b, c, factor * h, factor * w)
