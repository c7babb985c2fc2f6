"""Robust weights of reprojection residuals, shared by the dense BA and the motion-only pose fit."""

from __future__ import annotations

import torch


def robust_weights(r: torch.Tensor, w: torch.Tensor, huber_px: float, gate_ratio: float, gate_px: float,
                   epipolar: torch.Tensor | None = None) -> torch.Tensor:
    """Weights (E, P, 2) of residuals r (E, P, 2) (pixels, E edges of P pixels) after a gate and Huber.

    The gate drops a pixel whose gated residual exceeds both `gate_px` and `gate_ratio` × the median over
    its edge's weighted pixels: a moving object's matches agree among themselves but not with the static
    scene the rest of the edge fits, so at the linearisation point they stand far out. A poor estimate (a
    new keyframe's first guess) raises every residual of the edge and its median with them, so nothing is
    dropped then. Where the pixel's depth is being estimated, `epipolar` (E, P, 2) gives the direction in
    which a depth change moves its projection (d coords / d inverse depth): only the residual across it
    is gated, since a wrong depth — a new keyframe's flat start, a biased prior — errs along it and must stay
    in the BA to be corrected. `gate_ratio` 0 turns the gate off. Huber then bounds the residual norm
    (threshold `huber_px`).
    """
    # the projection on the epipolar direction and the `used` test are element-wise ops on the two coordinates, not
    # reductions over the last axis of size 2: 1.5× faster at the window BA's sizes, the same numbers for finite
    # residuals (reprojections keep theirs finite)
    norm = r.norm(dim=-1, keepdim=True)
    if gate_ratio > 0:
        gated = norm
        if epipolar is not None:
            length = epipolar.norm(dim=-1, keepdim=True)
            along = torch.where(length > 1e-9, epipolar / length.clamp(min=1e-12), 0.0)
            along_r = r[..., :1] * along[..., :1] + r[..., 1:] * along[..., 1:]
            gated = (r - along_r * along).norm(dim=-1, keepdim=True)  # zero baseline: the whole residual
        used = torch.maximum(w[..., :1], w[..., 1:]) > 0
        typical = torch.nanmedian(gated.masked_fill(~used, torch.nan).flatten(1), dim=1).values
        limit = torch.clamp(gate_ratio * typical, min=gate_px)
        w = w.masked_fill(gated > limit[:, None, None], 0.0)  # NaN median: no pixel dropped
    return w * (huber_px / norm.clamp(min=huber_px))  # Huber: 1 within huber_px, huber_px / |r| beyond
