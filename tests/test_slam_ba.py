"""Dense BA on exact synthetic correspondences: recovers poses and depths; a metric prior fixes scale."""

import numpy as np
import torch

from slam_prior.geometry import lie
from slam_prior.geometry.projective import reproject
from slam_prior.slam.ba import BAOptions, dense_ba

H, W = 16, 24
INTR = torch.tensor([20.0, 20.0, 11.5, 7.5], dtype=torch.float64)


def _world(n=4, seed=0):
    """Smooth random depth maps (3–8 m) and a forward-moving camera; all-pairs edges."""
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(n, 1, 3, 4, generator=g, dtype=torch.float64)
    depth = 3.0 + 5.0 * torch.nn.functional.interpolate(coarse, size=(H, W), mode="bilinear")[:, 0]
    xi = torch.zeros(n, 6, dtype=torch.float64)
    xi[:, 2] = -0.4 * torch.arange(n)  # world-to-camera: camera moves +z
    xi[:, 0] = 0.05 * torch.randn(n, generator=g, dtype=torch.float64)
    xi[:, 3:] = 0.02 * torch.randn(n, 3, generator=g, dtype=torch.float64)
    xi[0] = 0
    poses = lie.exp(xi)
    ii, jj = torch.meshgrid(torch.arange(n), torch.arange(n), indexing="ij")
    keep = ii != jj
    ii, jj = ii[keep], jj[keep]
    rep = reproject(poses, 1.0 / depth, INTR, ii, jj)
    weight = rep.valid[..., None].double().expand(-1, -1, -1, 2).clone()
    return poses, 1.0 / depth, ii, jj, rep.coords, weight, g


def _pose_error(a, b):
    return float(lie.log(lie.compose(a, lie.inverse(b))).norm(dim=-1).max())


def _translation_scale(est, poses):
    """Mean ratio of the estimated to the true camera distances from the first camera (frames 1..N-1)."""
    true_t = torch.linalg.norm(lie.matrix(lie.inverse(poses))[1:, :3, 3], dim=-1)
    est_t = torch.linalg.norm(lie.matrix(lie.inverse(est))[1:, :3, 3], dim=-1)
    return float((est_t / true_t).mean())


def test_ba_recovers_poses_and_depths_from_exact_correspondences():
    poses, disps, ii, jj, target, weight, g = _world()
    noisy = lie.retract(poses, 0.01 * torch.randn(4, 6, generator=g, dtype=torch.float64))
    fixed = torch.tensor([True, True, False, False])
    noisy[:2] = poses[:2]  # two fixed poses fix the monocular scale
    d0 = disps * (1 + 0.1 * torch.randn(disps.shape, generator=g, dtype=torch.float64))
    est, d, cost = dense_ba(noisy, d0, INTR, ii, jj, target, weight, fixed,
                            options=BAOptions(iterations=12, eta=1e-8, lm=1e-6))
    assert _pose_error(est, poses) < 1e-5
    assert float((d / disps - 1).abs().max()) < 1e-3
    assert cost < 1e-6


def test_ba_reduces_the_cost_monotonically_in_the_first_steps():
    poses, disps, ii, jj, target, weight, g = _world(seed=3)
    noisy = lie.retract(poses, 0.02 * torch.randn(4, 6, generator=g, dtype=torch.float64))
    noisy[:2] = poses[:2]
    fixed = torch.tensor([True, True, False, False])
    costs = []
    p, d = noisy, disps.clone()
    for _ in range(3):
        p, d, c = dense_ba(p, d, INTR, ii, jj, target, weight, fixed, options=BAOptions(iterations=1))
        costs.append(c)
    assert costs[0] > costs[1] > costs[2]


def test_metric_prior_recovers_the_scale_within_two_percent():
    poses, disps, ii, jj, target, weight, g = _world(seed=1)
    # start at half the true translation (wrong scale) with only the first pose fixed
    xi = lie.log(poses)
    xi[:, :3] *= 0.5
    start = lie.exp(xi)
    prior = disps * torch.exp(0.05 * torch.randn(disps.shape, generator=g, dtype=torch.float64))
    prior[:, :3, :5] = 0  # a hole: no prior there
    fixed = torch.tensor([True, False, False, False])
    est, d, _ = dense_ba(start, prior.clone().clamp(min=1e-3), INTR, ii, jj, target, weight, fixed,
                         prior=prior, alpha=torch.full_like(prior, 0.5), options=BAOptions(iterations=15))
    scale = _translation_scale(est, poses)
    assert abs(scale - 1) < 0.02, scale
    assert np.isfinite(d.numpy()).all()


def test_a_log_normal_prior_error_leaves_the_scale_unbiased():
    # the prior off by a factor e^ε per pixel, ε ~ N(0, 0.3²): the translation the BA shares among the pixels
    # is their geometric mean (measured 0.987–1.002 over these five worlds; weighting (d − p)² by 1 / p² gave
    # 1.084–1.098, the e^{1.5σ²} bias)
    for seed in range(5):
        poses, disps, ii, jj, target, weight, g = _world(seed=seed)
        prior = disps * torch.exp(0.3 * torch.randn(disps.shape, generator=g, dtype=torch.float64))
        fixed = torch.tensor([True, False, False, False])
        est, _, _ = dense_ba(poses, prior.clone(), INTR, ii, jj, target, weight, fixed, prior=prior,
                             alpha=torch.full_like(prior, 0.5), options=BAOptions(iterations=15))
        assert abs(_translation_scale(est, poses) - 1) < 0.025


def test_the_huber_loss_bounds_a_prior_region_that_is_far_off():
    # a fifth of every prior (the left columns) 3× too near, the rest exact: measured translation scale
    # 0.925–0.928 with the Huber loss on the log residual, 0.760–0.770 with a plain log residual
    def scale(prior_huber):
        poses, disps, ii, jj, target, weight, _ = _world(seed=0)
        prior = disps.clone()
        prior[:, :, :5] *= 3.0
        est, _, _ = dense_ba(poses, disps.clone(), INTR, ii, jj, target, weight,
                             torch.tensor([True, False, False, False]), prior=prior,
                             alpha=torch.full_like(prior, 0.5),
                             options=BAOptions(iterations=15, prior_huber=prior_huber))
        return _translation_scale(est, poses)

    assert abs(scale(BAOptions().prior_huber) - 1) < 0.1
    assert abs(scale(float("inf")) - 1) > 0.2


def test_invalid_prior_values_are_ignored():
    poses, disps, ii, jj, target, weight, _ = _world(seed=2)
    prior = disps.clone()
    prior[0, 0, :4] = float("nan")
    prior[1, 1, :4] = float("inf")
    prior[2, 2, :4] = -1.0
    fixed = torch.tensor([True, False, False, False])
    est, d, _ = dense_ba(poses, disps, INTR, ii, jj, target, weight, fixed, prior=prior,
                         options=BAOptions(iterations=2))
    assert torch.isfinite(d).all() and torch.isfinite(est).all()
    assert _pose_error(est, poses) < 1e-6
    assert float((d / disps - 1).abs().max()) < 1e-4


def _twist(xi: torch.Tensor) -> torch.Tensor:
    """4×4 matrix of a tangent [v, ω], whose matrix exponential (differentiable at 0, unlike the closed form) is the
    pose perturbation."""
    out = torch.zeros(4, 4, dtype=xi.dtype)
    out[:3, :3] = lie.hat(xi[3:])
    out[:3, 3] = xi[:3]
    return out


def _quaternions(R: torch.Tensor) -> torch.Tensor:
    """[qx, qy, qz, qw] of rotation matrices (..., 3, 3) near the identity (w > 0), differentiable."""
    w = 0.5 * torch.sqrt(1 + R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2])
    x = (R[..., 2, 1] - R[..., 1, 2]) / (4 * w)
    y = (R[..., 0, 2] - R[..., 2, 0]) / (4 * w)
    z = (R[..., 1, 0] - R[..., 0, 1]) / (4 * w)
    return torch.stack([x, y, z, w], dim=-1)


def test_one_step_is_the_gauss_newton_step_of_the_whole_system():
    # the step of the Schur-reduced solve against the normal equations of every pose and inverse depth at once,
    # built from autograd's Jacobian of the weighted residuals; one chunk of edges and one per source frame. In
    # float64, without Huber, gate, prior or LM factor (the BA's LM damps the reduced system, which has no
    # counterpart in the whole one): the algebra of the reduction and the back-substitution
    poses, disps, ii, jj, target, weight, g = _world(n=3, seed=5)
    start = lie.retract(poses, 0.01 * torch.randn(3, 6, generator=g, dtype=torch.float64))
    start[0] = poses[0]
    d0 = disps * (1 + 0.05 * torch.randn(disps.shape, generator=g, dtype=torch.float64))
    weight = weight * (0.5 + torch.rand(weight.shape, generator=g, dtype=torch.float64))
    eta = 1e-3
    M0 = lie.matrix(start)

    def residuals(x):  # x: [ξ_1, ξ_2, inverse depths]; left perturbations Exp(ξ)·T of the two free poses
        M = torch.stack([M0[0]] + [torch.linalg.matrix_exp(_twist(x[6 * k:6 * k + 6])) @ M0[k + 1]
                                   for k in range(2)])
        p = torch.cat([M[:, :3, 3], _quaternions(M[:, :3, :3])], dim=1)
        rep = reproject(p, d0 + x[12:].reshape(d0.shape), INTR, ii, jj)
        return ((target - rep.coords) * weight.sqrt()).reshape(-1)

    x0 = torch.zeros(12 + d0.numel(), dtype=torch.float64)
    J = torch.autograd.functional.jacobian(residuals, x0, vectorize=True, strategy="forward-mode")
    A = J.T @ J
    A[12:, 12:] += eta * torch.eye(d0.numel(), dtype=torch.float64)
    A[:12, :12] += 1e-9 * torch.eye(12, dtype=torch.float64)
    step = torch.linalg.solve(A, -J.T @ residuals(x0))
    expected_poses = lie.retract(start[1:], step[:12].reshape(2, 6))
    expected_disps = d0 + step[12:].reshape(d0.shape)
    assert float(step[:12].abs().max()) > 1e-3  # the step is not nothing
    for chunk in (96, 1):
        options = BAOptions(iterations=1, lm=0.0, eta=eta, huber_px=1e9, gate_ratio=0.0, edge_chunk=chunk,
                            linearise_dtype=torch.float64)
        est, d, _ = dense_ba(start, d0, INTR, ii, jj, target, weight, torch.tensor([True, False, False]),
                             options=options)
        assert _pose_error(est[1:], expected_poses) < 1e-9
        assert float((d - expected_disps).abs().max() / expected_disps.abs().max()) < 1e-9
