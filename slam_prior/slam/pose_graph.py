"""Pose graph over keyframe poses, SE3 (metric runs) or Sim3 (monocular runs, whose scale drifts): relative-pose
constraints, Gauss–Newton on a sparse system.

Poses are world-to-camera, as pypose stores them: SE3 `[..., 7]` = [t, q] (slam_prior.geometry.lie), Sim3
`[..., 8]` = [t, q, s] acting as X ↦ s·R·X + t; perturbed on the left, T ← Exp(ξ)·T. An edge (i, j) measures
G_ij = T_j · T_i⁻¹ as Z; its residual is r = Log(Z⁻¹ · T_j · T_i⁻¹) (SE3: [v, ω]; Sim3: [v, ω, σ], σ the log of
the scale), with the Jacobians d r / d ξ_j ≈ Ad(Z⁻¹) and d r / d ξ_i ≈ −Ad(Z⁻¹ · G_ij) (the left Jacobian of r
taken as the identity: exact at r = 0; each iteration re-linearises).

Written here rather than through GTSAM: the system is a few thousand 6×6 or 7×7 blocks that SciPy's sparse LU
solves in milliseconds, with pypose's group algebra, the BA's own (no conversion of poses between libraries).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pypose as pp
import scipy.sparse
import scipy.sparse.linalg
import torch

GROUPS = {7: (pp.SE3, pp.se3, 6), 8: (pp.Sim3, pp.sim3, 7)}  # pose size -> (group, tangent, degrees of freedom)


@dataclass
class RelativePoses:
    """Edges i -> j with their measured G_ij = T_j · T_i⁻¹ (E, 7) and 6×6 information matrices (E, 6, 6)."""

    ii: torch.Tensor
    jj: torch.Tensor
    measured: torch.Tensor
    information: torch.Tensor


def relative_poses(poses: torch.Tensor, ii: torch.Tensor, jj: torch.Tensor) -> torch.Tensor:
    """G_ij = T_j · T_i⁻¹ (E, 7 or 8) of world-to-camera SE3 (N, 7) or Sim3 (N, 8) poses."""
    group = GROUPS[poses.shape[-1]][0]
    P = group(poses)
    return (P[jj] * P[ii].Inv()).tensor()


def sim3_of(poses: torch.Tensor, scales: torch.Tensor | None = None) -> torch.Tensor:
    """SE3 poses (N, 7) as Sim3 (N, 8) with the given scales (N,) (default 1)."""
    s = torch.ones(poses.shape[:-1], dtype=poses.dtype) if scales is None else scales.to(poses.dtype)
    return torch.cat([poses, s[..., None]], dim=-1)


def _adjoint(X) -> torch.Tensor:
    """(E, d, d) adjoint matrices of group elements X (E,): column k is Ad_X applied to the k-th basis tangent."""
    _, tangent, dof = GROUPS[X.shape[-1]]
    basis = tangent(torch.eye(dof, dtype=X.dtype))
    return X[:, None].Adj(basis[None]).tensor().transpose(1, 2)


def _linearise(poses: torch.Tensor, Z_inv, edges: RelativePoses):
    """(r (E, d), d r / d ξ_i, d r / d ξ_j (E, d, d)) at `poses`; Z_inv (E,) the inverted measurements."""
    P = GROUPS[poses.shape[-1]][0](poses)
    E = Z_inv * (P[edges.jj] * P[edges.ii].Inv())
    return E.Log().tensor(), -_adjoint(E), _adjoint(Z_inv)


def _inverted_measurements(edges: RelativePoses, dtype):
    return GROUPS[edges.measured.shape[-1]][0](edges.measured.to(dtype)).Inv()


def residuals(poses: torch.Tensor, edges: RelativePoses) -> torch.Tensor:
    """(E, d) Log(Z⁻¹ · T_j · T_i⁻¹)."""
    return _linearise(poses, _inverted_measurements(edges, poses.dtype), edges)[0]


def _block_entries(a: np.ndarray, b: np.ndarray, blocks: np.ndarray):
    """COO rows, columns and values of d×d `blocks` (K, d, d) at block positions (a, b) (K,)."""
    d = blocks.shape[-1]
    shape = (len(a), d, d)
    rows = np.broadcast_to(d * a[:, None, None] + np.arange(d)[None, :, None], shape)
    cols = np.broadcast_to(d * b[:, None, None] + np.arange(d)[None, None, :], shape)
    return rows.ravel(), cols.ravel(), blocks.ravel()


def optimise_pose_graph(poses: torch.Tensor, edges: RelativePoses, fixed: torch.Tensor, iterations: int = 8,
                        tolerance: float = 1e-9) -> torch.Tensor:
    """Poses (N, 7: SE3, or N, 8: Sim3) that minimise Σ rᵀ·Λ·r over the edges (measured in the same group,
    information (E, d, d)), the `fixed` ones (N,) bool held (at least one: the gauge). Stops when the cost falls by
    less than `tolerance` relative."""
    poses = poses.to(torch.float64).clone()
    n = len(poses)
    free = np.flatnonzero(~fixed.numpy())
    if len(free) == 0 or len(edges.ii) == 0:
        return poses
    index = np.full(n, -1)
    index[free] = np.arange(len(free))
    ends = {"i": index[edges.ii.numpy()], "j": index[edges.jj.numpy()]}
    group, tangent, dof = GROUPS[poses.shape[-1]]
    Lambda = edges.information.to(torch.float64)
    Z_inv = _inverted_measurements(edges, torch.float64)
    size = dof * len(free)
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
            np.add.at(rhs.reshape(-1, dof), ends[x][keep], g[keep])
            for y in "ij":
                H = (J[x].transpose(1, 2) @ Lambda @ J[y]).numpy()
                keep = (ends[x] >= 0) & (ends[y] >= 0)
                entries.append(_block_entries(ends[x][keep], ends[y][keep], H[keep]))
        rows, cols, values = (np.concatenate(part) for part in zip(*entries, strict=True))
        H = scipy.sparse.coo_matrix((values, (rows, cols)), shape=(size, size)).tocsc()  # duplicates summed
        step = scipy.sparse.linalg.spsolve(H + scipy.sparse.identity(size, format="csc") * 1e-9, rhs)
        xi = torch.zeros(n, dof, dtype=torch.float64)
        xi[free] = torch.from_numpy(step.reshape(-1, dof))
        poses = (tangent(xi).Exp() * group(poses)).tensor()
    return poses
