"""Trajectory filler: a pose for every input frame, keyframes from the BA, the others from their keyframe.

A frame between two keyframes starts from the pose interpolated in SE3 by timestamp and is refined by
motion-only Gauss–Newton against the keyframe it was tracked from (its depth and pose held fixed).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import torch

from slam_prior.geometry import lie
from slam_prior.slam.ba import BAOptions
from slam_prior.slam.correspondence import CorrespondenceSource
from slam_prior.slam.keyframes import KeyframeBuffer
from slam_prior.slam.motion_filter import match_keyframe, matched_pixels
from slam_prior.slam.pose_only import refine_pose

logger = logging.getLogger(__name__)

MIN_MATCHED = 0.1  # fraction of matched pixels needed to trust the motion-only refinement


@dataclass
class FrameRecord:
    """What the system keeps of every input frame."""

    index: int
    timestamp: float
    features: object
    anchor: int  # buffer index of the keyframe it was tracked against (itself for keyframes)
    is_keyframe: bool
    matched: bool = True  # False: no keyframe matched it (skipped): its pose is interpolated, not refined


def interpolate(T0: torch.Tensor, T1: torch.Tensor, s: float, se3=lie) -> torch.Tensor:
    """Pose a fraction s of the way from T0 to T1 (world-to-camera), along the SE3 geodesic; `se3` is the
    Lie group library (slam/se3_library.py)."""
    rel = se3.compose(T1, se3.inverse(T0))
    return se3.compose(se3.exp(s * se3.log(rel)), T0)


def fill(
    records: list[FrameRecord],
    buffer: KeyframeBuffer,
    source: CorrespondenceSource,
    intrinsics: torch.Tensor,
    refine: bool = True,
    se3=lie,
    robust: BAOptions | None = None,
) -> torch.Tensor:
    """(F, 7) world-to-camera poses, one per record; `se3` is the Lie group library (slam/se3_library.py),
    `robust` the Huber and gate settings of the refinement (the BA's)."""
    out = torch.zeros(len(records), 7, dtype=torch.float64)
    next_key: list[int | None] = [None] * len(records)
    upcoming = None
    for n in range(len(records) - 1, -1, -1):
        if records[n].is_keyframe:
            upcoming = records[n].anchor
        next_key[n] = upcoming
    for n, rec in enumerate(records):
        k = rec.anchor
        if rec.is_keyframe:
            out[n] = buffer.poses[k]
            continue
        pose = buffer.poses[k]
        later = next_key[n]
        if later is not None and later != k and buffer.segment[later] == buffer.segment[k]:
            t0, t1 = buffer.timestamp[k], buffer.timestamp[later]
            s = (rec.timestamp - t0) / (t1 - t0) if t1 > t0 else 0.0
            pose = interpolate(buffer.poses[k], buffer.poses[later], min(max(s, 0.0), 1.0), se3)
        if refine and rec.matched:
            pose = _refined(buffer, k, rec, pose, source, intrinsics, robust)
        out[n] = pose
    return out


def _refined(buffer, k, rec, pose, source, intrinsics, robust) -> torch.Tensor:
    target, weight = match_keyframe(buffer, k, pose, rec.features, source, intrinsics)
    if float(matched_pixels(weight).mean()) < MIN_MATCHED:
        return pose
    refined = refine_pose(buffer.poses[k], buffer.disps[k], intrinsics, pose,
                          torch.from_numpy(target).double(), torch.from_numpy(weight).double(), robust=robust)
    if not torch.isfinite(refined).all():
        logger.warning("frame %d: motion-only refinement failed; using the interpolated pose", rec.index)
        return pose
    return refined
