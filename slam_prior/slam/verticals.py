"""Residuals that hold each keyframe's camera to the world's vertical measured in its image (geometry/vertical.py).

What they are for: the dense BA constrains keyframe poses relative to each other, so a small pitch bias per
keyframe adds up along a drive (the 5 km synthetic loop climbed 50 m on its far side with 3° of pitch error).
The world's up direction g is the same for every keyframe, and a keyframe whose image shows vertical lines
measures it in its own frame, u. The residual r = R_cw·g − u (about the angle between them, in radians, for
unit vectors) ties each such keyframe's roll and pitch to one direction; heading stays free. One keyframe's
measurement (~0.2° on the synthetic drives) is far weaker than its flow to its neighbours, so the residual does
little to a keyframe's pose relative to the ones beside it and holds what accumulates over hundreds of them.

g is the mean of R_wc·u over the first `anchor` measured keyframes at their current poses: the world frame is
the first camera's, so the start fixes which way is up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from slam_prior.geometry import lie
from slam_prior.geometry.vertical import VerticalOptions


@dataclass
class VerticalPriorOptions:
    """How vertical directions enter the BA (the detection settings in `lines`)."""

    weight: float = 1e4  # on |R_cw·g − u|² (rad²); 1e4: a 0.01 rad (0.57°) residual costs as 1 px² of flow
    huber_deg: float = 1.0  # Huber threshold on the residual's angle
    gate_deg: float = 5.0  # measurements farther than this from g at the current pose are left out
    anchor: int = 20  # measured keyframes whose mean direction defines g
    lines: VerticalOptions = field(default_factory=VerticalOptions)


@dataclass
class Verticals:
    """Measured up directions `measured` (K, 3) of keyframes `index` (K,), the world's up `world_up` (3,)."""

    index: torch.Tensor
    measured: torch.Tensor
    world_up: torch.Tensor
    weight: float
    huber: float  # radians


def world_up(poses: torch.Tensor, measured: torch.Tensor, anchor: int) -> torch.Tensor | None:
    """g (3,): the normalised mean of R_wc·u over the first `anchor` rows of world-to-camera poses (K, 7) and
    their measured directions (K, 3); None without any."""
    if not len(measured):
        return None
    R = lie.matrix(poses[:anchor])[:, :3, :3]
    mean = (R.transpose(1, 2) @ measured[:anchor, :, None].to(R.dtype))[..., 0].mean(0)
    return mean / mean.norm()


def vertical_constraints(poses: torch.Tensor, measured: torch.Tensor, first: int, options: VerticalPriorOptions
                         ) -> Verticals | None:
    """The residuals of keyframes first..N−1 (indices from `first`) for keyframe poses (N, 7) with measured
    directions (N, 3), NaN where none; g from the first measured keyframes of all N. None without any."""
    measured_at = torch.nonzero(torch.isfinite(measured).all(1)).flatten()
    anchors = measured_at[: options.anchor]
    g = world_up(poses[anchors], measured[anchors], options.anchor)
    index = measured_at[measured_at >= first]
    if g is None or not len(index):
        return None
    predicted = (lie.matrix(poses[index])[:, :3, :3] @ g)
    cosine = (predicted * measured[index].to(predicted.dtype)).sum(1)
    keep = cosine >= math.cos(math.radians(options.gate_deg))
    return Verticals(index[keep] - first, measured[index][keep].to(torch.float64), g, options.weight,
                     math.radians(options.huber_deg))


def linearise_verticals(poses: torch.Tensor, verticals: Verticals
                        ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Residuals r (K, 3), Jacobians J (K, 3, 6) under the BA's left update T ← Exp(ξ)·T (R ← Exp(ω)·R moves
    p = R·g by ω × p = −[p]× ω; the translation not at all) and Huber factors (K,)."""
    R = lie.matrix(poses[verticals.index])[:, :3, :3]
    p = R @ verticals.world_up.to(R.dtype)
    r = p - verticals.measured
    J = torch.zeros(len(r), 3, 6, dtype=poses.dtype)
    x, y, z = p.unbind(-1)
    zero = torch.zeros_like(x)
    J[:, :, 3:] = -torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(-1, 3, 3)
    robust = torch.clamp(verticals.huber / r.norm(dim=1).clamp(min=1e-12), max=1.0)
    return r, J, robust
