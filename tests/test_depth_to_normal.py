"""depth_to_normal against analytic planes and spheres; masks, invariances and gradients."""

import numpy as np
import pytest
import torch

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError
from slam_prior.geometry.depth_to_normal import depth_to_normal, depth_to_points

CAM = Pinhole(80.0, 90.0, 31.5, 23.5, 64, 48)


def plane_depth(normal, offset, cam=CAM):
    """z-depth of the plane n · X = offset (offset < 0 with n facing the camera)."""
    rays = cam.rays()
    return offset / (rays @ np.asarray(normal)), rays


def as_batch(depth):
    return torch.from_numpy(np.asarray(depth, np.float64))[None, None]


@pytest.mark.parametrize("window", [3, 5])
def test_planes_give_their_normal_everywhere(window):
    n = np.array([0.3, -0.5, -0.8])
    n /= np.linalg.norm(n)
    depth, _ = plane_depth(n, -4.0)
    assert (depth > 0).all()
    normal, valid = depth_to_normal(as_batch(depth), CAM.as_tuple(), window)
    pad = window // 2
    assert valid[0, 0, pad:-pad, pad:-pad].all() and not valid[0, 0, :pad].any() and not valid[0, 0, :, -pad:].any()
    got = normal[0].permute(1, 2, 0).numpy()[valid[0, 0].numpy()]
    np.testing.assert_allclose(got, np.broadcast_to(n, got.shape), atol=1e-9)


def test_normals_face_the_camera_and_do_not_depend_on_depth_scale():
    n = np.array([0.0, -0.6, 0.8])  # a floor-like plane seen from above; −n faces the camera
    depth, rays = plane_depth(-n, -1.5)
    depth = np.where(depth > 0, depth, 0.0)
    normal, valid = depth_to_normal(as_batch(depth), CAM.as_tuple())
    scaled, valid_scaled = depth_to_normal(as_batch(7.0 * depth), CAM.as_tuple())
    assert valid.sum() > 500 and torch.equal(valid, valid_scaled)
    torch.testing.assert_close(normal, scaled)
    facing = np.einsum("hwc,hwc->hw", normal[0].permute(1, 2, 0).numpy(), rays)
    assert (facing[valid[0, 0].numpy()] < 0).all()


def test_sphere_normals_match_the_analytic_surface():
    centre, radius = np.array([0.2, -0.1, 3.0]), 1.2
    rays = CAM.rays()
    # ray t·r hits |X − c| = R at the smaller root of |r|² t² − 2 (r·c) t + |c|² − R² = 0
    a, b, c = (rays**2).sum(-1), -2 * rays @ centre, centre @ centre - radius**2
    disc = b**2 - 4 * a * c
    hit = disc > 0
    t = np.where(hit, (-b - np.sqrt(np.where(hit, disc, 0))) / (2 * a), 0.0)
    normal, valid = depth_to_normal(as_batch(t), CAM.as_tuple())
    truth = (rays * t[..., None] - centre) / radius
    v = valid[0, 0].numpy()
    assert v.sum() > 0.3 * hit.sum()
    cos = np.einsum("nc,nc->n", normal[0].permute(1, 2, 0).numpy()[v], truth[v])
    error = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    rays_unit = rays[v] / np.linalg.norm(rays[v], axis=1, keepdims=True)
    frontal = -np.einsum("nc,nc->n", truth[v], rays_unit) > 0.5  # away from the grazing silhouette
    assert error[frontal].max() < 1.0 and np.median(error) < 0.5 and error.max() < 6.0


def test_invalid_pixels_and_their_neighbours_are_masked():
    depth, _ = plane_depth(np.array([0.0, 0.0, -1.0]), -2.0)
    depth[10, 20] = 0.0
    depth[30, 40] = np.nan
    normal, valid = depth_to_normal(as_batch(depth), CAM.as_tuple())
    for r, c in ((10, 20), (30, 40)):
        assert not valid[0, 0, r - 1 : r + 2, c - 1 : c + 2].any()
        assert valid[0, 0, r - 2, c] and valid[0, 0, r, c + 2]
    assert torch.isfinite(normal).all() and (normal[:, :, ~valid[0, 0]] == 0).all()


def test_points_match_the_camera_unprojection():
    depth = np.random.default_rng(0).uniform(1, 5, (CAM.height, CAM.width))
    points = depth_to_points(as_batch(depth), torch.tensor([CAM.as_tuple()]))
    np.testing.assert_allclose(points[0].permute(1, 2, 0).numpy(), CAM.unproject_depth(depth), rtol=1e-12)


def test_gradients_are_finite_and_match_finite_differences():
    rng = np.random.default_rng(1)
    n = np.array([0.2, 0.1, -0.97])
    depth, _ = plane_depth(n / np.linalg.norm(n), -2.0, Pinhole(8, 8, 3.5, 2.5, 8, 6))
    depth = as_batch(depth + rng.normal(0, 0.01, depth.shape)).requires_grad_()
    k = (8.0, 8.0, 3.5, 2.5)
    torch.autograd.gradcheck(lambda d: depth_to_normal(d, k)[0], (depth,))
    flat = as_batch(np.full((6, 8), 3.0)).requires_grad_()  # exactly planar windows
    depth_to_normal(flat, k)[0].sum().backward()
    assert torch.isfinite(flat.grad).all()


def test_bad_arguments_raise():
    with pytest.raises(SlamPriorError, match="odd"):
        depth_to_normal(torch.ones(1, 1, 5, 5), (1, 1, 2, 2), window=4)
    with pytest.raises(SlamPriorError, match="B×1×H×W"):
        depth_to_normal(torch.ones(5, 5), (1, 1, 2, 2))
    with pytest.raises(SlamPriorError, match="intrinsics"):
        depth_to_normal(torch.ones(2, 1, 5, 5), torch.ones(3, 4))


@pytest.mark.parametrize("window", [3, 5])
def test_rough_surfaces_give_the_adjugate_of_each_window_s_scatter_matrix(window):
    rng = np.random.default_rng(0)
    depth = 3.0 + rng.uniform(0.0, 0.4, (CAM.height, CAM.width))  # no window is planar
    normal, valid = depth_to_normal(as_batch(depth), CAM.as_tuple(), window)
    points = depth_to_points(as_batch(depth), CAM.as_tuple())[0].permute(1, 2, 0).numpy()
    pad = window // 2
    for v, u in [(pad, pad), (10, 20), (CAM.height - 1 - pad, CAM.width - 1 - pad)]:
        patch = points[v - pad : v + pad + 1, u - pad : u + pad + 1].reshape(-1, 3)
        mean = patch.mean(axis=0)
        scatter = (patch - mean).T @ (patch - mean)
        expected = np.linalg.det(scatter) * np.linalg.inv(scatter) @ -mean  # adj(C) · (−X̄), see the module
        assert valid[0, 0, v, u]
        np.testing.assert_allclose(normal[0, :, v, u].numpy(), expected / np.linalg.norm(expected), atol=1e-9)


@pytest.mark.parametrize("window", [3, 5])
def test_hand_written_backward_matches_finite_differences_with_holes_and_a_batch(window):
    rng = np.random.default_rng(2)
    depth = torch.from_numpy(rng.uniform(2.0, 3.0, (2, 1, 9, 11))).requires_grad_()
    with torch.no_grad():
        depth[1, 0, 4, 5] = -1.0  # an invalid pixel (also after a finite-difference step): it and the
        # windows around it drop out
    k = torch.tensor([[9.0, 8.0, 5.0, 4.0], [7.0, 7.5, 5.5, 4.5]], dtype=torch.float64)
    weights = torch.from_numpy(rng.normal(size=(2, 3, 9, 11)))
    torch.autograd.gradcheck(lambda d: (depth_to_normal(d, k, window)[0] * weights).sum(), (depth,))


def test_float32_gradients_of_far_surfaces_agree_with_float64():
    rng = np.random.default_rng(3)
    cam = Pinhole(200.0, 200.0, 31.5, 23.5, 64, 48)
    n = np.array([0.1, -0.6, -0.8])
    depth, _ = plane_depth(n / np.linalg.norm(n), -60.0, cam)  # ~75–100 m away
    depth = depth * (1 + rng.uniform(0, 0.002, depth.shape))
    weights = torch.from_numpy(rng.normal(size=(1, 3, cam.height, cam.width)))
    grads = []
    for dtype in (torch.float64, torch.float32):
        d = as_batch(depth).to(dtype).requires_grad_()
        (depth_to_normal(d, cam.as_tuple())[0] * weights.to(dtype)).sum().backward()
        grads.append(d.grad.double())
    assert torch.linalg.norm(grads[1] - grads[0]) < 1e-3 * torch.linalg.norm(grads[0])
