"""Rolling-shutter correction: rotation rates of a trajectory, the row warps, and a simulated
rolling-shutter image corrected back to its global-shutter original."""

import numpy as np
import pytest

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError
from slam_prior.geometry.rolling_shutter import (
    UnrolledFrames,
    angular_velocities,
    unroll_frame,
    unroll_prediction,
    unrolling,
)
from slam_prior.types import DepthPrediction, Frame, Trajectory

CAM = Pinhole(300.0, 300.0, 159.5, 119.5, 320, 240)


def rotation(rotvec):
    """Rodrigues' formula, written out here so that the test does not reuse the module's exponential."""
    theta = np.linalg.norm(rotvec)
    if theta == 0:
        return np.eye(3)
    k = np.array([[0, -rotvec[2], rotvec[1]], [rotvec[2], 0, -rotvec[0]], [-rotvec[1], rotvec[0], 0]]) / theta
    return np.eye(3) + np.sin(theta) * k + (1 - np.cos(theta)) * k @ k


def test_constant_rotation_rate_is_recovered_at_every_pose():
    omega = np.array([0.3, -1.2, 0.5])  # rad/s in the camera frame
    stamps = np.cumsum(np.r_[0.0, np.random.default_rng(0).uniform(0.02, 0.04, 9)])
    start = rotation(np.array([0.4, 1.1, -0.7]))  # not the identity: world- and camera-frame rates differ
    poses = np.tile(np.eye(4), (10, 1, 1))
    for i, t in enumerate(stamps):
        poses[i, :3, :3] = start @ rotation(omega * t)  # R_wc(t) = R0 exp(ω t): camera-frame rates ω
        poses[i, :3, 3] = [0.1 * t, 0.0, -0.2 * t]
    np.testing.assert_allclose(angular_velocities(Trajectory(stamps, poses)), np.tile(omega, (10, 1)), atol=1e-9)


def test_a_restart_jump_or_repeated_timestamps_give_no_rate():
    stamps = np.array([0.0, 0.033, 0.066, 0.1, 0.1])
    poses = np.tile(np.eye(4), (5, 1, 1))
    poses[2:, :3, :3] = rotation(np.array([0.0, 1.0, 0.0]))  # a 57° jump between two frames: a restart
    poses[4, :3, :3] = poses[4, :3, :3] @ rotation(np.array([0.01, 0.0, 0.0]))  # a turn at the same time stamp
    rates = angular_velocities(Trajectory(stamps, poses))
    np.testing.assert_array_equal(rates[1:3], 0.0)  # the jump: 57° in 0.033-0.066 s is over MAX_RATE
    np.testing.assert_allclose(rates[3], [0.01 / 0.034, 0.0, 0.0], atol=1e-9)  # only the turn, up to rounding
    np.testing.assert_array_equal(rates[4], 0.0)  # its neighbours (itself and the frame before) share a time stamp


def test_one_rate_per_frame_is_required():
    with pytest.raises(SlamPriorError, match="rotation rates"):
        UnrolledFrames([Frame(0, 0.0, np.zeros((240, 320, 3), np.uint8), CAM)] * 3, np.zeros((2, 3)), 0.03)


def test_maps_are_the_identity_on_the_middle_row_and_a_rotation_elsewhere():
    omega, readout = np.array([0.0, 2.0, 0.0]), 0.03
    correction = unrolling(CAM, omega, readout)
    map_x, map_y = correction.map_x, correction.map_y
    u = np.arange(CAM.width)
    np.testing.assert_allclose(map_x[CAM.height // 2], u, atol=1e-4)
    row = 10
    t = (row - CAM.height / 2) / CAM.height * readout
    k = np.array([[CAM.fx, 0, CAM.cx], [0, CAM.fy, CAM.cy], [0, 0, 1]])
    source = k @ rotation(-omega * t) @ np.linalg.inv(k) @ np.stack([u, np.full(CAM.width, row), np.ones(CAM.width)])
    np.testing.assert_allclose(map_x[row], source[0] / source[2], atol=1e-3)
    np.testing.assert_allclose(map_y[row], source[1] / source[2], atol=1e-3)


def textured_image(rng):
    import cv2

    noise = rng.uniform(0, 255, (CAM.height // 8, CAM.width // 8, 3)).astype(np.float32)
    return cv2.resize(noise, (CAM.width, CAM.height), interpolation=cv2.INTER_CUBIC).clip(0, 255).astype(np.uint8)


@pytest.mark.parametrize("omega", [[0.0, 3.0, 0.0], [1.5, 0.0, 2.0]])
def test_a_simulated_rolling_shutter_image_is_corrected_to_the_global_shutter_one(omega):
    import cv2

    omega, readout = np.array(omega), 0.03
    rng = np.random.default_rng(1)
    global_shutter = textured_image(rng)
    # capture: row v sees the scene at its own time, i.e. the global-shutter image rotated by +ω t_v
    k = np.array([[CAM.fx, 0, CAM.cx], [0, CAM.fy, CAM.cy], [0, 0, 1]])
    map_x = np.empty((CAM.height, CAM.width), np.float32)
    map_y = np.empty_like(map_x)
    u = np.arange(CAM.width)
    for v in range(CAM.height):
        t = (v - CAM.height / 2) / CAM.height * readout
        p = k @ rotation(omega * t) @ np.linalg.inv(k) @ np.stack([u, np.full(CAM.width, v), np.ones(CAM.width)])
        map_x[v], map_y[v] = p[0] / p[2], p[1] / p[2]
    captured = cv2.remap(global_shutter, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    frame = Frame(0, 0.0, captured, CAM, gt_depth=np.full((CAM.height, CAM.width), 2.0, np.float32))
    corrected = unroll_frame(frame, omega, readout)
    inner = (slice(30, -30), slice(30, -30))

    def error(image):
        return np.abs(image[inner].astype(float) - global_shutter[inner].astype(float)).mean()

    assert error(corrected.rgb) < 0.2 * error(captured)
    # the depth moves into the middle row's frame: ±1.4 % here (exactly: the sphere test below)
    assert corrected.gt_depth.shape == frame.gt_depth.shape
    np.testing.assert_allclose(corrected.gt_depth[inner], 2.0, rtol=0.02)
    assert unroll_frame(frame, omega, 0.0) is frame  # a global shutter: nothing to do


def sphere_view(radius: float):
    """Depth (z, metres) and normals (facing the camera) of a sphere of `radius` centred on the camera, seen
    from any orientation: a rotation about the centre leaves the view the same, so the corrected image must
    show exactly this view again."""
    uv = CAM.pixel_grid()
    rays = np.stack([(uv[..., 0] - CAM.cx) / CAM.fx, (uv[..., 1] - CAM.cy) / CAM.fy, np.ones(uv.shape[:2])], -1)
    length = np.linalg.norm(rays, axis=-1)
    return (radius / length).astype(np.float32), (-rays / length[..., None]).astype(np.float32)


@pytest.mark.parametrize("omega", [[0.0, 3.0, 0.0], [1.5, -1.0, 2.0]])
def test_an_unrolled_prediction_is_the_depth_and_normals_in_the_middle_rows_frame(omega):
    depth, normal = sphere_view(5.0)
    captured = DepthPrediction(depth=depth, normal=normal, confidence=np.ones_like(depth), kappa=depth.copy())
    correction = unrolling(CAM, np.array(omega), 0.03)
    corrected = unroll_prediction(captured, correction)
    inner = (slice(20, -20), slice(20, -20))
    # nearest-neighbour sampling moves a pixel by ≤ 0.5 px: z changes by < 0.1 % there, a normal by < 0.1°
    np.testing.assert_allclose(corrected.depth[inner], depth[inner], rtol=1e-3)
    np.testing.assert_allclose(corrected.normal[inner], normal[inner], atol=2e-3)
    # without the change of frame the rows far from the middle would be off by percents and degrees
    off = np.abs(cv_nearest(depth, correction)[inner] / depth[inner] - 1).max()
    assert off > 0.01
    assert corrected.confidence[inner].min() == 1.0 and corrected.kappa.shape == depth.shape
    # the ground-truth depth of a frame is moved the same way
    frame = Frame(0, 0.0, np.zeros((CAM.height, CAM.width, 3), np.uint8), CAM, gt_depth=depth)
    np.testing.assert_array_equal(unroll_frame(frame, np.array(omega), 0.03).gt_depth, corrected.depth)


def cv_nearest(values, correction):
    import cv2

    return cv2.remap(values, correction.map_x, correction.map_y, cv2.INTER_NEAREST)


def test_unrolled_frames_read_lazily_with_one_rate_per_frame():
    frames = [Frame(i, 0.1 * i, textured_image(np.random.default_rng(i)), CAM) for i in range(3)]
    omegas = np.array([[0.0, 0.0, 0.0], [0.0, 2.0, 0.0], [1.0, 0.0, 0.0]])
    view = UnrolledFrames(frames, omegas, 0.03)
    assert len(view) == 3
    assert view[0] is frames[0]  # no rotation: the frame itself
    np.testing.assert_array_equal(view[1].rgb, unroll_frame(frames[1], omegas[1], 0.03).rgb)
    assert [f.index for f in view[1:]] == [1, 2]
