"""SE3 pose graph over keyframe poses: relative-pose constraints, Gauss–Newton on a sparse system.

Poses are world-to-camera T (`[..., 7]`, slam_prior.geometry.lie), perturbed on the left, T ← Exp(ξ)·T. An edge
(i, j) measures G_ij = T_j · T_i⁻¹ as Z; its residual is r = Log(Z⁻¹ · T_j · T_i⁻¹) ([v, ω]: pose units, radians),
with the Jacobians d r / d ξ_j ≈ Ad(Z⁻¹) and d r / d ξ_i ≈ −Ad(Z⁻¹ · G_ij) (the left Jacobian of r taken as the
identity: exact at r = 0; each iteration re-linearises).

Written here rather than through GTSAM: the system is a few thousand 6×6 blocks that SciPy's sparse LU solves in
milliseconds, with the same closed-form pose algebra as the BA (no conversion of poses between libraries).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
import torch

from slam_prior.geometry import lie


@dataclass
class RelativePoses:
    """Edges i -> j with their measured G_ij = T_j · T_i⁻¹ (E, 7) and 6×6 information matrices (E, 6, 6)."""

    ii: torch.Tensor
    jj: torch.Tensor
    measured: torch.Tensor
    information: torch.Tensor


def relative_poses(poses: torch.Tensor, ii: torch.Tensor, jj: torch.Tensor) -> torch.Tensor:
    """G_ij = T_j · T_i⁻¹ (E, 7) of world-to-camera poses (N, 7)."""
    M = lie.matrix(poses)
    return lie.from_matrix(M[jj] @ lie.invert_matrix(M[ii]))


def _linearise(poses: torch.Tensor, Z_inv: torch.Tensor, edges: RelativePoses):
    """(r (E, 6), d r / d ξ_i, d r / d ξ_j (E, 6, 6)) at `poses`; Z_inv (E, 4, 4) the inverted measurements."""
    M = lie.matrix(poses)
    G = M[edges.jj] @ lie.invert_matrix(M[edges.ii])
    r = lie.log(lie.from_matrix(Z_inv @ G))
    return r, -lie.adjoint_of_matrix(Z_inv @ G), lie.adjoint_of_matrix(Z_inv)


def residuals(poses: torch.Tensor, edges: RelativePoses) -> torch.Tensor:
    """(E, 6) Log(Z⁻¹ · T_j · T_i⁻¹)."""
    return _linearise(poses, lie.invert_matrix(lie.matrix(edges.measured.to(poses.dtype))), edges)[0]


def _block_entries(a: np.ndarray, b: np.ndarray, blocks: np.ndarray):
    """COO rows, columns and values of 6×6 `blocks` (K, 6, 6) at block positions (a, b) (K,)."""
    shape = (len(a), 6, 6)
    rows = np.broadcast_to(6 * a[:, None, None] + np.arange(6)[None, :, None], shape)
    cols = np.broadcast_to(6 * b[:, None, None] + np.arange(6)[None, None, :], shape)
    return rows.ravel(), cols.ravel(), blocks.ravel()


def optimise_pose_graph(poses: torch.Tensor, edges: RelativePoses, fixed: torch.Tensor, iterations: int = 8,
                        tolerance: float = 1e-9) -> torch.Tensor:
    """Poses (N, 7) that minimise Σ rᵀ·Λ·r over the edges, the `fixed` ones (N,) bool held (at least one: the
    gauge). Stops when the cost falls by less than `tolerance` relative."""
    poses = poses.to(torch.float64).clone()
    n = len(poses)
    free = np.flatnonzero(~fixed.numpy())
    if len(free) == 0 or len(edges.ii) == 0:
        return poses
    index = np.full(n, -1)
    index[free] = np.arange(len(free))
    ends = {"i": index[edges.ii.numpy()], "j": index[edges.jj.numpy()]}
    Lambda = edges.information.to(torch.float64)
    Z_inv = lie.invert_matrix(lie.matrix(edges.measured.to(torch.float64)))
    size = 6 * len(free)
    last = np.inf
    for _ in range(iterations):
        r, Ji, Jj = _linearise(poses, Z_inv, edges)
        cost = float(torch.einsum("ea,eab,eb->", r, Lambda, r))
        if np.isfinite(last) and last - cost <= tolerance * last:
            break
        last = cost
        J = {"i": Ji, "j": Jj}
        entries, rhs = [], np.zeros(size)
        for x in "ij":
            g = -(J[x].transpose(1, 2) @ Lambda @ r[..., None])[..., 0].numpy()
            keep = ends[x] >= 0
            np.add.at(rhs.reshape(-1, 6), ends[x][keep], g[keep])
            for y in "ij":
                H = (J[x].transpose(1, 2) @ Lambda @ J[y]).numpy()
                keep = (ends[x] >= 0) & (ends[y] >= 0)
                entries.append(_block_entries(ends[x][keep], ends[y][keep], H[keep]))
        rows, cols, values = (np.concatenate(part) for part in zip(*entries, strict=True))
        H = scipy.sparse.coo_matrix((values, (rows, cols)), shape=(size, size)).tocsc()  # duplicates summed
        step = scipy.sparse.linalg.spsolve(H + scipy.sparse.identity(size, format="csc") * 1e-9, rhs)
        xi = torch.zeros(n, 6, dtype=torch.float64)
        xi[free] = torch.from_numpy(step.reshape(-1, 6))
        poses = lie.retract(poses, xi)
    return poses
