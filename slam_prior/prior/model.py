"""The depth-normal network: ViT encoder + RAFT-DPT decoder, built from a config or a preset name."""

from __future__ import annotations

from dataclasses import replace

import torch
from torch import nn

from slam_prior.prior.config import ModelConfig, get_config
from slam_prior.prior.decoder import RaftDptDecoder
from slam_prior.prior.vit import VisionTransformer


class DepthNormalNet(nn.Module):
    """Normalised image B×3×H×W (H, W multiples of 28) → canonical depth, confidence, normal, kappa."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = VisionTransformer(config)
        self.decoder = RaftDptDecoder(config)

    def forward(self, image: torch.Tensor, trace: dict | None = None, all_iterations: bool = True) -> dict:
        """See RaftDptDecoder.forward for the outputs; `trace` collects intermediates when given."""
        features, grid = self.encoder(image)
        if trace is not None:
            trace["features"] = features
        return self.decoder(features, grid, trace, all_iterations)

    def set_iterations(self, iters: int) -> None:
        """Refine `iters` times from now on, with the same weights (one update block serves every iteration)."""
        self.config = self.decoder.config = replace(self.config, iters=iters)


def build_model(config: str | ModelConfig) -> DepthNormalNet:
    """An untrained network for a preset name ('vit_small', 'vit_large', 'vit_giant2', 'tiny') or a config."""
    return DepthNormalNet(get_config(config))
