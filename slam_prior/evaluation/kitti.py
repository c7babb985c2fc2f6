"""KITTI odometry metric (t_rel, r_rel) as the official devkit's evaluate_odometry.cpp computes it.

Written by hand because no maintained library reproduces the devkit exactly (evo's RPE uses a
different pairing and averaging). Recipe of the devkit, followed step by step:

- distances along the *ground-truth* path, accumulated in single precision (the devkit stores them
  as `float`, which decides where a segment ends);
- segments of 100, 200, ..., 800 m starting at every 10th frame; a segment ends at the first frame
  whose distance exceeds the start distance plus the length;
- error transform E = inv(inv(P_f)·P_l) · (inv(G_f)·G_l) (P estimate, G ground truth, camera-to-world);
- translation error |t(E)| / length, rotation error acos(clamp((trace(R(E)) − 1) / 2)) / length;
- speed length / (0.1 s · number of frames in the segment) (KITTI is recorded at 10 Hz);
- plain mean over all segments, pooled over all sequences when several are given.

Reported as t_rel in % and r_rel in deg / 100 m.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from slam_prior.errors import SlamPriorError
from slam_prior.evaluation.pose_pairs import check_pose_pairs
from slam_prior.types import Trajectory

logger = logging.getLogger(__name__)

SEGMENT_LENGTHS = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)  # metres
STEP_FRAMES = 10  # a segment starts at every 10th frame ("every second" at 10 Hz)
FRAME_PERIOD = 0.1  # seconds per frame assumed by the devkit for the speed
SPEEDS = tuple(float(s) for s in range(2, 25, 2))  # m/s, bins of half-width 2 (they overlap)
SPEED_HALF_WIDTH = 2.0
MIN_SEGMENTS_PER_BIN = 3  # the devkit drops a length / speed bin with fewer segments

RAD_PER_M_TO_DEG_PER_100M = 100.0 * 180.0 / np.pi


@dataclass(frozen=True)
class SegmentErrors:
    """One entry per evaluated segment (arrays of equal length)."""

    first_frame: np.ndarray  # int, index of the segment's first frame
    length: np.ndarray  # metres (one of SEGMENT_LENGTHS)
    t_err: np.ndarray  # translation error / length, metres per metre
    r_err: np.ndarray  # rotation error / length, radians per metre
    speed: np.ndarray  # m/s

    def __len__(self) -> int:
        return len(self.first_frame)

    @staticmethod
    def concatenate(parts: list[SegmentErrors]) -> SegmentErrors:
        return SegmentErrors(*(np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS))


_FIELDS = ("first_frame", "length", "t_err", "r_err", "speed")


@dataclass(frozen=True)
class BinError:
    """Mean error of the segments in one length or speed bin."""

    value: float  # bin centre: metres (length) or m/s (speed)
    t_rel: float  # %
    r_rel: float  # deg / 100 m
    n_segments: int


@dataclass(frozen=True)
class KittiResult:
    """The devkit's summary: plain means over all segments, with per-length and per-speed bins."""

    t_rel: float  # %
    r_rel: float  # deg / 100 m
    n_segments: int
    per_length: list[BinError]
    per_speed: list[BinError]
    segments: SegmentErrors

    @property
    def t_err(self) -> float:
        """Mean translation error in metres per metre, as the devkit prints it."""
        return self.t_rel / 100.0

    @property
    def r_err(self) -> float:
        """Mean rotation error in radians per metre, as the devkit prints it."""
        return self.r_rel / RAD_PER_M_TO_DEG_PER_100M


def _poses(trajectory: Trajectory | np.ndarray, what: str) -> np.ndarray:
    poses = trajectory.poses if isinstance(trajectory, Trajectory) else np.asarray(trajectory, np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise SlamPriorError(f"KITTI metric: {what} poses must be N×4×4, got shape {poses.shape}")
    return poses


def trajectory_distances(positions: np.ndarray) -> np.ndarray:
    """Distance travelled (metres) up to each frame, in float32 step by step as the devkit computes it."""
    d = np.diff(np.asarray(positions, np.float64), axis=0).astype(np.float32)
    steps = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
    return np.concatenate([np.zeros(1, np.float32), np.cumsum(steps, dtype=np.float32)])


def segment_errors(gt: Trajectory | np.ndarray, est: Trajectory | np.ndarray) -> SegmentErrors:
    """Errors of all devkit segments of one sequence. Both trajectories: one pose per frame, T_wc."""
    gt_poses = _poses(gt, "ground-truth")
    est_poses = _poses(est, "estimated")
    check_pose_pairs(len(gt_poses), len(est_poses), "KITTI metric",
                     "the metric needs one estimated pose per ground-truth frame (write a pose for every frame)")
    dist = trajectory_distances(gt_poses[:, :3, 3])
    firsts, lasts, lengths = [], [], []
    for first in range(0, len(gt_poses), STEP_FRAMES):
        for length in SEGMENT_LENGTHS:
            # first frame i with dist[i] > dist[first] + length (the comparison in float32, as the devkit)
            last = int(np.searchsorted(dist, dist[first] + np.float32(length), side="right"))
            if last < len(dist):
                firsts.append(first)
                lasts.append(last)
                lengths.append(length)
    firsts, lasts, lengths = np.array(firsts, int), np.array(lasts, int), np.array(lengths)
    if len(firsts) == 0:
        logger.warning(
            "KITTI metric: the ground-truth path (%.1f m) is shorter than 100 m: no segments", float(dist[-1])
        )
        empty = np.zeros(0)
        return SegmentErrors(np.zeros(0, int), empty, empty, empty, empty)
    delta_gt = np.linalg.inv(gt_poses[firsts]) @ gt_poses[lasts]
    delta_est = np.linalg.inv(est_poses[firsts]) @ est_poses[lasts]
    error = np.linalg.inv(delta_est) @ delta_gt
    t_err = np.linalg.norm(error[:, :3, 3], axis=1)
    cos_angle = 0.5 * (np.trace(error[:, :3, :3], axis1=1, axis2=2) - 1.0)
    r_err = np.arccos(np.clip(cos_angle, -1.0, 1.0))
    speed = lengths / (FRAME_PERIOD * (lasts - firsts + 1))
    return SegmentErrors(firsts, lengths, t_err / lengths, r_err / lengths, speed)


def _bins(segments: SegmentErrors, centres: tuple[float, ...], values: np.ndarray, half_width: float):
    bins = []
    for centre in centres:
        inside = np.abs(values - centre) < half_width
        n = int(inside.sum())
        if n >= MIN_SEGMENTS_PER_BIN:
            bins.append(
                BinError(
                    centre,
                    100.0 * float(segments.t_err[inside].mean()),
                    RAD_PER_M_TO_DEG_PER_100M * float(segments.r_err[inside].mean()),
                    n,
                )
            )
    return bins


def summarize(segments: SegmentErrors) -> KittiResult:
    """Plain means over the given segments (NaN when there are none)."""
    n = len(segments)
    t_rel = 100.0 * float(segments.t_err.mean()) if n else float("nan")
    r_rel = RAD_PER_M_TO_DEG_PER_100M * float(segments.r_err.mean()) if n else float("nan")
    return KittiResult(
        t_rel=t_rel,
        r_rel=r_rel,
        n_segments=n,
        per_length=_bins(segments, SEGMENT_LENGTHS, segments.length, 1.0),
        per_speed=_bins(segments, SPEEDS, segments.speed, SPEED_HALF_WIDTH),
        segments=segments,
    )


def kitti_metric(gt: Trajectory | np.ndarray, est: Trajectory | np.ndarray) -> KittiResult:
    """t_rel / r_rel of one sequence."""
    return summarize(segment_errors(gt, est))


def kitti_metric_pooled(pairs: list[tuple[Trajectory | np.ndarray, Trajectory | np.ndarray]]) -> KittiResult:
    """t_rel / r_rel over several sequences: the plain mean over all their segments together."""
    if not pairs:
        raise SlamPriorError("KITTI metric: no sequences given")
    return summarize(SegmentErrors.concatenate([segment_errors(gt, est) for gt, est in pairs]))
