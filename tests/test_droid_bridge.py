"""The DROID-SLAM bridge: conversions to DROID's inputs and from its output, and the message without it."""

from __future__ import annotations

import numpy as np
import pytest

from slam_prior.camera import Pinhole
from slam_prior.cli import main
from slam_prior.errors import SlamPriorError
from slam_prior.geometry.rotation import matrix_to_quat_xyzw
from third_party_adapters import droid_bridge


def test_image_size_keeps_the_aspect_and_the_pixel_budget():
    assert droid_bridge.droid_image_size(480, 640) == (384, 512)  # factor 0.8 exactly
    h, w = droid_bridge.droid_image_size(376, 1241)
    assert abs(h * w - 384 * 512) / (384 * 512) < 0.01
    assert abs(w / h - 1241 / 376) < 0.01


def test_inputs_are_bgr_cropped_to_multiples_of_8_with_scaled_intrinsics():
    cam = Pinhole(700.0, 690.0, 600.0, 180.0, 1241, 376)
    rgb = np.zeros((376, 1241, 3), np.uint8)
    rgb[..., 0] = 200  # red
    depth = np.full((376, 1241), 7.5, np.float32)
    depth[:, :600] = 3.0
    image, droid_depth, k = droid_bridge.to_droid_inputs(rgb, depth, cam)
    h1, w1 = droid_bridge.droid_image_size(376, 1241)
    assert image.shape == (3, h1 - h1 % 8, w1 - w1 % 8) and image.dtype == np.uint8
    assert (image[2] == 200).all() and (image[:2] == 0).all()  # red is DROID's last channel (BGR)
    assert droid_depth.shape == image.shape[1:]
    assert set(np.unique(droid_depth)) == {3.0, 7.5}  # nearest: no mixed depths at the step
    # a 3D point lands at the resized pixel: u' = u · w1 / W (pixel-edge convention of cv2.resize aside)
    point = np.array([1.3, -0.4, 6.0])
    u, v = cam.fx * point[0] / point[2] + cam.cx, cam.fy * point[1] / point[2] + cam.cy
    u1, v1 = k[0] * point[0] / point[2] + k[2], k[1] * point[1] / point[2] + k[3]
    np.testing.assert_allclose([u1, v1], [u * w1 / 1241, v * h1 / 376], rtol=1e-6)


def test_inputs_reject_a_mismatched_camera():
    with pytest.raises(SlamPriorError, match="camera is 640×480"):
        droid_bridge.to_droid_inputs(np.zeros((240, 320, 3), np.uint8), None, Pinhole(500, 500, 320, 240, 640, 480))


def test_droid_poses_become_our_trajectory():
    rng = np.random.default_rng(3)
    poses = np.tile(np.eye(4), (5, 1, 1))
    for i in range(1, 5):
        axis = rng.normal(size=3)
        angle = rng.uniform(0.1, 1.0)
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]]) / np.linalg.norm(axis)
        poses[i, :3, :3] = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
        poses[i, :3, 3] = rng.normal(size=3)
    first = poses[0].copy()
    first[:3, 3] = [0.5, 0.2, -1.0]  # DROID's first pose need not be the identity
    world = first @ np.linalg.inv(poses[0])
    poses_w = world[None] @ poses
    rows = np.concatenate([poses_w[:, :3, 3], matrix_to_quat_xyzw(poses_w[:, :3, :3])], axis=1)
    rows[:, 3:] *= 1.7  # not unit: normalised on the way
    trajectory = droid_bridge.trajectory_from_droid(rows, np.arange(5) * 0.1)
    np.testing.assert_allclose(trajectory.poses, np.linalg.inv(poses_w[0])[None] @ poses_w, atol=1e-12)
    np.testing.assert_allclose(trajectory.timestamps, np.arange(5) * 0.1)
    with pytest.raises(SlamPriorError, match="expected 5×7"):
        droid_bridge.trajectory_from_droid(rows[:, :6], np.arange(5) * 0.1)


def _droid_importable() -> bool:
    try:
        droid_bridge.require()
    except SlamPriorError:
        return False
    return True


@pytest.mark.skipif(_droid_importable(), reason="DROID-SLAM and CUDA are present")
def test_without_droid_the_command_says_what_is_missing(tmp_path, capsys):
    code = main(["droid", str(tmp_path), "--weights", "droid.pth", "--out", str(tmp_path / "run")])
    assert code == 2
    err = capsys.readouterr().err
    assert "DROID-SLAM" in err and "slam-prior run" in err
    assert not (tmp_path / "run").exists()
