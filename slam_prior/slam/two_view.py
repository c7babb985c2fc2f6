"""Two-view start of a monocular segment: the relative pose of the first keyframe pair from the essential
matrix of the dense matches, accepted only with enough parallax, and the first keyframe's inverse depth
from triangulation.

Without a depth prior the first BA would start from flat depth; under forward motion (a drive) it then
settles in a wrong minimum (the camera sliding down instead of forward), and with too little parallax
(standing still, rotating in place) depth is not observable at all. DROID-SLAM waits for a warm-up of
keyframes; here the pair is checked directly: the translation alone must move the matched pixels, once
the rotation is removed, by `min_parallax` BA pixels (median), and the essential matrix must explain most
matches (moving objects do not). OpenCV's five-point solver (least median of squares) and its cheirality
test do the geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from slam_prior.camera import Pinhole, pixel_coordinates
from slam_prior.slam.motion_filter import matched_pixels


@dataclass
class TwoViewOptions:
    min_parallax: float = 0.5  # BA px: median displacement of the inliers that the rotation does not explain
    min_inliers: float = 0.6  # fraction of the matched pixels the essential matrix must explain
    inlier_px: float = 0.3  # BA px: Sampson distance within which the essential matrix explains a match
    min_matches: int = 50  # matched pixels needed to try at all


@dataclass
class TwoViewFit:
    """The measured pair. `pose` (4×4, keyframe → new frame, T_10: x1 = R x0 + t) and `inverse_depth` are
    None when no essential matrix was found; translation and inverse depth share the scale that gives the
    triangulated points the requested median depth."""

    parallax: float  # BA px, median over the inliers (0 when nothing was fitted)
    inlier_fraction: float  # of the matched pixels
    pose: np.ndarray | None = None
    inverse_depth: np.ndarray | None = None  # (h, w) of the keyframe; untriangulated pixels get the median

    def accepted(self, options: TwoViewOptions, parallax_share: float = 1.0) -> bool:
        """Whether the pair has the inliers and `parallax_share` × the parallax `options` ask for."""
        return (self.pose is not None and self.parallax >= parallax_share * options.min_parallax
                and self.inlier_fraction >= options.min_inliers)


def fit_two_view(target: np.ndarray, weight: np.ndarray, camera: Pinhole, median_depth: float,
                 options: TwoViewOptions) -> TwoViewFit:
    """Relative pose and keyframe inverse depth from the keyframe's matches `target` (h, w, 2, BA pixels in
    the new frame) with weights (h, w, 2); `camera` is the BA-resolution camera; `median_depth` the median
    depth the triangulated points are scaled to (the segment's unit of length)."""
    h, w = target.shape[:2]
    good = matched_pixels(weight) & np.isfinite(target).all(axis=-1)
    if int(good.sum()) < options.min_matches:
        return TwoViewFit(0.0, 0.0)
    p0 = pixel_coordinates(h, w)[good]
    p1 = target[good].astype(np.float64)
    K = camera.K
    # least median of squares: RANSAC at a threshold loose enough for the matches' noise lets a sideways
    # motion explain a forward one as well on a wide, short BA image (a drive); the median decides it
    try:
        E, _ = cv2.findEssentialMat(p0, p1, K, method=cv2.LMEDS, prob=0.999)
    except cv2.error:  # the five-point polynomial degenerates on noise-free samples of a rotation
        E = None
    if E is None or E.shape[0] < 3:
        return TwoViewFit(0.0, 0.0)
    E = E[:3]
    explained = sampson_distance(E, K, p0, p1) < options.inlier_px
    if int(explained.sum()) < options.min_matches:
        return TwoViewFit(0.0, float(explained.mean()))
    index = np.flatnonzero(good)[explained]
    p0, p1 = p0[explained], p1[explained]
    _, R, t, front, points = cv2.recoverPose(E, p0, p1, K, distanceThresh=1e3)
    z = points[2] / np.where(points[3] != 0, points[3], np.nan)
    inlier = (front.ravel() > 0) & np.isfinite(z) & (z > 0)
    fraction = float(inlier.sum() / good.sum())
    if int(inlier.sum()) < options.min_matches:
        return TwoViewFit(0.0, fraction)
    rays = np.linalg.solve(K, np.concatenate([p0[inlier], np.ones((int(inlier.sum()), 1))], axis=1).T)
    rotated = K @ (R @ rays)
    parallax = float(np.median(np.linalg.norm(p1[inlier] - (rotated[:2] / rotated[2]).T, axis=1)))
    scale = median_depth / float(np.median(z[inlier]))
    inverse = np.full(h * w, 1.0 / median_depth)
    inverse[index[inlier]] = 1.0 / (scale * z[inlier])
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = R, scale * t.ravel()
    return TwoViewFit(parallax, fraction, pose, inverse.reshape(h, w))


def sampson_distance(E: np.ndarray, K: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """(N,) first-order distance in pixels of the matches p0 → p1 (N, 2) from the epipolar geometry of the
    essential matrix E (x1ᵀ E x0 = 0 in normalised coordinates) of a camera K."""
    K_inv = np.linalg.inv(K)
    F = K_inv.T @ E @ K_inv
    x0 = np.concatenate([p0, np.ones((len(p0), 1))], axis=1)
    x1 = np.concatenate([p1, np.ones((len(p1), 1))], axis=1)
    Fx0, Ftx1 = x0 @ F.T, x1 @ F
    algebraic = np.sum(x1 * Fx0, axis=1)
    return np.abs(algebraic) / np.sqrt(Fx0[:, 0] ** 2 + Fx0[:, 1] ** 2 + Ftx1[:, 0] ** 2 + Ftx1[:, 1] ** 2)
