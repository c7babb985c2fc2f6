"""The two-view start of a monocular segment: the fit on exact matches, the parallax and inlier checks, and
SlamSystem waiting for parallax before its second keyframe."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from slam_scene import CAMERA, Street, frames, pose

from slam_prior.camera import pixel_coordinates
from slam_prior.slam import SlamConfig, SlamSystem
from slam_prior.slam.motion_filter import Motion, chained_seed
from slam_prior.slam.two_view import TwoViewOptions, fit_two_view, sampson_distance

BA_CAMERA = CAMERA.resize(80, 24)  # the BA grid of a 640×192 working image


def _scene(rotation_deg, translation, seed=0, noise_px=0.01):
    """Matches (h, w, 2) of the BA grid under x1 = R x0 + t, for depths 4–40 m, with full weights."""
    rng = np.random.default_rng(seed)
    h, w = BA_CAMERA.height, BA_CAMERA.width
    depth = rng.uniform(4.0, 40.0, (h, w))
    R = Rotation.from_rotvec(np.radians(rotation_deg)).as_matrix()
    points = BA_CAMERA.unproject(pixel_coordinates(h, w).reshape(-1, 2), depth.reshape(-1)) @ R.T + translation
    uv, _ = BA_CAMERA.project(points)
    uv += rng.normal(0.0, noise_px, uv.shape)  # matcher noise, below the inlier distance
    return uv.reshape(h, w, 2).astype(np.float32), np.ones((h, w, 2), np.float32), depth, R


def _angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


def test_exact_matches_give_the_pose_and_the_depth_up_to_scale():
    t = np.array([0.1, -0.05, -1.5])  # forward motion, as on a drive
    target, weight, depth, R = _scene([0.5, 2.0, -0.3], t)
    fit = fit_two_view(target, weight, BA_CAMERA, median_depth=1.0, options=TwoViewOptions())
    assert fit.accepted(TwoViewOptions()) and fit.inlier_fraction > 0.95
    rotation_error = Rotation.from_matrix(fit.pose[:3, :3] @ R.T).magnitude()
    assert np.degrees(rotation_error) < 0.05  # measured 0.014° with 0.01 px of noise
    assert _angle_deg(fit.pose[:3, 3], t) < 0.1
    # one scale for translation and depth: the triangulated median depth is the requested one
    scale = np.median(depth) / 1.0
    assert np.linalg.norm(fit.pose[:3, 3]) * scale == pytest.approx(np.linalg.norm(t), rel=0.02)
    assert np.median(np.abs(scale / fit.inverse_depth / depth - 1)) < 0.01


def test_rotation_in_place_has_no_parallax_and_is_not_accepted():
    target, weight, _, _ = _scene([0.0, 4.0, 0.0], np.zeros(3), noise_px=0.1)
    fit = fit_two_view(target, weight, BA_CAMERA, 1.0, TwoViewOptions())
    assert fit.pose is not None  # the essential matrix is found; what it lacks is parallax
    assert fit.parallax < 0.25  # measured 0.14 with 0.1 px of noise; half the 0.5 px threshold
    assert not fit.accepted(TwoViewOptions()) and not fit.accepted(TwoViewOptions(), parallax_share=0.5)


def test_matches_the_motion_does_not_explain_fail_the_inlier_check():
    target, weight, _, _ = _scene([0.0, 1.0, 0.0], np.array([0.0, 0.0, -1.5]))
    rng = np.random.default_rng(1)
    moving = rng.random(target.shape[:2]) < 0.5  # half of the image moves on its own
    target[moving] += rng.uniform(-3, 3, (int(moving.sum()), 2)).astype(np.float32)
    fit = fit_two_view(target, weight, BA_CAMERA, 1.0, TwoViewOptions())
    assert 0.4 < fit.inlier_fraction < 0.6
    assert not fit.accepted(TwoViewOptions())


def test_sampson_distance_of_a_point_moved_off_its_epipolar_line():
    K = BA_CAMERA.K
    t = np.array([1.0, 0.0, 0.0])  # sideways: epipolar lines are the image rows
    E = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    p0 = np.array([[30.0, 10.0], [50.0, 5.0]])
    p1 = p0 + np.array([[4.0, 0.0], [2.0, 0.6]])  # the second leaves its row by 0.6 px
    d = sampson_distance(E, K, p0, p1)
    assert d[0] == pytest.approx(0.0, abs=1e-9)
    # fx = fy here, so the Sampson distance of a vertical offset e is e / √2 (split between both images)
    assert BA_CAMERA.fx == pytest.approx(BA_CAMERA.fy)
    assert d[1] == pytest.approx(0.6 / np.sqrt(2), rel=1e-6)


def test_monocular_start_waits_for_parallax_through_a_rotation_in_place():
    """Six frames turning in place (flow above the keyframe threshold, no parallax), then driving forward:
    the second keyframe waits for the drive, and the drive's direction and the turn come out right."""
    street = Street(0)
    turn = [pose(0.0, 5.0, yaw=np.radians(1.2 * i)) for i in range(6)]
    heading = np.radians(1.2 * 5)
    ahead = np.array([np.sin(heading), 0.0, np.cos(heading)])
    forward = [pose(*(np.array([0.0, 0.0, 5.0]) + 0.8 * (i + 1) * ahead)[[0, 2]], yaw=heading) for i in range(8)]
    seq = frames(street, np.stack(turn + forward))
    system = SlamSystem(SlamConfig())
    for f in seq:
        system.track(f)
    result = system.terminate()
    assert result.stats["waited_for_parallax"] >= 1 and result.stats["started_without_parallax"] == 0
    assert result.keyframe_indices[1] >= 6
    est = result.trajectory.relative_to_first().poses
    gt = np.linalg.inv(seq[0].gt_pose)[None] @ np.stack([f.gt_pose for f in seq])
    travelled = est[-1, :3, 3] - est[5, :3, 3]
    # measured: direction 0.05°, turn 5.99°, largest offset during the turn 0.14 % of the drive
    assert _angle_deg(travelled, gt[-1, :3, 3] - gt[5, :3, 3]) < 0.5
    turned = np.degrees(Rotation.from_matrix(est[5, :3, :3]).magnitude())
    assert turned == pytest.approx(6.0, abs=0.1)
    # no jump at the start: the turn happens in place
    assert np.linalg.norm(est[:6, :3, 3], axis=1).max() < 0.01 * np.linalg.norm(travelled)


def test_a_start_that_must_go_on_without_parallax_keeps_the_flat_depth():
    """Turning in place until the first keyframe's view is lost: the second keyframe comes from the
    motion-only fit and the first keyframe keeps its flat start instead of triangulated noise."""
    street = Street(0)
    seq = frames(street, np.stack([pose(0.0, 5.0, yaw=np.radians(2.5 * i)) for i in range(16)]))
    system = SlamSystem(SlamConfig())
    system.track(seq[0])
    system.frontend.add_keyframe = lambda k: None  # look at the start itself, before any BA
    for f in seq[1:]:
        system.track(f)
        if system.buffer.count > 1:
            break
    assert system.stats["started_without_parallax"] == 1
    assert system.buffer.count == 2
    first = system.buffer.disps[0]
    assert float(first.max() - first.min()) == 0.0


def test_chained_seed_carries_the_matches_and_the_median_flow_elsewhere():
    grid = pixel_coordinates(4, 5, np.float32)
    target = grid + np.float32([2.0, -1.0])
    target[0, 0, 0] += 5.0
    weight = np.ones((4, 5, 2), np.float32)
    weight[3, 4] = 0.0  # unmatched
    motion = Motion(0.0, 0.9, None, target, weight)
    seed = chained_seed(motion)
    assert np.allclose(seed[0, 0], grid[0, 0] + [7.0, -1.0]) and np.allclose(seed[1, 2], target[1, 2])
    assert np.allclose(seed[3, 4], grid[3, 4] + [2.0, -1.0])  # the median flow
