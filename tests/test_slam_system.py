"""SlamSystem end to end on a small analytic street: exact and DIS correspondences, robustness cases."""

import logging

import numpy as np
import pytest
from slam_scene import CAMERA, WEAKENING, ExactMatches, Street, drive, frames, pose, speeding_up

from slam_prior.errors import SlamPriorError
from slam_prior.priors import ground_truth_prior
from slam_prior.slam import SlamConfig, SlamSystem
from slam_prior.types import DepthPrediction, Frame

SMALL = CAMERA.resize(320, 96)


@pytest.fixture(scope="module")
def street():
    return Street(0)


def _run(frame_list, prior=ground_truth_prior, config=None, source=None):
    h = frame_list[0].intrinsics.height
    # the keyframe threshold is in BA pixels: scale it with the image
    system = SlamSystem(config or SlamConfig(height=h, keyframe_flow=4.0 * h / 192), source=source)
    for f in frame_list:
        system.track(f, prior(f) if prior else None)
    return system.terminate()


def _relative_gt(frame_list):
    P = np.stack([f.gt_pose for f in frame_list])
    return np.linalg.inv(P[0])[None] @ P


def _rotation_deg(A, B):
    R = A[..., :3, :3].swapaxes(-1, -2) @ B[..., :3, :3]
    return np.degrees(np.arccos(np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))


def test_exact_correspondences_recover_the_trajectory(street):
    seq = frames(street, drive(12))
    result = _run(seq, source=ExactMatches(seq))
    est = result.trajectory.relative_to_first().poses
    assert len(est) == 12
    assert np.abs(est[:, :3, 3] - _relative_gt(seq)[:, :3, 3]).max() < 1e-4
    assert result.keyframe_depths.shape == (len(result.keyframe_indices), 192, 640)


def test_gt_prior_with_dis_flow_tracks_the_street(street):
    """16 frames, 12 m: positions within 5 cm, the scale within 0.5 %, headings within 0.15° (measured:
    0.009 m, 0.001 %, 0.05°)."""
    seq = frames(street, drive(16))
    result = _run(seq)
    est, gt = result.trajectory.relative_to_first().poses, _relative_gt(seq)
    assert np.linalg.norm(est[:, :3, 3] - gt[:, :3, 3], axis=1).max() < 0.05
    assert abs(np.linalg.norm(est[-1, :3, 3]) / np.linalg.norm(gt[-1, :3, 3]) - 1) < 0.005
    assert _rotation_deg(est, gt).max() < 0.15
    # the BA depth of the first keyframe agrees with the truth where the truth is valid
    depth = result.keyframe_depths[0]
    good = (seq[0].gt_depth > 0) & (seq[0].gt_depth < 40) & (depth > 0)
    assert np.median(np.abs(depth[good] / seq[0].gt_depth[good] - 1)) < 0.03


def test_stationary_camera_makes_no_new_keyframes(street):
    T = pose(0.0, 5.0)
    seq = frames(street, np.stack([T] * 8), camera=SMALL)
    result = _run(seq)
    assert list(result.keyframe_indices) == [0]
    est = result.trajectory.relative_to_first().poses
    assert np.abs(est - np.eye(4)).max() < 1e-3


def test_pure_rotation_keeps_the_camera_in_place(street):
    seq = frames(street, np.stack([pose(0.0, 10.0, yaw=np.radians(1.5 * i)) for i in range(10)]), camera=SMALL)
    result = _run(seq)
    est, gt = result.trajectory.relative_to_first().poses, _relative_gt(seq)
    assert np.isfinite(est).all()
    assert _rotation_deg(est, gt).max() < 0.5
    assert np.linalg.norm(est[:, :3, 3], axis=1).max() < 0.1
    assert len(result.keyframe_indices) > 1


def test_textureless_frames_are_skipped_and_still_get_poses(street):
    poses = drive(14)
    seq = frames(street, poses, camera=SMALL)
    flat = Street(0, flat=True)
    for i in (6, 7):
        rgb, depth = flat.render(poses[i], SMALL)
        seq[i] = Frame(index=i, timestamp=seq[i].timestamp, rgb=rgb, intrinsics=SMALL, gt_depth=depth,
                       gt_pose=poses[i])
    result = _run(seq)
    assert result.stats["textureless"] == 2
    assert not set(result.keyframe_indices) & {6, 7}
    est, gt = result.trajectory.relative_to_first().poses, _relative_gt(seq)
    assert np.isfinite(est).all() and len(est) == 14
    # 320×96 input (a 40×12 BA grid) drifts more than full size: measured 0.45 m over 10 m
    assert np.linalg.norm(est[:, :3, 3] - gt[:, :3, 3], axis=1).max() < 0.6


def test_a_jump_starts_a_new_segment_with_a_warning(street, caplog):
    poses = drive(14)
    poses[8:, 2, 3] += 240.0  # teleport 240 m down the street
    seq = frames(street, poses, camera=SMALL)
    with caplog.at_level(logging.WARNING, logger="slam_prior.slam.system"):
        result = _run(seq)
    assert any("tracking lost" in r.getMessage() for r in caplog.records)
    assert result.segments.max() == 1 and result.stats["tracking_lost"] == 1
    # frames 8 and 9 match nothing and are skipped; the third unmatched frame starts the new segment
    assert result.stats["unmatched_frames"] == 2
    assert 10 in set(result.keyframe_indices) and not {8, 9} & set(result.keyframe_indices)
    assert np.isfinite(result.trajectory.poses).all()


def test_a_fast_drive_keeps_tracking_where_few_pixels_match_a_confirmed_guess(street):
    # 24 m/s at 10 frames/s, monocular: frames two apart match only 10-12 % of the pixels; their motion-only fits
    # explain 93-100 % of those within 0.5 px and turn the guess < 1°. Retried from the keyframe's own pose instead
    # (as when only the matched share counted), the run lost tracking once and ended 6.0 m off; measured 1.23 m.
    poses = drive(16, speed=24.0)
    seq = frames(street, poses, camera=SMALL)
    result = _run(seq, prior=None)
    assert result.stats["tracking_lost"] == 0 and result.segments.max() == 0
    est, gt = result.trajectory.relative_to_first().poses, _relative_gt(seq)
    scale = np.linalg.norm(gt[-1, :3, 3]) / np.linalg.norm(est[-1, :3, 3])  # monocular: scale-free
    assert np.linalg.norm(scale * est[:, :3, 3] - gt[:, :3, 3], axis=1).max() < 2.0


def test_a_glitched_frame_is_skipped_without_losing_tracking(street):
    poses = drive(14)
    seq = frames(street, poses, camera=SMALL)
    noise = np.random.default_rng(0).integers(0, 256, seq[7].rgb.shape, dtype=np.uint8)  # a corrupt frame
    seq[7] = Frame(index=7, timestamp=seq[7].timestamp, rgb=noise, intrinsics=SMALL, gt_depth=seq[7].gt_depth,
                   gt_pose=poses[7])
    result = _run(seq)
    assert result.stats["tracking_lost"] == 0 and result.stats["unmatched_frames"] == 1
    keyframes = set(result.keyframe_indices)
    assert 7 not in keyframes and {6, 8} <= keyframes
    est = result.trajectory.relative_to_first().poses
    # the skipped frame's pose is halfway between its keyframes' (interpolated, not refined on noise)
    assert np.linalg.norm(est[7, :3, 3] - 0.5 * (est[6, :3, 3] + est[8, :3, 3])) < 1e-3


@pytest.mark.parametrize("promote", [True, False])
def test_a_weakened_match_makes_the_frame_before_a_keyframe(street, promote):
    """Five frames at 6 m/s, then 24 m/s: frames two apart match ~11 % of the pixels, with fits that explain most of
    them. Such a frame's failed match makes the frame before (which held) a keyframe, and the frame is matched
    against it (measured: 3 frames made keyframes, nothing lost, 0.11 m off at most). Without it the retry from
    the keyframe's own pose takes the far street's matches at no motion, and tracking is lost (measured: once,
    19.7 m off): the demo drive's failure under one noise seed (eval/results/robustness_zen5.md)."""
    seq = frames(street, speeding_up(), camera=SMALL)
    config = SlamConfig(**WEAKENING, promote_explained=0.75 if promote else 2.0)
    result = _run(seq, config=config)
    est, gt = result.trajectory.relative_to_first().poses, _relative_gt(seq)
    error = np.linalg.norm(est[:, :3, 3] - gt[:, :3, 3], axis=1).max()
    if promote:
        assert result.stats["promoted"] >= 1
        assert result.stats["tracking_lost"] == 0 and result.stats["unmatched_frames"] == 0
        assert error < 0.3
    else:
        assert result.stats["promoted"] == 0
        assert result.stats["tracking_lost"] >= 1 or error > 2.0


@pytest.mark.parametrize("relocalise", [4, 0])
def test_a_frame_the_last_keyframe_cannot_match_relocalises_against_an_older_one(street, relocalise):
    """The camera is suddenly set back 12 m and drives on: the first frame after the jump is skipped, the
    next is placed from an older keyframe and the drive goes on from there (measured: 0.05 m off at most
    after the jump); without that the third unmatched frame starts a new segment at the last pose."""
    poses = drive(12)
    poses[8:, 2, 3] -= 12.0
    seq = frames(street, poses, camera=SMALL)
    result = _run(seq, config=SlamConfig(height=96, keyframe_flow=2.0, relocalise_keyframes=relocalise))
    est, gt = result.trajectory.relative_to_first().poses, _relative_gt(seq)
    if relocalise:
        assert result.stats["relocalised"] >= 1 and result.stats["tracking_lost"] == 0
        assert result.stats["unmatched_frames"] == 1
        assert np.linalg.norm(est[9:, :3, 3] - gt[9:, :3, 3], axis=1).max() < 0.3
    else:
        assert result.stats["relocalised"] == 0 and result.stats["tracking_lost"] == 1


def test_an_exposure_drop_mid_drive_does_not_disturb_tracking(street):
    """Every frame from the 10th at half the brightness (measured largest position error 0.013 m, 0.011 m
    without the drop: DIS compares mean-normalised patches)."""
    poses = drive(20)
    seq = [Frame(index=f.index, timestamp=f.timestamp, rgb=(f.rgb // 2 if f.index >= 10 else f.rgb),
                 intrinsics=f.intrinsics, gt_depth=f.gt_depth, gt_pose=f.gt_pose) for f in frames(street, poses)]
    result = _run(seq, config=SlamConfig())
    est, gt = result.trajectory.relative_to_first().poses, _relative_gt(seq)
    assert result.stats["unmatched_frames"] == 0 and result.stats["tracking_lost"] == 0
    assert np.linalg.norm(est[:, :3, 3] - gt[:, :3, 3], axis=1).max() < 0.03


def test_invalid_prior_values_are_ignored(street):
    seq = frames(street, drive(10), camera=SMALL)
    rng = np.random.default_rng(0)

    def spoiled(frame):
        depth = frame.gt_depth.copy()
        bad = rng.random(depth.shape)
        depth[bad < 0.05] = np.nan
        depth[(bad >= 0.05) & (bad < 0.1)] = np.inf
        depth[(bad >= 0.1) & (bad < 0.15)] = -3.0
        return DepthPrediction(depth=depth)

    result = _run(seq, prior=spoiled)
    est, gt = result.trajectory.relative_to_first().poses, _relative_gt(seq)
    assert np.isfinite(est).all() and np.isfinite(result.keyframe_depths).all()
    assert np.linalg.norm(est[:, :3, 3] - gt[:, :3, 3], axis=1).max() < 0.3


def test_monocular_mode_runs_scale_free(street):
    """Without a prior the scale is arbitrary; the direction and the relative step lengths are not
    (measured: direction cosine 0.86, steps within 9.5 % of the first)."""
    seq = frames(street, drive(12))
    result = _run(seq, prior=None)
    est, gt = result.trajectory.relative_to_first().poses, _relative_gt(seq)
    assert np.isfinite(est).all() and result.stats["tracking_lost"] == 0
    d_est, d_gt = est[-1, :3, 3], gt[-1, :3, 3]
    assert np.dot(d_est, d_gt) / (np.linalg.norm(d_est) * np.linalg.norm(d_gt)) > 0.8
    kf = result.keyframe_indices
    steps = np.linalg.norm(np.diff(est[kf, :3, 3], axis=0), axis=1) / np.linalg.norm(
        np.diff(gt[kf, :3, 3], axis=0), axis=1)
    assert len(steps) >= 3 and np.abs(steps[:3] / steps[0] - 1).max() < 0.14


def test_bad_input_is_rejected(street):
    system = SlamSystem(SlamConfig(height=96))
    seq = frames(street, drive(2), camera=SMALL)
    system.track(seq[0])
    other = Frame(index=1, timestamp=0.1, rgb=np.zeros((192, 640, 3), np.uint8), intrinsics=CAMERA)
    with pytest.raises(SlamPriorError, match="intrinsics changed"):
        system.track(other)
    with pytest.raises(SlamPriorError, match="depth prior is"):
        system.track(seq[1], DepthPrediction(depth=np.ones((10, 10), np.float32)))
    with pytest.raises(SlamPriorError, match="no frames"):
        SlamSystem().terminate()
    with pytest.raises(SlamPriorError, match="flow_preset"):
        SlamConfig(flow_preset="slow")


def _stop_with_a_passing_car(street):
    """Drive, slow to a stop, stand while a car crosses 4 m ahead (a third of the image), drive on."""
    speed = np.r_[np.full(10, 0.8), np.linspace(0.8, 0, 10), np.zeros(12), np.linspace(0, 0.8, 10)]
    z = np.cumsum(speed)
    seq = []
    for i, zi in enumerate(z):
        T = pose(0.3 * np.sin(0.1 * i), zi)
        car = (-5 + 0.7 * (i - 18), z[20] + 4.0) if 18 <= i < 34 else None
        rgb, depth = street.render(T, CAMERA, car=car)
        seq.append(Frame(index=i, timestamp=i / 10, rgb=rgb, intrinsics=CAMERA, gt_depth=depth, gt_pose=T))
    return seq


@pytest.mark.parametrize(("prior", "bound"), [(ground_truth_prior, 0.15), (None, 0.25)], ids=["gt", "monocular"])
def test_a_car_crossing_a_stopped_camera_does_not_move_it(street, prior, bound):
    """The crossing car's matches are dropped by the BA's gate (measured largest position error with the gt
    prior 0.022 m on an AVX2 CPU and 0.079 m on an AVX-512 one, same code, other floating-point results; and
    0.095 m monocular after scaling; without the gate 0.88 m and 1.45 m)."""
    seq = _stop_with_a_passing_car(street)
    result = _run(seq, prior=prior, config=SlamConfig())
    est, gt = result.trajectory.relative_to_first().poses, _relative_gt(seq)
    if prior is None:  # scale-free: scale by the end point
        est[:, :3, 3] *= np.linalg.norm(gt[-1, :3, 3]) / np.linalg.norm(est[-1, :3, 3])
    assert np.linalg.norm(est[:, :3, 3] - gt[:, :3, 3], axis=1).max() < bound
