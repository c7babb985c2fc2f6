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


def initial_depth_state(probabilities: torch.Tensor, config: ModelConfig) -> torch.Tensor:
    """B×1×h×w depth state from bin probabilities B×num_bins×h×w over `log_depth_bins` of the config."""
    bins = log_depth_bins(config.min_depth, config.max_depth, config.num_bins, device=probabilities.device)
    if config.depth_state == "log":
        log_depth = (probabilities * bins.log()[None, :, None, None]).sum(dim=1, keepdim=True)
        return log_depth - math.log(config.max_depth)
    depth = (probabilities * bins[None, :, None, None]).sum(dim=1, keepdim=True)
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
