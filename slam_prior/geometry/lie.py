"""SE3 poses as torch tensors `[..., 7]` = [tx, ty, tz, qx, qy, qz, qw], tangent `[..., 6]` = [v, ω].

exp / log / compose / inverse go through pypose (a SlamSystem may run them through princeton-vl lietorch
instead, see slam/se3_library.py); the operations of the BA inner loop are closed forms written here.
Perturbations are applied on the left, as in DROID-SLAM: T ← Exp(ξ)·T.
"""

from __future__ import annotations

import torch


def _pp():
    import pypose

    return pypose


def identity(n: int, dtype=torch.float64, device=None) -> torch.Tensor:
    """(n, 7) identity poses."""
    out = torch.zeros(n, 7, dtype=dtype, device=device)
    out[:, 6] = 1.0
    return out


def exp(xi: torch.Tensor) -> torch.Tensor:
    """Tangent [..., 6] ([v, ω]) -> pose [..., 7]."""
    return _pp().se3(xi).Exp().tensor()


def log(T: torch.Tensor) -> torch.Tensor:
    """Pose [..., 7] -> tangent [..., 6] ([v, ω])."""
    return _pp().SE3(T).Log().tensor()


def compose(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """A·B for poses [..., 7] (broadcasting)."""
    pp = _pp()
    return (pp.SE3(A) * pp.SE3(B)).tensor()


def inverse(T: torch.Tensor) -> torch.Tensor:
    """T⁻¹ for poses [..., 7]."""
    return _pp().SE3(T).Inv().tensor()


def matrix(T: torch.Tensor) -> torch.Tensor:
    """Poses [..., 7] -> homogeneous matrices [..., 4, 4].

    Written out rather than through pypose's `matrix()`, which acts on an identity batch and costs about
    a millisecond a call — too much in the inner loop of the BA.
    """
    q = T[..., 3:] / T[..., 3:].norm(dim=-1, keepdim=True)
    x, y, z, w = q.unbind(-1)
    R = torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ], dim=-1).reshape(T.shape[:-1] + (3, 3))
    out = torch.zeros(T.shape[:-1] + (4, 4), dtype=T.dtype, device=T.device)
    out[..., :3, :3] = R
    out[..., :3, 3] = T[..., :3]
    out[..., 3, 3] = 1.0
    return out


def from_matrix(M: torch.Tensor) -> torch.Tensor:
    """Homogeneous matrices [..., 4, 4] (rotation orthonormal) -> poses [..., 7]."""
    return _pp().mat2SE3(M, check=False).tensor()


def invert_matrix(M: torch.Tensor) -> torch.Tensor:
    """Inverse of rigid homogeneous matrices [..., 4, 4] (Rᵀ, −Rᵀt)."""
    out = torch.zeros_like(M)
    Rt = M[..., :3, :3].transpose(-1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ M[..., :3, 3:4])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def retract(T: torch.Tensor, xi: torch.Tensor) -> torch.Tensor:
    """Left update Exp(ξ)·T for poses [..., 7] and tangents [..., 6] ([v, ω]).

    Written out: the BA and the motion-only fit call this on a handful of poses per iteration, where
    pypose's two calls (Exp, then the product) cost about 2.5 ms against ~0.1 ms.
    """
    v, w = xi[..., :3], xi[..., 3:]
    theta2 = (w * w).sum(-1, keepdim=True)
    theta = theta2.sqrt()
    small = theta < 1e-4
    safe = torch.where(small, torch.ones_like(theta), theta)
    # Taylor series below 1e-4 rad (error < 1e-17)
    half_sinc = torch.where(small, 0.5 - theta2 / 48.0, torch.sin(0.5 * safe) / safe)
    a = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(safe)) / (safe * safe))
    b = torch.where(small, 1.0 / 6.0 - theta2 / 120.0, (safe - torch.sin(safe)) / (safe * safe * safe))
    wv = torch.linalg.cross(w, v)
    t1 = v + a * wv + b * torch.linalg.cross(w, wv)  # V(ω) v
    q1 = torch.cat([half_sinc * w, torch.cos(0.5 * theta)], dim=-1)
    R1 = matrix(torch.cat([t1, q1], dim=-1))[..., :3, :3]
    t = (R1 @ T[..., :3, None])[..., 0] + t1
    x1, y1, z1, w1 = q1.unbind(-1)
    x2, y2, z2, w2 = T[..., 3:].unbind(-1)
    q = torch.stack([
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
    ], dim=-1)
    return torch.cat([t, q], dim=-1)


def hat(w: torch.Tensor) -> torch.Tensor:
    """[..., 3] -> skew-symmetric [..., 3, 3] with hat(w) @ x = w × x."""
    z = torch.zeros_like(w[..., 0])
    return torch.stack(
        [z, -w[..., 2], w[..., 1], w[..., 2], z, -w[..., 0], -w[..., 1], w[..., 0], z], dim=-1
    ).reshape(w.shape[:-1] + (3, 3))


def adjoint(T: torch.Tensor) -> torch.Tensor:
    """6×6 adjoint [..., 6, 6] of poses [..., 7] for the [v, ω] tangent: T·Exp(ξ)·T⁻¹ = Exp(Ad_T ξ).

    Ad_T = [[R, t^ R], [0, R]]. Built by hand because pypose exposes only the action of the adjoint
    (and its `AdjT` is not the transpose DROID-SLAM's Jacobian chain needs).
    """
    return adjoint_of_matrix(matrix(T))


def adjoint_of_matrix(M: torch.Tensor) -> torch.Tensor:
    """The 6×6 adjoint (see `adjoint`) of homogeneous matrices [..., 4, 4]."""
    R, t = M[..., :3, :3], M[..., :3, 3]
    out = torch.zeros(M.shape[:-2] + (6, 6), dtype=M.dtype, device=M.device)
    out[..., :3, :3] = R
    out[..., :3, 3:] = hat(t) @ R
    out[..., 3:, 3:] = R
    return out
