"""DINOv2-with-registers Vision Transformer encoder (patch 14, LayerScale, pre-norm, qkv bias).

Input: a normalised image B×3×H×W. Output: four token tensors B×(1 + R + h·w)×D in the order
[cls, registers, patches row-major] with h, w = H/14, W/14, plus the patch grid size.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from slam_prior.prior.config import ModelConfig


class Attention(nn.Module):
    """Multi-head softmax self-attention with one fused qkv projection."""

    def __init__(self, dim: int, num_heads: int) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, c = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.num_heads, c // self.num_heads).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2])  # scale head_dim^-0.5
        return self.proj(out.transpose(1, 2).reshape(b, n, c))


class Mlp(nn.Module):
    """Linear → exact GELU → Linear."""

    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.gelu(self.fc1(x)))


class SwiGLU(nn.Module):
    """w12 gives two halves a, b; output w3(SiLU(a) · b)."""

    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.w12 = nn.Linear(dim, 2 * hidden)
        self.w3 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a, b = self.w12(x).chunk(2, dim=-1)
        return self.w3(F.silu(a) * b)


class LayerScale(nn.Module):
    """Per-channel learned scale γ."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.gamma = nn.Parameter(torch.full((dim,), 1e-5))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.gamma


class Block(nn.Module):
    """x += γ1·Attn(LN1(x)); x += γ2·FFN(LN2(x))."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        dim = config.embed_dim
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, config.num_heads)
        self.ls1 = LayerScale(dim)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = SwiGLU(dim, config.mlp_hidden) if config.ffn == "swiglu" else Mlp(dim, config.mlp_hidden)
        self.ls2 = LayerScale(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.ls1(self.attn(self.norm1(x)))
        return x + self.ls2(self.mlp(self.norm2(x)))


CUBIC_A = -0.75  # PyTorch's (and OpenCV's) bicubic convolution coefficient


def bicubic_matrix(n_out: int, n_in: int, device=None) -> torch.Tensor:
    """n_out × n_in float32 weights of 1-D bicubic resampling by the factor (n_out + 0.1) / n_in, as
    F.interpolate(mode="bicubic", align_corners=False, scale_factor=...) samples: output i reads input
    position (i + 0.5) / factor − 0.5 with the four taps around it, indices clamped to the border.

    The factor is computed from a tensor (arange's last element), so that under torch.export n_out stays
    symbolic."""
    position = torch.arange(n_out, dtype=torch.float32, device=device)
    count = position[-1:].double() + 1.0  # n_out as a tensor
    step = (n_in / (count + 0.1)).float()  # 1 / factor, from float64 as PyTorch's kernel takes it
    source = (position + 0.5) * step - 0.5
    first = torch.floor(source)
    t = source - first
    a = CUBIC_A
    weights = (
        ((a * (t + 1) - 5 * a) * (t + 1) + 8 * a) * (t + 1) - 4 * a,
        ((a + 2) * t - (a + 3)) * t * t + 1,
        ((a + 2) * (1 - t) - (a + 3)) * (1 - t) * (1 - t) + 1,
        ((a * (2 - t) - 5 * a) * (2 - t) + 8 * a) * (2 - t) - 4 * a,
    )
    columns = torch.arange(n_in, device=device)
    matrix = torch.zeros(n_out, n_in, dtype=torch.float32, device=device)
    for offset, weight in zip((-1, 0, 1, 2), weights, strict=True):
        tap = (first.long() + offset).clamp(0, n_in - 1)
        matrix = matrix + (tap[:, None] == columns[None, :]).float() * weight[:, None]
    return matrix


class VisionTransformer(nn.Module):
    """The encoder. `forward` returns ([4 token tensors], (h, w)) for a B×3×H×W normalised image."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        dim, p = config.embed_dim, config.patch_size
        self.patch_size = p
        self.pos_grid = config.pos_grid
        self.feature_blocks = config.feature_blocks
        self.cls_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + config.pos_grid**2, dim))
        self.register_tokens = nn.Parameter(torch.zeros(1, config.num_registers, dim))
        self.patch_embed = nn.Conv2d(3, dim, kernel_size=p, stride=p)
        self.blocks = nn.ModuleList(Block(config) for _ in range(config.depth))
        self.norm = nn.LayerNorm(dim, eps=1e-6)
        # read only when the final output feeds the decoder; kept for the checkpoints' keys, frozen otherwise
        # (so that DDP does not wait for its gradients)
        self.norm.requires_grad_(self.feature_blocks is None)
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        nn.init.normal_(self.cls_token, std=1e-6)
        nn.init.normal_(self.register_tokens, std=1e-6)

    def interpolate_pos_embed(self, h: int, w: int) -> torch.Tensor:
        """Positional embedding for an h × w patch grid, 1×(1 + h·w)×D.

        Bicubic resampling of the stored grid is called with scale factors ((h+0.1)/G, (w+0.1)/G), not a
        target size: the sampling positions follow those factors, as in the reference model. Under
        torch.export (ONNX) the same resampling is two matrix products whose weights come from the grid
        size at run time (`bicubic_matrix`), so that the input size stays dynamic: the scale-factor call
        would be traced as a constant. The two agree to float32 rounding; eager mode keeps the reference's
        call, whose exact floats the shipped weights were trained and measured with.
        """
        g = self.pos_grid
        if h == g and w == g:
            return self.pos_embed
        dim = self.pos_embed.shape[-1]
        grid = self.pos_embed[:, 1:].reshape(1, g, g, dim).permute(0, 3, 1, 2).float()
        if torch.compiler.is_exporting():
            device = self.pos_embed.device
            grid = bicubic_matrix(h, g, device) @ grid @ bicubic_matrix(w, g, device).T
        else:
            grid = F.interpolate(grid, scale_factor=((h + 0.1) / g, (w + 0.1) / g), mode="bicubic",
                                 align_corners=False)
        grid = grid.to(self.pos_embed.dtype).permute(0, 2, 3, 1).reshape(1, h * w, dim)
        return torch.cat([self.pos_embed[:, :1], grid], dim=1)

    def forward(self, image: torch.Tensor) -> tuple[list[torch.Tensor], tuple[int, int]]:
        p = self.patch_size
        height, width = image.shape[-2:]
        if height % p or width % p:  # the reference resizes up to the next multiple of the patch size
            size = (math.ceil(height / p) * p, math.ceil(width / p) * p)
            image = F.interpolate(image, size=size, mode="bilinear", align_corners=False)
        x = self.patch_embed(image)
        h, w = x.shape[-2:]
        x = x.flatten(2).transpose(1, 2)
        x = torch.cat([self.cls_token.expand(x.shape[0], -1, -1), x], dim=1) + self.interpolate_pos_embed(h, w)
        x = torch.cat([x[:, :1], self.register_tokens.expand(x.shape[0], -1, -1), x[:, 1:]], dim=1)
        if self.feature_blocks is None:
            for block in self.blocks:
                x = block(x)
            x = self.norm(x)
            return [x, x, x, x], (h, w)
        features = []
        for i, block in enumerate(self.blocks, start=1):
            x = block(x)
            if i in self.feature_blocks:
                features.append(x)
        return features, (h, w)
