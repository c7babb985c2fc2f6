"""RAFT-DPT depth-normal decoder: reassemble, fuse, initial depth (bin expectation) and normal, then
iterative ConvGRU refinement with convex ×4 upsampling. Depth is canonical metres (focal 1000 px)."""

from __future__ import annotations

import torch
from torch import nn

from slam_prior.prior.config import ModelConfig
from slam_prior.prior.context import ContextEncoder
from slam_prior.prior.dpt_fusion import Fusion
from slam_prior.prior.reassemble import Reassemble
from slam_prior.prior.state import depth_from_state, initial_depth_state, normalize_normal_kappa
from slam_prior.prior.update import UpdateBlock, conv_head, convex_upsample


class RaftDptDecoder(nn.Module):
    """Token features → per-iteration full-resolution depth, confidence and normal+kappa."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        c0, c1, c2, _ = config.dims
        self.reassemble = Reassemble(config)
        self.fusion = Fusion(config.dims)
        self.depth_head = conv_head(c0, config.depth_head_dim, config.num_bins, out_kernel=1)
        self.normal_head = nn.Sequential(
            nn.Conv2d(c0, config.normal_head_dim, 3, padding=1), nn.ReLU(),
            nn.Conv2d(config.normal_head_dim, config.normal_head_dim, 1), nn.ReLU(),
            nn.Conv2d(config.normal_head_dim, config.normal_head_dim, 1), nn.ReLU(),
            nn.Conv2d(config.normal_head_dim, 3, 1),
        )
        self.context = ContextEncoder((c0, c1, c2), config.gru_dim)
        self.update = UpdateBlock(config.gru_dim)

    def initial_state(self, fused: torch.Tensor, trace: dict | None = None) -> torch.Tensor:
        """The 1/4 state [s, conf, n, kappa] from the fused map (c0 features, raw conf, raw kappa)."""
        cfg = self.config
        features = fused[:, : -2]
        logits = self.depth_head(features)
        normal = normalize_normal_kappa(torch.cat([self.normal_head(features), fused[:, -1:]], dim=1))
        if trace is not None:
            trace["depth_logits"] = logits
        return torch.cat([initial_depth_state(logits, cfg), fused[:, -2:-1], normal], dim=1)

    def forward(self, features: list[torch.Tensor], grid: tuple[int, int], trace: dict | None = None,
                all_iterations: bool = True) -> dict:
        """Return dict with final 'depth', 'confidence' (B×1×H×W), 'normal' (B×3), 'kappa' (B×1), the
        per-iteration lists 'depth_list', 'confidence_list', 'normal_list' (B×4: xyz + kappa) and the
        1/4 'state_init'. all_iterations=False upsamples only the last iteration (the lists then hold
        one entry). `trace`, when given, receives the intermediate tensors."""
        cfg = self.config
        x0, x1, x2, x3 = self.reassemble(features, grid)
        if trace is not None:
            trace.update(x0=x0, x1=x1, x2=x2, x3=x3)
        fused, x1_rect, x2_rect = self.fusion(x1, x2, x3)
        state = self.initial_state(fused, trace).float()  # the state stays float32 under bf16 autocast
        raw_context = self.context([x0, x1_rect, x2_rect])
        hidden, biases = self.context.gru_inputs(raw_context)
        if trace is not None:
            trace.update(fused=fused, state_init=state, context_raw=raw_context, deltas=[], masks=[])
        outputs = {"depth_list": [], "confidence_list": [], "normal_list": [], "state_init": state}
        for iteration in range(cfg.iters):
            # the GRU reads a detached state in training; the sum below keeps the gradient path to the initial
            # heads, so the per-iteration losses alone train every parameter
            previous = state.detach() if self.training else state
            upsample = all_iterations or iteration == cfg.iters - 1
            hidden, delta, mask = self.update(hidden, biases, previous, with_mask=upsample or trace is not None)
            state = state + delta.float()
            if trace is not None:
                trace["deltas"].append(delta)
                trace["masks"].append(mask)
            if not upsample:
                continue
            up = convex_upsample(state, mask)
            outputs["depth_list"].append(depth_from_state(up[:, :1], cfg))
            outputs["confidence_list"].append(up[:, 1:2])
            outputs["normal_list"].append(normalize_normal_kappa(up[:, 2:6]))
        outputs["depth"] = outputs["depth_list"][-1]
        outputs["confidence"] = outputs["confidence_list"][-1]
        outputs["normal"] = outputs["normal_list"][-1][:, :3]
        outputs["kappa"] = outputs["normal_list"][-1][:, 3:]
        return outputs
