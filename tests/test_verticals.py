"""The world's vertical from an image's lines, and the BA residual that holds keyframes to it."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from slam_prior.camera import Pinhole
from slam_prior.geometry import lie
from slam_prior.geometry.vertical import vertical_direction
from slam_prior.slam.ba import BAOptions, dense_ba
from slam_prior.slam.verticals import (
    VerticalPriorOptions,
    Verticals,
    linearise_verticals,
    vertical_constraints,
    world_up,
)

CAMERA = Pinhole(300.0, 300.0, 160.0, 120.0, 320, 240)


def _angle(a, b) -> float:
    return math.degrees(math.acos(min(1.0, float(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b)))))


def _image_of_lines(directions: list[np.ndarray], seed: int = 0, count: int = 24) -> np.ndarray:
    """A grey image of bright 3D bars (poles 0.1 m wide) along the given camera-frame directions, 4–15 m away
    across the view: both edges of a bar are images of lines along its direction."""
    rng = np.random.default_rng(seed)
    image = rng.normal(60, 4, (CAMERA.height, CAMERA.width)).clip(0, 255).astype(np.uint8)
    for k in range(count):
        direction = directions[k % len(directions)]
        z = rng.uniform(4.0, 15.0)
        base = np.array([rng.uniform(-0.45, 0.45) * z, rng.uniform(-0.1, 0.3) * z, z])
        side = np.cross(direction, base)  # across the line of sight
        side *= 0.1 / np.linalg.norm(side)
        corners = [base - 0.8 * direction, base + 1.6 * direction, base + 1.6 * direction + side,
                   base - 0.8 * direction + side]
        shift = 8  # sub-pixel corners
        pixels = np.array([[CAMERA.fx * p[0] / p[2] + CAMERA.cx, CAMERA.fy * p[1] / p[2] + CAMERA.cy]
                           for p in corners])
        cv2.fillConvexPoly(image, np.round(pixels * 2**shift).astype(np.int32), 200, cv2.LINE_AA, shift)
    return image


def _up_in_camera(pitch_deg: float, roll_deg: float) -> np.ndarray:
    R_cw = Rotation.from_euler("xz", [pitch_deg, roll_deg], degrees=True).as_matrix()
    return R_cw @ np.array([0.0, -1.0, 0.0])


@pytest.mark.parametrize(("pitch", "roll"), [(0.0, 0.0), (4.0, -3.0), (-6.0, 8.0)])
def test_the_vertical_of_a_tilted_camera_is_found_from_its_lines(pitch, roll):
    up = _up_in_camera(pitch, roll)
    estimate = vertical_direction(_image_of_lines([up]), CAMERA)
    assert estimate is not None
    assert _angle(estimate.up, up) < 0.5  # end points found to a few tenths of a pixel
    assert estimate.inliers >= 16


def test_lines_along_other_directions_do_not_pull_the_vertical():
    up = _up_in_camera(3.0, 2.0)
    lean = Rotation.from_euler("z", 15, degrees=True).as_matrix() @ up  # a leaning ramp, a crane
    estimate = vertical_direction(_image_of_lines([up, up, lean], seed=0, count=21), CAMERA)
    assert estimate is not None
    assert _angle(estimate.up, up) < 0.5


def test_no_vertical_without_vertical_lines_or_beyond_the_tilt_bound():
    flat = _image_of_lines([np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])], seed=1)
    assert vertical_direction(flat, CAMERA) is None
    assert vertical_direction(_image_of_lines([_up_in_camera(0.0, 30.0)], seed=2), CAMERA) is None
    blank = np.full((CAMERA.height, CAMERA.width), 90, np.uint8)
    assert vertical_direction(blank, CAMERA) is None


def _random_poses(n: int, seed: int) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    M = np.tile(np.eye(4), (n, 1, 1))
    M[:, :3, :3] = Rotation.from_rotvec(rng.normal(0, 0.1, (n, 3))).as_matrix()
    M[:, :3, 3] = rng.normal(0, 1.0, (n, 3))
    return lie.from_matrix(torch.from_numpy(M))


def test_the_jacobian_of_the_vertical_residual_matches_finite_differences():
    poses = _random_poses(3, seed=4)
    g = torch.tensor([0.05, -0.99, 0.1], dtype=torch.float64)
    verticals = Verticals(torch.arange(3), torch.nn.functional.normalize(torch.randn(3, 3, dtype=torch.float64)),
                          g / g.norm(), 1.0, 1.0)
    r0, J, _ = linearise_verticals(poses, verticals)
    eps = 1e-6
    for k in range(6):
        xi = torch.zeros(3, 6, dtype=torch.float64)
        xi[:, k] = eps
        r1 = linearise_verticals(lie.retract(poses, xi), verticals)[0]
        assert torch.allclose((r1 - r0) / eps, J[:, :, k], atol=1e-5)


def test_world_up_is_the_mean_measured_direction_at_the_current_poses():
    poses = _random_poses(5, seed=5)
    g = torch.nn.functional.normalize(torch.tensor([0.1, -1.0, 0.05], dtype=torch.float64), dim=0)
    measured = lie.matrix(poses)[:, :3, :3] @ g  # every keyframe sees g exactly
    assert torch.allclose(world_up(poses, measured, anchor=3), g, atol=1e-12)
    measured[4] = float("nan")  # not measured: left out
    measured[3] = -measured[3]  # far from g: gated
    constraints = vertical_constraints(poses, measured, 0, VerticalPriorOptions())
    assert constraints.index.tolist() == [0, 1, 2]
    later = vertical_constraints(poses, measured, 1, VerticalPriorOptions())  # a window from keyframe 1 on
    assert later.index.tolist() == [0, 1] and torch.allclose(later.world_up, g, atol=1e-12)


def test_the_ba_turns_free_keyframes_to_their_measured_vertical_about_their_centres():
    """No flow edges: only the vertical residuals act; the fixed first keyframe defines g."""
    true = _random_poses(4, seed=6)
    g = torch.nn.functional.normalize(torch.tensor([0.0, -1.0, 0.02], dtype=torch.float64), dim=0)
    measured = lie.matrix(true)[:, :3, :3] @ g
    start = true.clone()
    tilt = torch.zeros(4, 6, dtype=torch.float64)
    tilt[1:, 3] = torch.tensor([0.02, -0.03, 0.04])  # pitch errors: about each camera's x axis
    start = lie.retract(start, tilt)
    verticals = Verticals(torch.arange(4), measured, g, 1e4, math.radians(90))
    empty = torch.zeros(0, dtype=torch.long)
    poses, _, _ = dense_ba(start, torch.ones(4, 2, 2), torch.tensor([2.0, 2.0, 1.0, 1.0]), empty, empty,
                           torch.zeros(0, 2, 2, 2), torch.zeros(0, 2, 2, 2), torch.tensor([True, False, False, False]),
                           verticals=verticals, options=BAOptions(iterations=5))
    R = lie.matrix(poses)[:, :3, :3]
    assert torch.allclose(R @ g, measured, atol=1e-6)
    assert torch.allclose(poses[0], start[0])
    # the residual has no translation part: every camera centre stays where it was
    centres = [lie.matrix(lie.inverse(p))[:, :3, 3] for p in (poses, start)]
    assert torch.allclose(centres[0], centres[1], atol=1e-9)
