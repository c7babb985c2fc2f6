"""Motion filter: decides whether a new frame moved enough from the last keyframe to become one."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from slam_prior.camera import pixel_coordinates
from slam_prior.geometry import lie
from slam_prior.geometry.projective import induced_flow, reproject
from slam_prior.geometry.rotation import rotation_angle_deg
from slam_prior.slam.ba import BAOptions
from slam_prior.slam.correspondence import CorrespondenceSource
from slam_prior.slam.keyframes import KeyframeBuffer
from slam_prior.slam.pose_only import refine_pose

MATCHED_WEIGHT = 0.05  # a pixel with a smaller weight on either axis counts as unmatched
EXPLAINED_PX = 0.5  # BA px: a matched pixel this close to where the motion-only fit puts it is explained


def matched_pixels(weight: np.ndarray) -> np.ndarray:
    """(h, w) bool: pixels whose correspondence weight (h, w, 2) is usable on both axes."""
    return weight.min(axis=-1) > MATCHED_WEIGHT


@dataclass
class Motion:
    """A new frame against the last keyframe, at the BA resolution."""

    mean_flow: float  # px: the larger of the mean matched flow and the mean flow the fitted pose induces
    matched: float  # fraction of pixels matched with weight > MATCHED_WEIGHT
    pose: torch.Tensor  # (7,) world-to-camera estimate of the new frame (motion-only fit)
    target: np.ndarray  # (h, w, 2) the keyframe's pixels matched in the new frame (BA px)
    weight: np.ndarray  # (h, w, 2) their weights
    explained: float = 0.0  # share of the matched pixels within EXPLAINED_PX of where `pose` puts them
    turn: float = 0.0  # degrees `pose` is rotated from the guess the match was seeded by


def match_keyframe(
    buffer: KeyframeBuffer, k: int, pose_guess: torch.Tensor, features, source: CorrespondenceSource,
    intrinsics: torch.Tensor, seed: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Match keyframe k into a frame guessed at `pose_guess` (world-to-camera), seeded by that guess, or by
    `seed` (h, w, 2 BA px in the new frame, NaN where unknown) when given."""
    if seed is None:
        poses = torch.stack([buffer.poses[k], pose_guess])
        disps = buffer.disps[k:k + 1].expand(2, -1, -1)
        rep = reproject(poses, disps, intrinsics, torch.tensor([0]), torch.tensor([1]))
        nan = torch.full_like(rep.coords[0], float("nan"))
        seed = torch.where(rep.valid[0, ..., None], rep.coords[0], nan).numpy()
    return source.match(buffer.features[k], features, seed)


def chained_seed(motion: Motion) -> np.ndarray:
    """A seed for matching the same keyframe into the next frame: this frame's matches, and the median
    matched flow where nothing matched (small frame-to-frame steps then stay small for the matcher, however
    far the frames drift from the keyframe)."""
    good = matched_pixels(motion.weight)
    if not good.any():
        return np.full(motion.target.shape, np.nan, np.float32)
    grid = pixel_coordinates(*motion.target.shape[:2], np.float32)
    flow = np.median((motion.target - grid)[good], axis=0)
    return np.where(good[..., None], motion.target, grid + flow).astype(np.float32)


class MotionFilter:
    """DROID-SLAM's filter: mean flow against the last keyframe, from the matches and from a motion-only
    fit to them."""

    def __init__(self, source: CorrespondenceSource, intrinsics: torch.Tensor, robust: BAOptions | None = None):
        self.source = source
        self.intrinsics = intrinsics
        self.robust = robust  # Huber and gate of the motion-only fit (the BA's)

    def measure(self, buffer: KeyframeBuffer, k: int, features, pose_guess: torch.Tensor,
                seed: np.ndarray | None = None) -> Motion:
        """Match keyframe k against a new frame whose pose is guessed as `pose_guess` (world-to-camera);
        `seed` as in `match_keyframe`."""
        target, weight = match_keyframe(buffer, k, pose_guess, features, self.source, self.intrinsics, seed)
        matched = float(matched_pixels(weight).mean())
        pose = refine_pose(buffer.poses[k], buffer.disps[k], self.intrinsics, pose_guess,
                           torch.from_numpy(target).double(), torch.from_numpy(weight).double(), robust=self.robust)
        if not torch.isfinite(pose).all():
            pose = pose_guess
        flow, valid = induced_flow(torch.stack([buffer.poses[k], pose]), buffer.disps[k:k + 1].expand(2, -1, -1),
                                   self.intrinsics, torch.tensor([0]), torch.tensor([1]))
        mag = flow[0].norm(dim=-1)[valid[0]]
        induced = float(mag.mean()) if len(mag) else 0.0
        good = matched_pixels(weight)
        grid = pixel_coordinates(buffer.height, buffer.width)
        raw = float(np.linalg.norm(target - grid, axis=-1)[good].mean()) if good.any() else 0.0
        miss = np.linalg.norm(target - grid - flow[0].numpy(), axis=-1)
        fits = good & valid[0].numpy() & (miss < EXPLAINED_PX)
        explained = float(fits.sum() / good.sum()) if good.any() else 0.0
        # the induced flow counts the pixels that failed to match; the matched flow does not depend on the
        # keyframe's depth, which is only a guess before the first BA of a monocular run
        rotations = lie.matrix(torch.stack([pose, pose_guess]))[:, :3, :3]
        turn = float(rotation_angle_deg((rotations[0] @ rotations[1].T).numpy()))
        return Motion(max(induced, raw), matched, pose, target, weight, explained, turn)
