"""The keyframe pairs' translation parallax (slam/parallax.py): hand-computed cases, its independence of the
scale, and SlamSystem's warning for a monocular run that turns in place."""

import logging

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from slam_scene import Street, drive, frames, pose

from slam_prior.camera import Pinhole
from slam_prior.slam import SlamConfig, SlamSystem
from slam_prior.slam.parallax import keyframe_parallax, pair_parallax

CAMERA = Pinhole(40.0, 40.0, 39.5, 11.5, 80, 24)  # a BA grid


def _relative(rotation_deg, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.radians(rotation_deg)).as_matrix()
    T[:3, 3] = t
    return T


def test_a_sideways_step_in_front_of_a_wall_moves_every_pixel_by_f_t_over_z():
    disp = np.full((24, 80), 1.0 / 8.0)  # a wall 8 m ahead
    value = pair_parallax(np.eye(4), _relative([0, 0, 0], [0.4, 0.0, 0.0]), disp, CAMERA, 1e-3)
    assert value == pytest.approx(40.0 * 0.4 / 8.0, rel=1e-12)


def test_a_turn_alone_has_no_parallax_and_the_scale_does_not_matter():
    rng = np.random.default_rng(0)
    disp = rng.uniform(0.05, 0.5, (24, 80))
    assert pair_parallax(np.eye(4), _relative([1.0, 6.0, -0.5], [0.0, 0.0, 0.0]), disp, CAMERA, 1e-3) == 0.0
    moved = _relative([1.0, 6.0, -0.5], [0.2, -0.05, 0.6])
    scaled = moved.copy()
    scaled[:3, 3] *= 7.0
    T_i = _relative([0.0, -20.0, 3.0], [1.0, 2.0, 3.0])  # world-to-camera of keyframe i; j = moved · i
    a = pair_parallax(T_i, moved @ T_i, disp, CAMERA, 1e-3)
    T_i_scaled = T_i.copy()
    T_i_scaled[:3, 3] *= 7.0
    b = pair_parallax(T_i_scaled, scaled @ T_i_scaled, disp / 7.0, CAMERA, 1e-6)
    assert a > 0 and b == pytest.approx(a, rel=1e-9)


def test_the_principal_ray_turned_and_stepped_sideways():
    """One pixel: the ray (0, 0, 1) turned by θ about y goes to (sin θ, 0, cos θ); a step t_x at inverse depth ρ
    adds ρ·t_x to x, which the projection divides by cos θ."""
    disp = np.zeros((24, 80))
    disp[11, 39] = 0.25  # the principal pixel (cx = 39.5 lies between columns: its ray is x = -0.5 / fx)
    theta, tx = np.radians(3.0), 0.3
    value = pair_parallax(np.eye(4), _relative([0, 3.0, 0], [tx, 0, 0]), disp, CAMERA, 1e-3)
    ray = np.array([-0.5 / 40.0, -0.5 / 40.0, 1.0])
    R = Rotation.from_rotvec([0, theta, 0]).as_matrix()
    turned, moved = R @ ray, R @ ray + 0.25 * np.array([tx, 0, 0])
    expected = np.hypot(40.0 * (moved[0] / moved[2] - turned[0] / turned[2]),
                        40.0 * (moved[1] / moved[2] - turned[1] / turned[2]))
    assert expected == pytest.approx(40.0 * 0.25 * tx / np.cos(theta), rel=2e-3)  # nearly the formula above
    assert value == pytest.approx(expected, rel=1e-12)


def test_pairs_across_a_segment_start_and_pairs_that_see_nothing_are_left_out():
    disp = np.full((3, 24, 80), 1.0 / 8.0)
    poses = np.stack([np.eye(4), _relative([0, 0, 0], [0.4, 0, 0]), _relative([0, 0, 0], [0.8, 0, 0])])
    assert keyframe_parallax(poses, disp, np.array([0, 0, 1]), CAMERA, 1e-3) == pytest.approx([2.0])
    behind = np.stack([np.eye(4), _relative([0, 180.0, 0], [0, 0, 0])])  # turned away: nothing in front
    assert len(keyframe_parallax(behind, disp[:2], np.zeros(2), CAMERA, 1e-3)) == 0


def _run(poses, caplog):
    system = SlamSystem(SlamConfig())
    with caplog.at_level(logging.WARNING, logger="slam_prior.slam.system"):
        for f in frames(Street(0), poses):
            system.track(f)
        result = system.terminate()
    warned = [r for r in caplog.records if "mostly turns" in r.getMessage()]
    caplog.clear()
    return result.stats["keyframe_parallax"], warned


def test_a_monocular_turn_in_place_is_warned_about_and_a_drive_is_not(caplog):
    turning = np.stack([pose(0.01 * i, 5.0, yaw=np.radians(2.5 * i)) for i in range(16)])
    parallax, warned = _run(turning, caplog)
    assert parallax < 0.5 and len(warned) == 1  # measured 0.05 BA px (1 cm sideways a frame, 5-20 m away)
    parallax, warned = _run(drive(16), caplog)
    assert parallax > 0.5 and not warned  # measured 2.5
