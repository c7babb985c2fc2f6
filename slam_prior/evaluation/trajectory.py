"""Trajectory alignment and APE / RPE, through evo.

Alignment modes (the estimate is moved onto the ground truth, which stays fixed):

- ``none``: metric, as estimated;
- ``se3``: rigid Umeyama fit of the camera positions;
- ``sim3``: Umeyama fit with scale (the fitted scale is reported);
- ``scale``: only the Umeyama scale, applied to the estimate's positions about the world origin
  (evo's "correct only scale").

Poses are camera-to-world T_wc, positions in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam_prior.errors import SlamPriorError
from slam_prior.evaluation.pose_pairs import check_pose_pairs
from slam_prior.io.trajectory import from_evo, to_evo
from slam_prior.types import Trajectory

PAIRING_FIX = "give one estimated pose per ground-truth pose (or associate them by timestamp first)"

ALIGN_MODES = ("none", "se3", "sim3", "scale")
MAX_TIME_DIFF = 0.01  # seconds, for associating TUM-style timestamps


@dataclass(frozen=True)
class Alignment:
    """est_aligned = scale · R · p + t for positions (rotations are rotated by R)."""

    mode: str
    rotation: np.ndarray  # 3×3
    translation: np.ndarray  # 3, metres
    scale: float


@dataclass(frozen=True)
class PoseErrors:
    """APE and RPE statistics (RMSE over all poses / consecutive pairs)."""

    ate_rmse: float  # metres, translation APE after alignment
    rpe_trans: float  # metres per frame step
    rpe_rot: float  # degrees per frame step


def alignment_for_prior(prior: str | None, camera_height: float | None = None) -> str:
    """How a run is scored: a metric prior's trajectory (or one held metric by the camera's height above the
    road) as it is ('none'), monocular ('none' prior) after a Sim3 fit, as monocular methods are reported."""
    return "sim3" if prior in (None, "none") and camera_height is None else "none"


def associate(gt: Trajectory, est: Trajectory, max_diff: float = MAX_TIME_DIFF) -> tuple[Trajectory, Trajectory]:
    """Keep the pose pairs whose timestamps match within `max_diff` seconds (evo's association)."""
    from evo.core import sync

    try:
        gt_evo, est_evo = sync.associate_trajectories(to_evo(gt), to_evo(est), max_diff=max_diff)
    except sync.SyncException as exc:
        raise SlamPriorError(
            f"trajectory evaluation: cannot associate timestamps within {max_diff} s ({exc}); "
            "check that both files use the same clock"
        ) from None
    return from_evo(gt_evo), from_evo(est_evo)


def align(gt: Trajectory, est: Trajectory, mode: str) -> tuple[Trajectory, Alignment]:
    """Return the estimate aligned onto the ground truth, and the fitted transform."""
    from evo.core.geometry import GeometryException

    if mode not in ALIGN_MODES:
        raise SlamPriorError(f"unknown alignment {mode!r}; choose one of {', '.join(ALIGN_MODES)}")
    check_pose_pairs(len(gt), len(est), "trajectory evaluation", PAIRING_FIX)
    if mode == "none":
        return est, Alignment(mode, np.eye(3), np.zeros(3), 1.0)
    est_evo = to_evo(est)
    try:
        rotation, translation, scale = est_evo.align(
            to_evo(gt), correct_scale=mode == "sim3", correct_only_scale=mode == "scale"
        )
    except GeometryException as exc:
        raise SlamPriorError(
            f"trajectory evaluation: {mode} alignment failed ({exc}); the estimated positions are degenerate "
            "(all equal or on a line), use --align none"
        ) from None
    if mode == "scale":
        rotation, translation = np.eye(3), np.zeros(3)
    aligned = from_evo(est_evo)
    return Trajectory(est.timestamps.copy(), aligned.poses, dict(est.meta)), Alignment(
        mode, np.asarray(rotation), np.asarray(translation), float(scale)
    )


def pose_errors(gt: Trajectory, est: Trajectory) -> PoseErrors:
    """Translation APE RMSE and RPE (consecutive frames) RMSE of an already aligned estimate."""
    from evo.core import metrics

    check_pose_pairs(len(gt), len(est), "trajectory evaluation", PAIRING_FIX)
    pair = (to_evo(gt), to_evo(est))
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data(pair)
    rpe_t = metrics.RPE(metrics.PoseRelation.translation_part, delta=1, delta_unit=metrics.Unit.frames)
    rpe_t.process_data(pair)
    rpe_r = metrics.RPE(metrics.PoseRelation.rotation_angle_deg, delta=1, delta_unit=metrics.Unit.frames)
    rpe_r.process_data(pair)
    rmse = metrics.StatisticsType.rmse
    return PoseErrors(
        ate_rmse=float(ape.get_statistic(rmse)),
        rpe_trans=float(rpe_t.get_statistic(rmse)),
        rpe_rot=float(rpe_r.get_statistic(rmse)),
    )
