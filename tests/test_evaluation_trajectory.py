"""Alignment (none / SE3 / Sim3 / scale) and APE / RPE through evo, against known transforms and hand values."""

import math

import numpy as np
import pytest

from slam_prior.errors import SlamPriorError
from slam_prior.evaluation.odometry import evaluate_odometry
from slam_prior.evaluation.trajectory import align, associate, pose_errors
from slam_prior.geometry.rotation import quat_xyzw_to_matrix
from slam_prior.types import Trajectory


def wavy_trajectory(n: int = 60) -> Trajectory:
    """A non-degenerate 3-D path with turning cameras, T_wc."""
    i = np.arange(n, dtype=np.float64)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, 3] = np.stack([3 * np.sin(i / 9), 0.5 * np.cos(i / 5), 0.4 * i], axis=1)
    quats = np.stack([0.1 * np.sin(i / 7), 0.2 * np.cos(i / 11), 0.05 * i / n, np.ones(n)], axis=1)
    poses[:, :3, :3] = quat_xyzw_to_matrix(quats)
    return Trajectory(i * 0.1, poses)


def similarity(scale: float) -> np.ndarray:
    S = np.eye(4)
    S[:3, :3] = quat_xyzw_to_matrix(np.array([0.3, -0.2, 0.5, 0.8])) * scale
    S[:3, 3] = [1.0, -4.0, 2.5]
    return S


def apply_similarity(trajectory: Trajectory, S: np.ndarray) -> Trajectory:
    """Move a trajectory by x -> S x (rotations by the rotation part only)."""
    scale = np.cbrt(np.linalg.det(S[:3, :3]))
    R = S[:3, :3] / scale
    poses = trajectory.poses.copy()
    poses[:, :3, :3] = R[None] @ poses[:, :3, :3]
    poses[:, :3, 3] = poses[:, :3, 3] @ S[:3, :3].T + S[:3, 3]
    return Trajectory(trajectory.timestamps.copy(), poses)


def test_none_leaves_the_estimate_alone():
    gt = wavy_trajectory()
    est = apply_similarity(gt, similarity(1.0))
    aligned, alignment = align(gt, est, "none")
    np.testing.assert_array_equal(aligned.poses, est.poses)
    assert alignment.scale == 1.0


def test_sim3_recovers_a_known_similarity():
    gt = wavy_trajectory()
    S = similarity(0.25)
    est = apply_similarity(gt, S)
    aligned, alignment = align(gt, est, "sim3")
    assert alignment.scale == pytest.approx(4.0, rel=1e-9)
    S_inv = np.linalg.inv(S)
    np.testing.assert_allclose(alignment.rotation * alignment.scale, S_inv[:3, :3], atol=1e-9)
    np.testing.assert_allclose(aligned.poses, gt.poses, atol=1e-9)
    errors = pose_errors(gt, aligned)
    assert errors.ate_rmse < 1e-9 and errors.rpe_trans < 1e-9 and errors.rpe_rot < 1e-5


def test_se3_recovers_rigid_motion_but_not_scale():
    gt = wavy_trajectory()
    aligned, alignment = align(gt, apply_similarity(gt, similarity(1.0)), "se3")
    assert alignment.scale == 1.0
    np.testing.assert_allclose(aligned.poses, gt.poses, atol=1e-9)
    aligned_scaled, _ = align(gt, apply_similarity(gt, similarity(0.5)), "se3")
    assert pose_errors(gt, aligned_scaled).ate_rmse > 0.1


def test_scale_only_fixes_scale_about_the_origin():
    gt = wavy_trajectory()
    half = Trajectory(gt.timestamps, gt.poses.copy())
    half.poses[:, :3, 3] *= 0.5
    aligned, alignment = align(gt, half, "scale")
    assert alignment.scale == pytest.approx(2.0, rel=1e-9)
    np.testing.assert_array_equal(alignment.rotation, np.eye(3))
    np.testing.assert_allclose(aligned.poses, gt.poses, atol=1e-9)


def test_ape_and_rpe_by_hand():
    n = 50
    gt_poses = np.tile(np.eye(4), (n, 1, 1))
    gt_poses[:, 0, 3] = np.arange(n)  # 1 m a frame along x
    est_poses = gt_poses.copy()
    est_poses[:, 0, 3] *= 1.1  # 1.1 m a frame
    est_poses[:, :3, 3] += [0.0, 0.3, 0.4]  # constant world offset: APE only
    gt, est = Trajectory(np.arange(n), gt_poses), Trajectory(np.arange(n), est_poses)
    errors = pose_errors(gt, est)
    per_pose = np.sqrt((0.1 * np.arange(n)) ** 2 + 0.5**2)
    assert errors.ate_rmse == pytest.approx(math.sqrt(np.mean(per_pose**2)), rel=1e-12)
    assert errors.rpe_trans == pytest.approx(0.1, rel=1e-9)
    assert errors.rpe_rot == pytest.approx(0.0, abs=1e-9)


def test_bad_inputs_raise_clear_errors():
    gt = wavy_trajectory()
    with pytest.raises(SlamPriorError, match="unknown alignment"):
        align(gt, gt, "affine")
    with pytest.raises(SlamPriorError, match="60 poses but the estimate has 59"):
        align(gt, Trajectory(gt.timestamps[:-1], gt.poses[:-1]), "se3")
    still = Trajectory(gt.timestamps, np.tile(np.eye(4), (len(gt), 1, 1)))
    with pytest.raises(SlamPriorError, match="degenerate"):
        align(gt, still, "sim3")


def test_association_by_timestamp_pairs_matching_poses():
    gt = wavy_trajectory()
    keep = np.arange(0, len(gt), 3)  # the estimate has every third pose, 2 ms late
    est = Trajectory(gt.timestamps[keep] + 0.002, gt.poses[keep])
    gt_assoc, est_assoc = associate(gt, est)
    assert len(gt_assoc) == len(est_assoc) == len(keep)
    np.testing.assert_allclose(gt_assoc.poses, gt.poses[keep])
    result = evaluate_odometry(gt, est, "se3", by_timestamp=True)
    assert result.errors.ate_rmse < 1e-9
    with pytest.raises(SlamPriorError, match="associate"):
        associate(gt, Trajectory(gt.timestamps + 100.0, gt.poses))


def test_kitti_metric_follows_the_fitted_scale():
    gt = wavy_trajectory(1200)  # about 480 m
    est = Trajectory(gt.timestamps, gt.poses.copy())
    est.poses[:, :3, 3] *= 0.5  # monocular estimate at half scale
    metric = evaluate_odometry(gt, est, "none")
    assert metric.kitti.t_rel > 40.0
    for mode in ("sim3", "scale"):
        fitted = evaluate_odometry(gt, est, mode)
        assert fitted.alignment.scale == pytest.approx(2.0, rel=1e-9)
        assert fitted.kitti.t_rel == pytest.approx(0.0, abs=1e-7)
    rigid = evaluate_odometry(gt, est, "se3")
    assert rigid.kitti.t_rel == pytest.approx(metric.kitti.t_rel, rel=1e-9)  # relative poses ignore SE3


def test_rotation_angle_from_the_trace_of_known_rotations():
    from scipy.spatial.transform import Rotation

    from slam_prior.geometry.rotation import rotation_angle_deg

    angles = np.array([0.0, 1.0, 30.0, 90.0, 179.0])
    R = Rotation.from_rotvec(np.radians(angles)[:, None] * np.array([0.6, 0.0, 0.8])).as_matrix()
    np.testing.assert_allclose(rotation_angle_deg(R), angles, atol=1e-5)
    assert rotation_angle_deg(np.eye(3) * (1 + 1e-12)) == 0.0  # rounding past cos = 1 is clipped, not NaN
