"""Surface normals from z-depth maps: a plane fitted to each pixel's k×k neighbourhood of 3-D points.

Depth B×1×H×W (any length unit; 0 or non-finite = invalid), intrinsics B×4 or 4 (fx, fy, cx, cy in
pixels of that depth map). Normals are unit vectors B×3×H×W in the OpenCV camera frame, facing the
camera (n · X < 0), 0 where invalid. Scaling the depth leaves the normals unchanged.

The plane fit is written by hand (no library offers a batched, differentiable, masked one): with the
centred scatter matrix C of the window's points, whose eigenvalues are λ1 ≥ λ2 ≥ λ3, the adjugate is
adj(C) = Σ λj λk e_i e_iᵀ, dominated by λ1 λ2 e3 e3ᵀ when the points are near a plane. So
n ∝ adj(C) · (−X̄) is the least-squares plane normal e3, oriented towards the camera, without an
eigendecomposition or a division (finite gradients even for exactly planar windows).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from slam_prior.errors import SlamPriorError
from slam_prior.geometry.projective import normalized_coordinates


def intrinsics_tensor(intrinsics, batch: int, like: torch.Tensor) -> torch.Tensor:
    """(fx, fy, cx, cy) as a B×4 tensor of `like`'s dtype and device; accepts 4 or B×4 values."""
    k = torch.as_tensor(intrinsics, dtype=like.dtype, device=like.device)
    if k.shape == (4,):
        k = k.expand(batch, 4)
    if k.shape != (batch, 4):
        raise SlamPriorError(f"intrinsics must be (fx, fy, cx, cy) or B×4 for a batch of {batch}, got {tuple(k.shape)}")
    return k


def depth_to_points(depth: torch.Tensor, intrinsics) -> torch.Tensor:
    """z-depth B×1×H×W → camera-frame points B×3×H×W (the depth's unit)."""
    _check_depth(depth)
    b, _, h, w = depth.shape
    x, y = normalized_coordinates(h, w, intrinsics_tensor(intrinsics, b, depth))
    return torch.stack([x, y, torch.ones_like(x)], dim=1) * depth


def valid_depth(depth: torch.Tensor) -> torch.Tensor:
    """B×1×H×W bool: finite and positive."""
    return torch.isfinite(depth) & (depth > 0)


def depth_to_normal(depth: torch.Tensor, intrinsics, window: int = 3) -> tuple[torch.Tensor, torch.Tensor]:
    """(normals B×3×H×W, valid B×1×H×W bool) from z-depth B×1×H×W and intrinsics.

    A pixel is valid when every depth of its `window`×`window` neighbourhood (odd, ≥ 3) is valid and
    the neighbourhood is not degenerate (collinear or a single point).
    """
    if window < 3 or window % 2 == 0:
        raise SlamPriorError(f"depth_to_normal: window must be an odd number ≥ 3, got {window}")
    ok = valid_depth(depth)
    safe = torch.where(ok, depth, torch.ones_like(depth))  # keeps NaN/inf out of the sums (and gradients)
    points = depth_to_points(safe, intrinsics)
    b, _, h, w = depth.shape
    pad = window // 2
    mean, scatter = _window_scatter(points, window)
    cxx, _, _, cyy, _, czz = scatter
    raw = _adjugate_times(scatter, -mean)
    tiny = torch.finfo(raw.dtype).tiny  # clamped before the square roots: finite gradients at 0
    length = raw.square().sum(dim=1, keepdim=True).clamp_min(tiny).sqrt()
    scale = (cxx + cyy + czz)[:, None] ** 2 * mean.square().sum(dim=1, keepdim=True).clamp_min(tiny).sqrt()
    whole_window = _box_sum((~ok).to(depth.dtype), window) < 0.5  # no invalid depth in the window
    inside = torch.zeros_like(ok)
    inside[..., pad : h - pad, pad : w - pad] = True  # the window lies in the image
    valid = whole_window & inside & (length > 1e-10 * scale) & ok
    normal = raw / torch.where(valid, length, torch.ones_like(length))
    return normal * valid, valid


def _window_scatter(points: torch.Tensor, window: int):
    """(mean B×3×H×W, the six distinct entries of the centred scatter matrix, each B×H×W) of every pixel's
    window×window neighbourhood of points B×3×H×W (zero points beyond the border)."""
    mean, scatter = _WindowScatter.apply(points, window)
    return mean, scatter.unbind(dim=1)


class _WindowScatter(torch.autograd.Function):
    """Window means and scatter entries (xx, xy, xz, yy, yz, zz) as B×3×H×W and B×6×H×W, with a hand-written
    backward: autograd through the forward's 9·18 elementwise operations took ~3× the forward's time.

    Forward: accumulated over the window's shifts from the offsets q to the centre point,
    C = Σ q qᵀ − n q̄ q̄ᵀ: the offsets are small, so nothing cancels as with moments of the points
    themselves (Σ p pᵀ − n p̄ p̄ᵀ loses ~4 digits at 100 m), and no window×window copy of the points is
    made (an unfold and the ops on it took 1.5× as long on the 2-core CPU at 4×168×280).

    Backward: a point t of the windows c gets Σ_c [G_c (p_t − p̄_c) + ∂L/∂p̄_c / n], where G_c is ∂L/∂C_c
    with a doubled diagonal (∂C/∂p̄ vanishes, as Σ (p − p̄) = 0). Written as (Σ_c G_c) p_t − Σ_c (G_c p̄_c −
    ∂L/∂p̄_c / n), two box sums; the cancellation between the two terms costs float32 digits in the
    gradient only (relative ~1e-5 at 100 m), never in the forward values.
    """

    @staticmethod
    def forward(ctx, points: torch.Tensor, window: int):
        h, w = points.shape[-2:]
        pad = window // 2
        padded = F.pad(points, (pad, pad, pad, pad))
        n = window * window
        sums = None  # x, y, z, xx, xy, xz, yy, yz, zz of the offsets, accumulated in place (no graph here)
        for di in range(window):
            for dj in range(window):
                if di == dj == pad:
                    continue  # the centre's offset is zero
                x, y, z = (padded[..., di : di + h, dj : dj + w] - points).unbind(dim=1)
                products = ((x, x), (x, y), (x, z), (y, y), (y, z), (z, z))
                if sums is None:
                    sums = [x.clone(), y.clone(), z.clone()] + [a * b for a, b in products]
                    continue
                for total, value in zip(sums[:3], (x, y, z), strict=True):
                    total += value
                for total, (a, b) in zip(sums[3:], products, strict=True):
                    total.addcmul_(a, b)
        sx, sy, sz, cxx, cxy, cxz, cyy, cyz, czz = sums
        mx, my, mz = sx / n, sy / n, sz / n
        scatter = torch.stack([cxx - n * mx * mx, cxy - n * mx * my, cxz - n * mx * mz,
                               cyy - n * my * my, cyz - n * my * mz, czz - n * mz * mz], dim=1)
        mean = points + torch.stack([mx, my, mz], dim=1)
        ctx.window = window
        ctx.save_for_backward(points, mean)
        return mean, scatter

    @staticmethod
    def backward(ctx, grad_mean: torch.Tensor | None, grad_scatter: torch.Tensor | None):
        points, mean = ctx.saved_tensors
        window = ctx.window
        if grad_mean is None:
            grad_mean = torch.zeros_like(mean)
        if grad_scatter is None:
            grad_scatter = mean.new_zeros(mean.shape[0], 6, *mean.shape[2:])
        gxx, gxy, gxz, gyy, gyz, gzz = grad_scatter.unbind(dim=1)
        rows = ((2 * gxx, gxy, gxz), (gxy, 2 * gyy, gyz), (gxz, gyz, 2 * gzz))  # G with a doubled diagonal
        mx, my, mz = mean.unbind(dim=1)
        offset = [g0 * mx + g1 * my + g2 * mz for g0, g1, g2 in rows]  # G p̄ − ∂L/∂p̄ / n
        offset = torch.stack(offset, dim=1) - grad_mean / (window * window)
        coefficients = torch.stack([2 * gxx, gxy, gxz, 2 * gyy, gyz, 2 * gzz], dim=1)
        sums = _box_sum(torch.cat([coefficients, offset], dim=1), window)
        sxx, sxy, sxz, syy, syz, szz, ox, oy, oz = sums.unbind(dim=1)
        x, y, z = points.unbind(dim=1)
        grad = torch.stack([sxx * x + sxy * y + sxz * z - ox, sxy * x + syy * y + syz * z - oy,
                            sxz * x + syz * y + szz * z - oz], dim=1)
        return grad, None


def _box_sum(x: torch.Tensor, window: int) -> torch.Tensor:
    """Sum over every pixel's window×window neighbourhood (zeros beyond the border): separable, in place."""
    for dim in (-1, -2):
        acc = x.clone()
        size = x.shape[dim]
        for shift in range(1, window // 2 + 1):
            acc.narrow(dim, shift, size - shift).add_(x.narrow(dim, 0, size - shift))
            acc.narrow(dim, 0, size - shift).add_(x.narrow(dim, shift, size - shift))
        x = acc
    return x


def _adjugate_times(c: tuple[torch.Tensor, ...], v: torch.Tensor) -> torch.Tensor:
    """adj(C) · v for symmetric matrices C given by (c00, c01, c02, c11, c12, c22), each B×H×W, and
    vectors v B×3×H×W."""
    a, b, cc, d, e, f = c
    v0, v1, v2 = v.unbind(dim=1)
    a00, a01, a02 = d * f - e * e, cc * e - b * f, b * e - cc * d
    a11, a12, a22 = a * f - cc * cc, b * cc - a * e, a * d - b * b
    return torch.stack([a00 * v0 + a01 * v1 + a02 * v2, a01 * v0 + a11 * v1 + a12 * v2,
                        a02 * v0 + a12 * v1 + a22 * v2], dim=1)


def _check_depth(depth: torch.Tensor) -> None:
    if not isinstance(depth, torch.Tensor) or depth.ndim != 4 or depth.shape[1] != 1:
        shape = tuple(depth.shape) if isinstance(depth, torch.Tensor) else type(depth).__name__
        raise SlamPriorError(f"depth must be a B×1×H×W tensor, got {shape}")
