"""Dense projective operations for the bundle adjustment, with analytic Jacobians.

A pixel (u, v) of frame i with inverse depth d is the homogeneous point X = [x, y, 1, d],
x = (u − cx)/fx, y = (v − cy)/fy. Poses are world-to-camera T_cw (`[..., 7]`, see lie.py), so the
relative pose from frame i to frame j is G_ij = T_j · T_i⁻¹ and X_j = G_ij X. Jacobians are taken
with respect to left perturbations T ← Exp(ξ)·T, ξ = [v, ω], and with respect to d.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from slam_prior.geometry import lie

MIN_DEPTH = 0.2  # z of X_j in homogeneous units (≈ z_j / z_i); closer points are not used


@dataclass
class Reprojection:
    """Pixels of frame i (per edge) seen in frame j, at the resolution of the intrinsics."""

    coords: torch.Tensor  # (E, H, W, 2) pixel coordinates (u, v) in frame j
    valid: torch.Tensor  # (E, H, W) bool: in front of camera j
    Jj: torch.Tensor | None = None  # (E, H, W, 2, 6) d coords / d ξ_j
    Jd: torch.Tensor | None = None  # (E, H, W, 2) d coords / d d_i
    adjoint: torch.Tensor | None = None  # (E, 6, 6) Ad(G_ij); d coords / d ξ_i = −Jj · Ad(G_ij)

    @property
    def Ji(self) -> torch.Tensor:
        """(E, H, W, 2, 6) d coords / d ξ_i."""
        return -torch.einsum("ehwcx,exy->ehwcy", self.Jj, self.adjoint)


def pixel_grid(height: int, width: int, dtype=torch.float64, device=None) -> torch.Tensor:
    """(H, W, 2) pixel-centre coordinates (u, v) (torch; the numpy twin is `camera.pixel_coordinates`)."""
    v, u = torch.meshgrid(
        torch.arange(height, dtype=dtype, device=device),
        torch.arange(width, dtype=dtype, device=device),
        indexing="ij",
    )
    return torch.stack([u, v], dim=-1)


def normalized_coordinates(height: int, width: int, intrinsics: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """x = (u − cx)/fx and y = (v − cy)/fy of every pixel: intrinsics (..., 4) [fx, fy, cx, cy] → two
    (..., H, W) tensors of the intrinsics' dtype (the torch form of `Pinhole.ray_axes`)."""
    grid = pixel_grid(height, width, intrinsics.dtype, intrinsics.device)
    k = intrinsics[..., None, None, :]
    return (grid[..., 0] - k[..., 2]) / k[..., 0], (grid[..., 1] - k[..., 3]) / k[..., 1]


def backproject(disps: torch.Tensor, intrinsics: torch.Tensor) -> torch.Tensor:
    """Inverse depth maps (..., H, W) and [fx, fy, cx, cy] -> homogeneous points (..., H, W, 4)."""
    x, y = normalized_coordinates(disps.shape[-2], disps.shape[-1], intrinsics.to(disps))
    return torch.stack([x.expand_as(disps), y.expand_as(disps), torch.ones_like(disps), disps], dim=-1)


def reproject(
    poses: torch.Tensor,
    disps: torch.Tensor,
    intrinsics: torch.Tensor,
    ii: torch.Tensor,
    jj: torch.Tensor,
    jacobians: bool = False,
) -> Reprojection:
    """Project the pixels of frames `ii` into frames `jj`.

    poses (N, 7) world-to-camera; disps (N, H, W) inverse depth (1/m, or scale-free units);
    intrinsics [fx, fy, cx, cy] at the resolution of `disps`; ii, jj (E,) frame indices.
    """
    fx, fy, cx, cy = intrinsics
    Mw = lie.matrix(poses)
    M = Mw[jj] @ lie.invert_matrix(Mw[ii])  # G_ij = T_j · T_i⁻¹
    R, t = M[:, :3, :3], M[:, :3, 3]
    Xi = backproject(disps[ii], intrinsics)
    XYZ = torch.einsum("eab,ehwb->ehwa", R, Xi[..., :3]) + t[:, None, None, :] * Xi[..., 3:4]
    X, Y, Z = XYZ.unbind(-1)
    valid = (Z > MIN_DEPTH) & torch.isfinite(Z)
    iz = torch.where(valid, 1.0 / Z.clamp(min=MIN_DEPTH), torch.zeros_like(Z))
    coords = torch.stack([fx * X * iz + cx, fy * Y * iz + cy], dim=-1)
    if not jacobians:
        return Reprojection(coords, valid)

    W = Xi[..., 3]
    iz2 = iz * iz
    # written into one tensor rather than stacked (the stacks' copies took a third of the time)
    Jj = torch.empty(Z.shape + (2, 6), dtype=Z.dtype, device=Z.device)
    Ju, Jv = Jj[..., 0, :], Jj[..., 1, :]  # the rows of d u / d ξ_j and d v / d ξ_j
    Ju[..., 0], Ju[..., 1], Ju[..., 2] = fx * W * iz, 0.0, -fx * X * W * iz2
    Ju[..., 3], Ju[..., 4], Ju[..., 5] = -fx * X * Y * iz2, fx * (1 + X * X * iz2), -fx * Y * iz
    Jv[..., 0], Jv[..., 1], Jv[..., 2] = 0.0, fy * W * iz, -fy * Y * W * iz2
    Jv[..., 3], Jv[..., 4], Jv[..., 5] = -fy * (1 + Y * Y * iz2), fy * X * Y * iz2, fy * X * iz
    tx, ty, tz = (t[:, k, None, None] for k in range(3))
    Jd = torch.stack([fx * (tx * iz - X * tz * iz2), fy * (ty * iz - Y * tz * iz2)], dim=-1)
    return Reprojection(coords, valid, Jj, Jd, lie.adjoint_of_matrix(M))


def induced_flow(poses, disps, intrinsics, ii, jj) -> tuple[torch.Tensor, torch.Tensor]:
    """Flow (E, H, W, 2) in pixels induced by the current poses and depths, and its validity mask."""
    rep = reproject(poses, disps, intrinsics, ii, jj)
    grid = pixel_grid(disps.shape[-2], disps.shape[-1], disps.dtype, disps.device)
    return rep.coords - grid, rep.valid
