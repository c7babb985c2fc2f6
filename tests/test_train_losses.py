"""Training losses: hand-computed values, invariances, masks and gradients."""

import math

import numpy as np
import pytest
import torch
from scipy.optimize import brentq

from slam_prior.geometry.depth_to_normal import depth_to_normal
from slam_prior.train import losses

K = (40.0, 40.0, 15.5, 11.5)  # pixels of a 32×24 map


def plane_depth(normal, offset, h=24, w=32, k=K):
    fx, fy, cx, cy = k
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij")
    rays = torch.stack([(u - cx) / fx, (v - cy) / fy, torch.ones_like(u)], dim=-1)
    n = torch.tensor(normal, dtype=torch.float64)
    n = n / n.norm()
    return (offset / (rays @ n))[None, None], n


def scene(seed=0):
    g = torch.Generator().manual_seed(seed)
    gt = torch.rand(2, 1, 24, 32, generator=g, dtype=torch.float64) * 5 + 1
    mask = torch.rand(2, 1, 24, 32, generator=g) > 0.1
    return gt, mask, g


# ------------------------------------------------------------------------------------------ SILog
def test_silog_hand_value_and_scale_invariance():
    gt = torch.tensor([1.0, 2.0, 4.0]).view(1, 1, 1, 3)
    pred = torch.tensor([1.0, 4.0, 4.0]).view(1, 1, 1, 3)
    d = np.log([1.0, 2.0, 1.0])
    for lam in (0.0, 0.15, 1.0):
        expected = math.sqrt(np.mean(d**2) - lam * np.mean(d) ** 2)
        assert losses.silog_loss(pred, gt, variance_focus=lam).item() == pytest.approx(expected, rel=1e-5)
    gt, mask, _ = scene()
    assert losses.silog_loss(3.7 * gt, gt, mask, variance_focus=1.0).item() < 1e-5
    assert losses.silog_loss(3.7 * gt, gt, mask, variance_focus=0.15).item() == pytest.approx(
        math.sqrt(0.85) * math.log(3.7), rel=1e-6)


def test_silog_ignores_masked_and_invalid_pixels():
    gt = torch.tensor([1.0, 2.0, 0.0, 3.0]).view(1, 1, 1, 4)
    pred = torch.tensor([2.0, 4.0, 5.0, 100.0]).view(1, 1, 1, 4)
    mask = torch.tensor([True, True, True, False]).view(1, 1, 1, 4)
    assert losses.silog_loss(pred, gt, mask, variance_focus=0.0).item() == pytest.approx(math.log(2), rel=1e-6)
    empty = losses.silog_loss(pred.requires_grad_(), gt, torch.zeros_like(mask))
    assert empty.item() == 0.0 and empty.requires_grad


# ------------------------------------------------------------------------------------------- RPNL
def test_rpnl_hand_value():
    gt = torch.tensor([1.0, 2.0, 4.0]).view(1, 1, 1, 3)
    pred = torch.tensor([2.0, 2.0, 8.0]).view(1, 1, 1, 3)
    box = torch.tensor([[[0, 0, 1, 3]]])
    # gt: median 2, MAD 1 → (−1, 0, 2); pred: median 2, MAD 2 → (0, 0, 3); mean L1 = 2/3
    assert losses.rpnl_loss(pred, gt, boxes=box, min_pixels=1).item() == pytest.approx(2 / 3, rel=1e-5)


def test_rpnl_is_invariant_to_an_affine_change_per_box():
    gt, mask, g = scene()
    boxes = torch.tensor([[[0, 0, 12, 16], [12, 16, 12, 16]]] * 2)
    pred = gt.clone()
    pred[:, :, :12, :16] = 3.0 * gt[:, :, :12, :16] + 2.0
    pred[:, :, 12:, 16:] = 0.5 * gt[:, :, 12:, 16:] + 0.1
    assert losses.rpnl_loss(pred, gt, mask, boxes=boxes).item() < 1e-5
    other = losses.rpnl_loss(pred, gt, mask, boxes=torch.tensor([[[6, 8, 12, 16]]] * 2))
    assert other.item() > 0.1  # a box across both regions sees two different affine maps
    drawn = losses.random_boxes(2, 24, 32, 50, generator=g)
    top, left, bh, bw = drawn.unbind(-1)
    assert (top >= 0).all() and (top + bh <= 24).all() and (left + bw <= 32).all() and (bh >= 3).all()


# -------------------------------------------------------------------------------------------- VNL
def test_vnl_is_zero_for_the_truth_and_for_a_scaled_truth():
    gt, mask, g = scene()
    assert losses.vnl_loss(gt, gt, K, mask, generator=g).item() == 0.0
    assert losses.vnl_loss(2.5 * gt, gt, K, mask, generator=g).item() < 1e-6
    assert losses.vnl_loss(gt + torch.rand(gt.shape, generator=g, dtype=gt.dtype), gt, K, mask,
                           generator=g).item() > 0.05


def test_vnl_hand_value_on_one_triangle():
    gt, _ = plane_depth([0.0, 0.0, -1.0], -2.0)  # fronto-parallel at 2 m: normal (0, 0, ±1)
    pred, n = plane_depth([0.0, 0.6, -0.8], -2.0)
    idx = torch.tensor([[[2 * 32 + 2, 2 * 32 + 20, 18 * 32 + 8]]])
    got = losses.vnl_loss(pred, gt, K, triplets=idx).item()
    # the triangle's normal on the predicted plane is ±n with the sign of the vertex order (same for gt)
    points = [np.array([(c - K[2]) / K[0], (r - K[3]) / K[1], 1.0]) for r, c in ((2, 2), (2, 20), (18, 8))]
    zp = [pred[0, 0, r, c].item() for r, c in ((2, 2), (2, 20), (18, 8))]
    pp = [p * z for p, z in zip(points, zp, strict=True)]
    pg = [p * 2.0 for p in points]

    def unit_normal(t):
        c = np.cross(t[1] - t[0], t[2] - t[0])
        return c / np.linalg.norm(c)

    assert got == pytest.approx(np.abs(unit_normal(pp) - unit_normal(pg)).sum(), rel=1e-5)
    assert abs(abs(unit_normal(pp) @ n.numpy()) - 1) < 1e-9


def test_vnl_drops_collinear_and_short_triangles():
    gt, _ = plane_depth([0.0, 0.0, -1.0], -2.0)
    pred = gt * (1 + 0.2 * torch.rand(gt.shape, generator=torch.Generator().manual_seed(3), dtype=gt.dtype))
    collinear = torch.tensor([[[5 * 32 + 2, 5 * 32 + 10, 5 * 32 + 20]]])
    short = torch.tensor([[[5 * 32 + 2, 5 * 32 + 3, 6 * 32 + 2]]])  # edges of 5 cm at 2 m
    assert losses.vnl_loss(pred, gt, K, triplets=collinear).item() == 0.0
    assert losses.vnl_loss(pred, gt, K, triplets=short, min_edge=0.1).item() == 0.0
    assert losses.vnl_loss(pred, gt, K, triplets=short, min_edge=0.01).item() > 0.0


# -------------------------------------------------------------------------------------------- PWN
def test_pwn_hand_value_and_rotation_invariance():
    gt_normal = torch.zeros(1, 3, 1, 2)
    gt_normal[0, :, 0, 0] = torch.tensor([0.0, 0.0, -1.0])
    gt_normal[0, :, 0, 1] = torch.tensor([0.0, -1.0, 0.0])  # 90° apart: cos 0
    pred = gt_normal.clone()
    pred[0, :, 0, 1] = torch.tensor([0.0, -math.sin(0.5), -math.cos(0.5)])  # 0.5 rad from the first: cos 0.878
    a, b, ok = torch.tensor([[0]]), torch.tensor([[1]]), torch.tensor([[True]])
    assert losses.pwn_loss(pred, gt_normal, a, b, ok).item() == pytest.approx(math.cos(0.5), rel=1e-6)
    rotation = torch.linalg.matrix_exp(torch.tensor([[0.0, -0.3, 0.2], [0.3, 0.0, -0.7], [-0.2, 0.7, 0.0]]))
    rotated = torch.einsum("ij,bjhw->bihw", rotation, gt_normal)
    assert losses.pwn_loss(rotated, gt_normal, a, b, ok).item() < 1e-6


def test_pair_sampling_finds_the_crease_between_two_planes():
    floor, _ = plane_depth([0.0, -1.0, 0.0], -1.0)  # y = 1 m below the camera
    wall, _ = plane_depth([0.0, 0.0, -1.0], -6.0)  # the floor meets it at row 18.2
    depth = torch.where((floor > 0) & (floor < wall), floor, wall)
    normal, valid = depth_to_normal(depth, K)
    edges = losses.normal_edges(normal, valid)
    assert edges.any() and edges.float().mean() < 0.15
    a, b, ok = losses.sample_normal_pairs(normal, valid, 200, 200, generator=torch.Generator().manual_seed(0))
    flat = normal.flatten(2)[0]
    cos = (flat[:, a[0]] * flat[:, b[0]]).sum(0)[ok[0]]
    assert (cos[: int(ok[0, :400].sum())] < 0.5).float().mean() > 0.3  # many edge pairs straddle the crease
    assert losses.pwn_loss(normal, normal, a, b, ok).item() == 0.0


# ------------------------------------------------------------------------------------------- vMF
def test_vmf_nll_hand_value_and_minimum():
    theta = 0.3
    gt = torch.tensor([0.0, 0.0, -1.0]).view(1, 3, 1, 1)
    pred = torch.tensor([0.0, -math.sin(theta), -math.cos(theta)]).view(1, 3, 1, 1)
    mask = torch.ones(1, 1, 1, 1, dtype=torch.bool)

    def nll(k):
        return losses.vmf_angular_nll(pred, torch.tensor(k).view(1, 1, 1, 1), gt, mask)

    assert nll(2.0).item() == pytest.approx(-math.log(5) + 0.6 + math.log1p(math.exp(-2 * math.pi)), rel=1e-5)
    k_star = brentq(lambda k: -2 * k / (k * k + 1) + theta - math.pi / (1 + math.exp(k * math.pi)), 0.5, 100)
    assert nll(k_star).item() < min(nll(0.9 * k_star).item(), nll(1.1 * k_star).item())
    kappa = torch.tensor(k_star, dtype=torch.float64).view(1, 1, 1, 1).requires_grad_()
    losses.vmf_angular_nll(pred.double(), kappa, gt.double(), mask).backward()
    assert abs(kappa.grad.item()) < 1e-6  # θ carries float32 rounding of the test normals


# ------------------------------------------------------------------------------ depth–normal consistency
def test_consistency_is_zero_for_depth_and_normals_of_one_plane():
    depth, n = plane_depth([0.2, -0.4, -0.9], -3.0)
    normals = n.view(1, 3, 1, 1).expand(1, 3, 24, 32)
    weight = torch.ones_like(depth)
    assert losses.depth_normal_consistency_loss(depth, normals, K, weight).item() < 1e-10
    flipped = losses.depth_normal_consistency_loss(depth, -normals, K, weight).item()
    assert flipped == pytest.approx(2.0, rel=1e-9)
    half = weight.clone()
    half[..., 16:] = 0.0
    mixed = torch.cat([normals[..., :16], -normals[..., 16:]], dim=-1)
    assert losses.depth_normal_consistency_loss(depth, mixed, K, half).item() < 1e-10


def test_confidence_target_and_loss():
    gt = torch.tensor([2.0, 2.0, 2.0]).view(1, 1, 1, 3)
    pred = torch.tensor([2.0, 2.5, 9.0]).view(1, 1, 1, 3)
    torch.testing.assert_close(losses.confidence_target(pred, gt).flatten(), torch.tensor([1.0, 0.75, 0.0]))
    conf = torch.tensor([1.0, 1.0, 1.0]).view(1, 1, 1, 3)
    assert losses.confidence_loss(conf, pred, gt).item() == pytest.approx((0 + 0.25 + 1) / 3)


# ------------------------------------------------------------------------------------------ gradients
def test_all_losses_have_finite_gradients():
    gt, mask, g = scene()
    gt = gt.float()
    pred = (gt * (1 + 0.1 * torch.randn(gt.shape, generator=g))).requires_grad_()
    normal_gt, valid = depth_to_normal(gt, K)
    normal = torch.randn(2, 3, 24, 32, generator=g).requires_grad_()
    kappa = (torch.rand(2, 1, 24, 32, generator=g) * 5 + 0.1).requires_grad_()
    a, b, ok = losses.sample_normal_pairs(normal_gt, valid, 50, 50, generator=g)
    total = (losses.silog_loss(pred, gt, mask) + losses.rpnl_loss(pred, gt, mask, generator=g)
             + losses.vnl_loss(pred, gt, K, mask, generator=g) + losses.pwn_loss(normal, normal_gt, a, b, ok)
             + losses.vmf_angular_nll(normal, kappa, normal_gt, valid)
             + losses.depth_normal_consistency_loss(pred, normal, K, torch.ones_like(pred)))
    total.backward()
    for t in (pred, normal, kappa):
        assert torch.isfinite(t.grad).all() and t.grad.abs().sum() > 0


def test_rpnl_from_box_samples_estimates_the_full_box_loss():
    gt, mask, g = scene()
    pred = gt * torch.exp(0.2 * torch.randn(gt.shape, generator=g))
    boxes = losses.random_boxes(2, 24, 32, 8, min_frac=0.4, generator=g)
    full = losses.rpnl_loss(pred, gt, mask, boxes=boxes).item()
    reference = losses.rpnl_reference(gt, mask, boxes, samples=4000, generator=g)
    index = reference[0]
    top, left, bh, bw = boxes.unbind(-1)
    rows, cols = index // 32, index % 32
    assert ((rows >= top[..., None]) & (rows < (top + bh)[..., None])).all()
    assert ((cols >= left[..., None]) & (cols < (left + bw)[..., None])).all()
    sampled = losses.rpnl_loss(pred, gt, mask, reference=reference).item()
    assert sampled == pytest.approx(full, rel=0.05)
    affine = losses.rpnl_loss(3.0 * gt + 1.0, gt, mask, reference=reference).item()
    assert affine < 1e-5
