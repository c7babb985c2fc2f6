"""Conversions between network outputs and the 6-channel refinement state, in canonical metres.

Depth clamps are written as relu(d − min) + min and max − relu(max − d) because that is how the reference
rounds in float32 (the lower bound comes out as 0.100006103515625, not 0.1).

Two depth states (ModelConfig.depth_state): "linear", the official s = (d − max)/(max/2), initialised
from the expectation of the bin depths; "log", s = ln(d / max), initialised from their geometric mean, so
that a refinement step is a relative change of depth whatever the depth (with the linear state a step of
0.01 is 1 m, 50 % of an indoor depth and 1 % of a far one; eval/results/tiny_synth_learnability.md).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from slam_prior.prior.config import ModelConfig


def clamp_depth(depth: torch.Tensor, min_depth: float, max_depth: float) -> torch.Tensor:
    depth = F.relu(depth - min_depth) + min_depth
    return max_depth - F.relu(max_depth - depth)


def depth_to_state(depth: torch.Tensor, max_depth: float) -> torch.Tensor:
    """s = (d − max)/(max/2); s = 0 is the far limit."""
    return (depth - max_depth) / (max_depth / 2)


def state_to_depth(s: torch.Tensor, min_depth: float, max_depth: float) -> torch.Tensor:
    return clamp_depth(s * (max_depth / 2) + max_depth, min_depth, max_depth)


def bin_expectation(logits: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """Σ_k softmax(logits)_k · values_k over the channels of B×K×h×w logits, float32, B×1×h×w.

    Written as one exp pass and a 1×1 convolution with the rows (values, 1): softmax, a broadcast
    multiply and a channel sum make four passes over the K maps, the largest tensor of the decoder
    (ViT-S, bf16, 2 cores: ~120 of its ~540 ms; eval/results/prior_speed_bf16.md).
    """
    with torch.autocast(logits.device.type, enabled=False):
        logits = logits.float()
        weights = torch.exp(logits - logits.amax(dim=1, keepdim=True))
        rows = torch.stack([values.float(), torch.ones_like(values, dtype=torch.float32)])[:, :, None, None]
        weighted, total = F.conv2d(weights, rows).unbind(dim=1)
        return (weighted / total)[:, None]


def initial_depth_state(logits: torch.Tensor, config: ModelConfig) -> torch.Tensor:
    """B×1×h×w depth state from the bin logits B×num_bins×h×w over `log_depth_bins` of the config."""
    bins = log_depth_bins(config.min_depth, config.max_depth, config.num_bins, device=logits.device)
    if config.depth_state == "log":
        return bin_expectation(logits, bins.log()) - math.log(config.max_depth)
    depth = bin_expectation(logits, bins)
    return depth_to_state(clamp_depth(depth, config.min_depth, config.max_depth), config.max_depth)


def depth_from_state(s: torch.Tensor, config: ModelConfig) -> torch.Tensor:
    """Canonical depth in [min_depth, max_depth] of a depth state of the config's kind."""
    if config.depth_state == "log":
        return config.max_depth * torch.exp(s.clamp(math.log(config.min_depth / config.max_depth), 0.0))
    return state_to_depth(s, config.min_depth, config.max_depth)


def normalize_normal_kappa(normal_kappa: torch.Tensor) -> torch.Tensor:
    """B×4 [x, y, z, k] → unit xyz (‖xyz‖ + 1e-10 in the denominator) and concentration ELU(k) + 1.01."""
    xyz, kappa = normal_kappa[:, :3], normal_kappa[:, 3:]
    xyz = xyz / ((xyz * xyz).sum(dim=1, keepdim=True).sqrt() + 1e-10)
    return torch.cat([xyz, F.elu(kappa) + 1.01], dim=1)


def log_depth_bins(min_depth: float, max_depth: float, num_bins: int, device=None) -> torch.Tensor:
    """exp(linspace(ln min, ln max, n)), float32."""
    return torch.linspace(math.log(min_depth), math.log(max_depth), num_bins, device=device).exp()
