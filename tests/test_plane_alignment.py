"""Direct photometric alignment of a road plane between two images (slam/plane_alignment.py) and its use by the
ground tracker, on a textured plane whose second view is the exact plane-induced homography of the first."""

from __future__ import annotations

import cv2
import numpy as np

from slam_prior.camera import Pinhole
from slam_prior.slam.ground import GroundOptions, GroundPlane, GroundTracker, angle_between
from slam_prior.slam.plane_alignment import _Level, align_plane

CAMERA = Pinhole(370.0, 370.0, 319.5, 95.5, 640, 192)
NORMAL = np.array([0.0, np.cos(np.radians(3.0)), np.sin(np.radians(3.0))])  # a road 3° off the camera's axis
HEIGHT = 1.65
R = cv2.Rodrigues(np.array([0.004, 0.012, 0.002]))[0]
T = np.array([0.04, 0.01, -1.3])  # X_b = R·X_a + t: 1.3 m forward, a slight turn


def _texture(seed: int = 0) -> np.ndarray:
    """Grey levels with structure at several scales, like asphalt (float32, 0..255)."""
    rng = np.random.default_rng(seed)
    image = np.zeros((CAMERA.height, CAMERA.width), np.float32)
    for sigma, amplitude in ((1.0, 25.0), (3.0, 40.0), (8.0, 40.0)):
        image += amplitude * cv2.GaussianBlur(rng.standard_normal(image.shape).astype(np.float32), (0, 0), sigma)
    return np.clip(image * 2 + 128, 0, 255)


def _homography(m: np.ndarray) -> np.ndarray:
    K = CAMERA.K
    return K @ (R + np.outer(T, m)) @ np.linalg.inv(K)


def _pair(gain: float = 1.0, offset: float = 0.0):
    """Frame a and frame b seeing the plane NORMAL·X = HEIGHT (b: a warped by the plane's homography)."""
    a = _texture()
    b = cv2.warpPerspective(a, _homography(NORMAL / HEIGHT), CAMERA.size, flags=cv2.INTER_CUBIC,
                            borderMode=cv2.BORDER_REFLECT)
    return a, gain * b + offset


def _road_pixels() -> np.ndarray:
    v, u = np.mgrid[120:190:2, 40:600:2]
    return np.stack([u.ravel(), v.ravel()], 1)


def _tilted(normal: np.ndarray, degrees: float) -> np.ndarray:
    return cv2.Rodrigues(np.array([np.radians(degrees), 0.0, 0.0]))[0] @ normal


def _height_and_tilt(m: np.ndarray) -> tuple[float, float]:
    return 1.0 / float(np.linalg.norm(m)), angle_between(m, NORMAL)


def test_a_plane_started_off_in_height_and_tilt_is_aligned_to_the_true_one():
    a, b = _pair()
    start = _tilted(NORMAL, 2.0) / (1.12 * HEIGHT)
    result = align_plane(a, b, CAMERA, R, T, start, _road_pixels())
    height, tilt = _height_and_tilt(result.m)
    assert abs(height / HEIGHT - 1) < 0.003 and tilt < 0.1
    assert result.residual < 0.3 * result.start_residual
    below = align_plane(a, b, CAMERA, R, T, NORMAL / (0.9 * HEIGHT), _road_pixels())  # from the other side
    assert abs(_height_and_tilt(below.m)[0] / HEIGHT - 1) < 0.003


def test_a_change_of_exposure_does_not_move_the_plane():
    a, b = _pair(gain=0.85, offset=14.0)
    result = align_plane(a, b, CAMERA, R, T, NORMAL / (1.08 * HEIGHT), _road_pixels())
    height, tilt = _height_and_tilt(result.m)
    assert abs(height / HEIGHT - 1) < 0.003 and tilt < 0.1


def test_the_photometric_jacobian_matches_finite_differences_at_the_plane():
    # frame a quadratic in u and v and b its exact warp: at the true plane both images' gradients (whose mean
    # the alignment uses) are the residual's, and Sobel differences are exact on a quadratic
    def quadratic(u, v):
        return 0.002 * (u - 320) ** 2 + 0.3 * v + 0.001 * (u - 320) * (v - 96) + 100

    v, u = np.mgrid[0:CAMERA.height, 0:CAMERA.width].astype(np.float64)
    a = quadratic(u, v).astype(np.float32)
    back = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(_homography(NORMAL / HEIGHT)).T
    b = quadratic(back[..., 0] / back[..., 2], back[..., 1] / back[..., 2]).astype(np.float32)
    pixels = np.stack(np.mgrid[120:520:5, 115:145:3], -1).reshape(-1, 2)
    level = _Level(a, b, CAMERA, pixels, 1.0)
    params = np.concatenate([NORMAL / HEIGHT, [1.0, 0.0]])
    r, J = level.linearise(R, T, params[:3], params[3], params[4])
    assert len(r) == len(pixels) and np.abs(r).max() < 0.05
    for k, eps in enumerate((1e-3, 1e-3, 1e-3, 1e-3, 1e-2)):
        up, down = params.copy(), params.copy()
        up[k] += eps
        down[k] -= eps
        numeric = (level.residual(R, T, up[:3], *up[3:])[0] - level.residual(R, T, down[:3], *down[3:])[0]) / (2 * eps)
        assert np.linalg.norm(J[:, k] - numeric) < 0.01 * np.linalg.norm(numeric), k


def test_the_tracker_keeps_the_flow_plane_when_the_images_move_it_too_far():
    a, b = _pair()
    ba_camera = CAMERA.resize(80, 24)
    tracker = GroundTracker(HEIGHT, GroundOptions(), CAMERA, ba_camera)
    inliers = np.zeros((CAMERA.height, CAMERA.width), bool)
    inliers[120:190:2, 40:600:2] = True
    near = GroundPlane(NORMAL, 1.05 * HEIGHT, inliers, 0.8)
    refined = tracker.aligned(near, a, b, R, T, NORMAL)
    assert abs(refined.height / HEIGHT - 1) < 0.003 and refined.inliers is inliers
    far = GroundPlane(NORMAL, 1.3 * HEIGHT, inliers, 0.8)  # the images would move it by 23 %: not taken
    assert tracker.aligned(far, a, b, R, T, NORMAL) is far
