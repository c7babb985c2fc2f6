"""Residuals on the length of a keyframe pair's baseline: r = (|t_ab| − L) / L for the relative pose
G_ab = T_b · T_a⁻¹ (world-to-camera poses), with its Jacobian under the BA's left updates Exp(ξ)·T.

What they are for: a road plane found between keyframes a and b puts the camera at h (in the BA's units) above
the road; at the known camera height H the pair's baseline is L = |t_ab| · H / h metres. An inverse-depth prior
on the road pins the road's depths, but the BA down-weights the close road's flow, so the poses would follow the
free depths elsewhere; this residual ties the translation itself to the metric scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from slam_prior.geometry import lie


@dataclass
class Baselines:
    """Metric baseline lengths L (K,) of keyframe pairs (ii, jj) with weight `weight` on the relative residual."""

    ii: torch.Tensor
    jj: torch.Tensor
    length: torch.Tensor
    weight: float

    def select(self, lo: int, hi: int) -> Baselines:
        """The pairs with both keyframes in lo..hi, re-indexed from lo."""
        keep = (self.ii >= lo) & (self.jj >= lo) & (self.ii <= hi) & (self.jj <= hi)
        return Baselines(self.ii[keep] - lo, self.jj[keep] - lo, self.length[keep], self.weight)


def linearise_baselines(poses: torch.Tensor, baselines: Baselines) -> tuple[torch.Tensor, torch.Tensor]:
    """Residuals r (K,) and Jacobians J (K, 12) — columns [ξ_a (v, ω), ξ_b (v, ω)] — of the baseline lengths.

    Under T_b ← Exp(ξ_b)·T_b the translation of G_ab moves by v_b + ω_b × t; under T_a ← Exp(ξ_a)·T_a by
    −R_ab·v_a (first order); |t| moves by t̂ · dt."""
    M = lie.matrix(poses)
    G = M[baselines.jj] @ lie.invert_matrix(M[baselines.ii])
    R, t = G[:, :3, :3], G[:, :3, 3]
    norm = t.norm(dim=-1).clamp(min=1e-12)
    direction = t / norm[:, None]
    length = baselines.length.to(poses.dtype)
    r = (norm - length) / length
    J = torch.zeros(len(r), 12, dtype=poses.dtype)
    J[:, 0:3] = -(direction[:, None, :] @ R)[:, 0] / length[:, None]
    J[:, 6:9] = direction / length[:, None]
    J[:, 9:12] = torch.linalg.cross(t, direction) / length[:, None]  # d|t|/dω_b = t̂ · (−[t]×) = (t × t̂)ᵀ
    return r, J
