"""Motion-only Gauss–Newton: the pose of one frame against a keyframe whose pose and depth are fixed."""

from __future__ import annotations

import torch

from slam_prior.geometry import lie
from slam_prior.geometry.projective import reproject
from slam_prior.slam.ba import BAOptions
from slam_prior.slam.robust import robust_weights


def refine_pose(
    key_pose: torch.Tensor,
    key_disps: torch.Tensor,
    intrinsics: torch.Tensor,
    pose: torch.Tensor,
    target: torch.Tensor,
    weight: torch.Tensor,
    iterations: int = 4,
    robust: BAOptions | None = None,
    damping: float = 1e-4,
    tolerance: float = 1e-5,
) -> torch.Tensor:
    """Pose (7,) world-to-camera of the frame in which the keyframe's pixels land at `target` (h, w, 2).

    Residuals are weighted with the BA's Huber threshold and moving-object gate (`robust`, default
    BAOptions(); the keyframe's depth is fixed here, so the whole residual is gated).
    Stops early once a step's norm ([v, ω], pose units and radians) is below `tolerance`: Gauss–Newton
    converges quadratically here, so what remains is far smaller still.
    """
    robust = robust or BAOptions()
    ii, jj = torch.tensor([0]), torch.tensor([1])
    for _ in range(iterations):
        rep = reproject(torch.stack([key_pose, pose]), key_disps[None].expand(2, -1, -1), intrinsics, ii, jj,
                        jacobians=True)
        r = (target - rep.coords[0]).reshape(-1, 2)
        w = robust_weights(r[None], (weight * rep.valid[0, ..., None]).reshape(1, -1, 2), robust.huber_px,
                           robust.gate_ratio, robust.gate_px)[0]
        r = torch.where(w > 0, r, torch.zeros_like(r))
        J = rep.Jj[0].reshape(-1, 6)  # (2P, 6): both axes of every pixel
        wJt = (w.reshape(-1, 1) * J).T
        H = wJt @ J
        g = wJt @ r.reshape(-1)
        H = H + damping * torch.diag(torch.diagonal(H)) + 1e-9 * torch.eye(6, dtype=H.dtype)
        step = torch.linalg.solve(H, g)
        pose = lie.retract(pose, step)
        if float(step.norm()) < tolerance:
            break
    return pose
