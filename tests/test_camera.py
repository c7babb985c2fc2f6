import numpy as np
import pytest

from slam_prior import SlamPriorError
from slam_prior.camera import Pinhole

K = Pinhole(707.0493, 707.0493, 604.0814, 180.5066, 1242, 375)


def test_K_matrix():
    np.testing.assert_array_equal(K.K, [[707.0493, 0, 604.0814], [0, 707.0493, 180.5066], [0, 0, 1]])
    assert Pinhole.from_K(K.K, 1242, 375) == K


def test_resize_follows_half_pixel_centres_and_inverts():
    half = K.resize(621, 187)
    assert half.fx == pytest.approx(707.0493 * 0.5)
    assert half.fy == pytest.approx(707.0493 * 187 / 375)
    # the centre of the image stays the centre: (w - 1) / 2 maps to (w' - 1) / 2
    centre = Pinhole(100, 100, 620.5, 187.0, 1242, 375).resize(621, 187)
    assert (centre.cx, centre.cy) == pytest.approx((310.0, 93.0))
    back = half.resize(1242, 375)
    assert back.as_tuple() == pytest.approx(K.as_tuple(), abs=1e-12)


def test_resize_maps_a_projected_point_consistently():
    point = np.array([1.3, -0.4, 7.0])
    uv, _ = K.project(point)
    small = K.resize(311, 94)
    uv_small, _ = small.project(point)
    sx, sy = 311 / 1242, 94 / 375
    np.testing.assert_allclose(uv_small, [(uv[0] + 0.5) * sx - 0.5, (uv[1] + 0.5) * sy - 0.5], atol=1e-9)


def test_crop_and_pad_are_inverses():
    cropped = K.crop(10, 20, 1000, 300)
    assert (cropped.cx, cropped.cy, cropped.width, cropped.height) == (594.0814, 160.5066, 1000, 300)
    padded = cropped.pad(10, 20, 232, 55)
    assert padded == K
    assert K.pad(0, 147, 0, 148).crop(0, 147, 1242, 375) == K


def test_project_unproject_round_trip():
    rng = np.random.default_rng(0)
    uv = rng.uniform([0, 0], [1242, 375], size=(100, 2))
    depth = rng.uniform(1, 80, size=100)
    points = K.unproject(uv, depth)
    uv2, z = K.project(points)
    np.testing.assert_allclose(uv2, uv, atol=1e-9)
    np.testing.assert_allclose(z, depth)


def test_unproject_depth_map_and_rays():
    small = Pinhole(2.0, 4.0, 0.5, 1.0, 2, 3)
    depth = np.full((3, 2), 2.0)
    cloud = small.unproject_depth(depth)
    # pixel (u=1, v=2): x = (1 - 0.5) / 2 * 2 = 0.5, y = (2 - 1) / 4 * 2 = 0.5
    np.testing.assert_allclose(cloud[2, 1], [0.5, 0.5, 2.0])
    np.testing.assert_allclose(small.rays()[..., 2], 1.0)
    with pytest.raises(SlamPriorError, match="depth map"):
        small.unproject_depth(np.ones((2, 2)))


def test_subsample_matches_strided_pixels_of_a_projected_cloud():
    rng = np.random.default_rng(1)
    uv = rng.integers(0, [1242, 375], size=(50, 2)) // 3 * 3  # pixels that image[::3, ::3] keeps
    points = K.unproject(uv.astype(np.float64), rng.uniform(2, 60, size=50))
    small = K.subsample(3)
    uv_small, _ = small.project(points)
    np.testing.assert_allclose(uv_small, uv / 3, atol=1e-9)
    assert small.size == np.zeros((375, 1242))[::3, ::3].shape[::-1]


def test_separable_rays_numpy_and_torch_agree_with_unproject():
    import torch

    from slam_prior.geometry.projective import normalized_coordinates

    small = Pinhole(50.0, 40.0, 10.3, 6.7, 21, 13)
    expected = small.unproject(small.pixel_grid(), np.ones((13, 21)))
    np.testing.assert_allclose(small.rays(), expected, atol=1e-15)
    x, y = small.ray_axes(np.float32)
    assert x.dtype == np.float32 and x.shape == (1, 21) and y.shape == (13, 1)
    tx, ty = normalized_coordinates(13, 21, small.as_tensor())
    assert small.as_tensor().dtype == torch.float64 and tx.shape == (13, 21)
    np.testing.assert_allclose(np.stack([tx.numpy(), ty.numpy()], -1), expected[..., :2], atol=1e-15)
    batch = torch.stack([small.as_tensor(), small.resize(42, 26).as_tensor()])
    bx, _ = normalized_coordinates(13, 21, batch)
    assert bx.shape == (2, 13, 21) and torch.equal(bx[0], tx)


@pytest.mark.parametrize(
    "values, match",
    [
        ((float("nan"), 1, 0, 0), "fx"),
        ((1, float("inf"), 0, 0), "fy"),
        ((0, 1, 0, 0), "positive"),
        ((-5, 1, 0, 0), "positive"),
        ((1, 1, "a", 0), "cx"),
    ],
)
def test_bad_intrinsics_are_rejected(values, match):
    with pytest.raises(SlamPriorError, match=match):
        Pinhole(*values, width=10, height=10)


def test_bad_size_is_rejected():
    with pytest.raises(SlamPriorError, match="width"):
        Pinhole(1, 1, 0, 0, 0, 10)
    with pytest.raises(SlamPriorError, match="height"):
        Pinhole(1, 1, 0, 0, 10, 2.5)


def test_coerce_accepts_tuples_and_checks_size():
    assert Pinhole.coerce((707.0493, 707.0493, 604.0814, 180.5066), 1242, 375) == K
    assert Pinhole.coerce(K, 1242, 375) is K
    with pytest.raises(SlamPriorError, match="rescale"):
        Pinhole.coerce(K, 621, 187)
    with pytest.raises(SlamPriorError, match="fx, fy, cx, cy"):
        Pinhole.coerce((1, 2, 3), 10, 10)
