"""Dense bundle adjustment over keyframe poses and per-pixel inverse depth, in float64.

Residual r = target − reproject(pose_i, pose_j, d_i), weighted per axis (and by a Huber factor).
Damped Gauss–Newton: the inverse-depth block C is diagonal and is eliminated with the Schur
complement, S = B − E C⁻¹ Eᵀ, a sparse 6N×6N system (pose_system.py). Where a depth prior is valid the
residual α·(log d − log d_prior)², under a Huber loss beyond `prior_huber`, takes the place of the depth damping
(DROID-SLAM's RGB-D mode). In the log: a learned prior's error is multiplicative (log-normal about the truth),
and the scale the BA shares among many pixels is then the geometric mean of their priors, unbiased; weighting
(d − d_prior)² by 1 / d_prior² instead, the scale came out e^{1.5σ²} too large for a log error σ (9 % at σ = 0.3
on the test world). The Huber loss: the log's curvature α / d² grows without bound where the BA puts a pixel
far behind its prior; without it, the held-out drive's tiny-synth + camera height run (tiny-synth's depth is
20–37 % off in places) went from 2.52 to 4.54 % t_rel (eval/results/prior_noise_bias.md).

Written by hand because no library solves this structured problem on the CPU (DROID-SLAM's kernel is
CUDA only). E is never formed: the depth of frame i appears only in the edges leaving i, so
E C⁻¹ Eᵀ is a sum over pairs of edges that share their source frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from slam_prior.geometry import lie
from slam_prior.geometry.projective import reproject
from slam_prior.slam.baseline import Baselines, linearise_baselines
from slam_prior.slam.pose_system import PoseSystem
from slam_prior.slam.robust import robust_weights
from slam_prior.slam.verticals import Verticals, linearise_verticals


@dataclass
class BAOptions:
    """Solver settings. Residuals are in pixels at the BA resolution."""

    iterations: int = 2
    huber_px: float = 2.0  # Huber threshold on the residual norm
    prior_huber: float = 0.2  # Huber threshold on the prior's log residual |log d − log d_prior| (0.2: 22 % off)
    gate_ratio: float = 4.0  # pixels beyond this × their edge's median residual (and gate_px) are dropped:
    gate_px: float = 4.0  # moving objects (slam/robust.py); gate_ratio 0 turns it off
    lm: float = 1e-4  # Levenberg–Marquardt factor on the diagonals
    eta: float = 1e-3  # inverse-depth damping where no prior is valid
    min_disp: float = 1e-4  # inverse depth is kept above this
    edge_chunk: int = 96  # edges linearised at once (memory bound)
    linearise_dtype: torch.dtype = torch.float32  # residuals and Jacobians; the normal equations, the
    # Schur complement and the solve are always float64
    baseline_weight: float = 1000.0  # weight of a relative baseline-length residual (slam/baseline.py)


def _source_chunks(ii: torch.Tensor, size: int) -> list[torch.Tensor]:
    """Edge index sets, each holding every edge of its source frames, about `size` edges each."""
    order = torch.argsort(ii, stable=True)
    sources, counts = torch.unique_consecutive(ii[order], return_counts=True)
    chunks, current, n = [], [], 0
    start = 0
    for count in counts.tolist():
        current.append(order[start:start + count])
        start += count
        n += count
        if n >= size:
            chunks.append(torch.cat(current))
            current, n = [], 0
    if current:
        chunks.append(torch.cat(current))
    return chunks


def _linearise(poses, disps, intr, ii, jj, target, weight, opt: BAOptions, dtype):
    """Per-edge Jacobian products for one chunk of edges, computed in `dtype`, returned in float64.

    Returns H (E, 12, 12) and g (E, 12) of the edge's two poses [ξ_i, ξ_j], the depth-pose products of the
    j side Ej (E, P, 6) with the map B (E, 6, 6) to the i side (a pixel's full row is [Ej·B, Ej]), the depth
    diagonal Ck and gradient wk (E, P) and the weighted cost.
    """
    poses, disps, intr, target, weight = (x.to(dtype) for x in (poses, disps, intr, target, weight))
    rep = reproject(poses, disps, intr, ii, jj, jacobians=True)
    E = len(ii)
    r = (target - rep.coords).reshape(E, -1, 2)
    Jd = rep.Jd.reshape(E, -1, 2)  # d coords / d inverse depth: the direction of the epipolar line
    w = robust_weights(r, (weight * rep.valid[..., None]).reshape(E, -1, 2), opt.huber_px, opt.gate_ratio,
                       opt.gate_px, epipolar=Jd)
    r = torch.where(w > 0, r, torch.zeros_like(r))
    Jj = rep.Jj.reshape(E, -1, 2, 6)
    # d coords / d ξ_i = Jj · B with B = −Ad(G_ij): form the j products once and map them with B
    B = -rep.adjoint
    wJ = w[..., None] * Jj
    flat_wJt = wJ.reshape(E, -1, 6).transpose(1, 2)  # (E, 6, 2P)
    Hjj = flat_wJt @ Jj.reshape(E, -1, 6)
    # one row-vector product per edge, 4x faster than wJᵀ r at these sizes; its float32 rounding depends on the
    # number of edges in the chunk (the step of a problem with a free scale moves by 1e-5 between chunk sizes)
    gj = (r.reshape(E, 1, -1) @ wJ.reshape(E, -1, 6))[:, 0]
    Ej = Jd[..., 0, None] * wJ[..., 0, :] + Jd[..., 1, None] * wJ[..., 1, :]  # (E, P, 6)
    Bt = B.transpose(1, 2)
    H = torch.cat([torch.cat([Bt @ Hjj @ B, Bt @ Hjj], dim=2), torch.cat([Hjj @ B, Hjj], dim=2)], dim=1)
    g = torch.cat([(Bt @ gj[..., None])[..., 0], gj], dim=1)  # (E, 12)
    Ck = (w * Jd * Jd).sum(-1)  # (E, P)
    wk = (w * Jd * r).sum(-1)  # (E, P)
    cost = (w * r * r).sum()
    return tuple(x.double() for x in (H, g, Ej, B, Ck, wk, cost))


def _to_both_sides(q: torch.Tensor, Ba: torch.Tensor, Bb: torch.Tensor) -> torch.Tensor:
    """(K, 12, 12) blocks [[Baᵀ q Bb, Baᵀ q], [q Bb, q]] of j-side products q (K, 6, 6): the products of the
    full rows [Ej_a·Ba, Ej_a] and [Ej_b·Bb, Ej_b] from those of their j sides."""
    qB = q @ Bb
    Bt = Ba.transpose(1, 2)
    return torch.cat([torch.cat([Bt @ qB, Bt @ q], dim=2), torch.cat([qB, q], dim=2)], dim=1)


def _scatter_blocks(S: PoseSystem, rows_a, rows_b, Q):
    """S += the four 6×6 blocks of Q (K, 12, 12) at (row_a, row_b) pairs."""
    for a, ra in enumerate(rows_a):
        for b, rb in enumerate(rows_b):
            S.add(ra, rb, Q[:, 6 * a:6 * a + 6, 6 * b:6 * b + 6])


def _schur_update(S, ci, cj, EjC, Ej, B) -> None:
    """S −= E C⁻¹ Eᵀ for edges (ci, cj): one product per source frame over its edges' pixels, on the 6-wide j
    sides (EjC = Ej / C), expanded to both poses' blocks afterwards, B on the i side (a quarter of the products)."""
    rows_a, rows_b, blocks = [], [], []
    for src in torch.unique(ci).tolist():
        e = torch.nonzero(ci == src).flatten()
        m, P = len(e), Ej.shape[1]
        Cs = EjC[e].permute(0, 2, 1).reshape(m * 6, P)
        Es = Ej[e].permute(0, 2, 1).reshape(m * 6, P)
        q = (Cs @ Es.T).reshape(m, 6, m, 6).permute(0, 2, 1, 3).reshape(m * m, 6, 6)
        a, b = torch.meshgrid(e, e, indexing="ij")
        a, b = a.reshape(-1), b.reshape(-1)
        rows_a.append(a)
        rows_b.append(b)
        blocks.append(_to_both_sides(q, B[a], B[b]))
    ka, kb, Q = torch.cat(rows_a), torch.cat(rows_b), torch.cat(blocks)
    _scatter_blocks(S, (ci[ka], cj[ka]), (ci[kb], cj[kb]), -Q)


def dense_ba(
    poses: torch.Tensor,
    disps: torch.Tensor,
    intrinsics: torch.Tensor,
    ii: torch.Tensor,
    jj: torch.Tensor,
    target: torch.Tensor,
    weight: torch.Tensor,
    fixed: torch.Tensor,
    prior: torch.Tensor | None = None,
    alpha: torch.Tensor | None = None,
    options: BAOptions | None = None,
    baselines: Baselines | None = None,
    verticals: Verticals | None = None,
) -> tuple[torch.Tensor, torch.Tensor, float]:
    """Run Gauss–Newton iterations; return (poses, disps, weighted cost at the last linearisation).

    poses (N, 7) world-to-camera; disps (N, H, W) inverse depth; intrinsics [fx, fy, cx, cy] at the
    BA resolution; ii, jj (E,) edge source / target frames; target (E, H, W, 2) pixel coordinates in
    frame j; weight (E, H, W, 2) ≥ 0; fixed (N,) bool, poses held constant; prior (N, H, W) inverse
    depth, 0 where invalid; alpha (N, H, W) weights of the log residuals; baselines: metric lengths of keyframe pairs'
    translations (slam/baseline.py); verticals: measured up directions (slam/verticals.py). Targets and weights are
    read per chunk of edges in `options.linearise_dtype` (they may be stored in float32); the rest is float64.
    """
    opt = options or BAOptions()
    f64 = torch.float64
    poses, disps = poses.to(f64).clone(), disps.to(f64).clone()
    intr = intrinsics.to(f64)
    N, h, w = disps.shape
    P = h * w
    if prior is not None:
        prior = prior.to(f64).reshape(N, P)
        alpha = (alpha.to(f64) if alpha is not None else torch.ones_like(prior)).reshape(N, P)
        has_prior = (prior > 0) & torch.isfinite(prior) & (alpha > 0)
        prior = torch.where(has_prior, prior, torch.zeros_like(prior))
        alpha = torch.where(has_prior, alpha, torch.zeros_like(alpha))
    free = torch.nonzero(~fixed.to(torch.bool)).flatten()
    chunks = _source_chunks(ii, opt.edge_chunk)
    cost = float("nan")
    for _ in range(opt.iterations):
        S = PoseSystem(N)
        rhs = torch.zeros(N, 6, dtype=f64)
        # no edges leave a frame: only the damping / prior acts on its inverse depth
        C = torch.full((N, P), opt.eta, dtype=f64)
        wd = torch.zeros(N, P, dtype=f64)
        if prior is not None:  # Gauss–Newton on α·huber(log d − log p): J = 1 / d
            d = disps.reshape(N, P)
            r = torch.log(torch.where(has_prior, prior, d) / d)
            robust = alpha * torch.clamp(opt.prior_huber / r.abs().clamp(min=1e-12), max=1.0)
            C = torch.where(has_prior, robust / (d * d), C)
            wd = torch.where(has_prior, robust / d * r, wd)
        cost = 0.0
        cached = {}
        for n, idx in enumerate(chunks):
            ci, cj = ii[idx], jj[idx]
            H, g, Ej, B, Ck, wk, c = _linearise(poses, disps, intr, ci, cj, target[idx], weight[idx], opt,
                                                opt.linearise_dtype)
            cost += float(c)
            _scatter_blocks(S, (ci, cj), (ci, cj), H)
            rhs.index_add_(0, ci, g[:, :6])
            rhs.index_add_(0, cj, g[:, 6:])
            # every edge of these source frames is in this chunk, so their C and wd are complete here
            src = torch.unique(ci)
            local = torch.searchsorted(src, ci)
            Csrc = torch.zeros(len(src), P, dtype=f64).index_add_(0, local, Ck)
            C[src] = Csrc + C[src] + opt.lm * Csrc
            wd[src] = wd[src] + torch.zeros(len(src), P, dtype=f64).index_add_(0, local, wk)
            EjC = Ej / C[ci][..., None]
            _schur_update(S, ci, cj, EjC, Ej, B)
            uj = (wd[ci][:, None, :] @ EjC)[:, 0]  # (E, 6); the i side is Bᵀ uj
            rhs.index_add_(0, ci, -(B.transpose(1, 2) @ uj[..., None])[..., 0])
            rhs.index_add_(0, cj, -uj)
            if len(chunks) == 1:
                cached[n] = Ej, B
        if baselines is not None and len(baselines.ii):
            r, J = linearise_baselines(poses, baselines)
            H = baselines.weight * J[:, :, None] * J[:, None, :]
            _scatter_blocks(S, (baselines.ii, baselines.jj), (baselines.ii, baselines.jj), H)
            g = -baselines.weight * J * r[:, None]
            rhs.index_add_(0, baselines.ii, g[:, :6])
            rhs.index_add_(0, baselines.jj, g[:, 6:])
            cost += float(baselines.weight * (r * r).sum())
        if verticals is not None and len(verticals.index):
            r, J, robust = linearise_verticals(poses, verticals)
            wJt = (verticals.weight * robust)[:, None, None] * J.transpose(1, 2)
            S.add(verticals.index, verticals.index, wJt @ J)
            rhs.index_add_(0, verticals.index, -(wJt @ r[..., None])[..., 0])
            cost += float((verticals.weight * robust * (r * r).sum(1)).sum())
        dx = S.solve(rhs, free, opt.lm)
        back = torch.zeros(N, P, dtype=f64)
        for n, idx in enumerate(chunks):
            ci, cj = ii[idx], jj[idx]
            Ej, B = cached[n] if n in cached else _linearise(
                poses, disps, intr, ci, cj, target[idx], weight[idx], opt, opt.linearise_dtype)[2:4]
            step = (B @ dx[ci][..., None])[..., 0] + dx[cj]  # a pixel's row [Ej·B, Ej] times [dx_i, dx_j]
            back.index_add_(0, ci, (Ej @ step[..., None])[..., 0])
        dz = (wd - back) / C
        poses = lie.retract(poses, dx)
        disps = (disps + dz.reshape(N, h, w)).clamp(min=opt.min_disp)
    return poses, disps, cost
