"""The world's vertical in a camera frame from the image's near-vertical line segments (their vanishing point).

Facade edges, window frames, poles and door jambs are vertical in the world; their images meet at the vertical
vanishing point. A segment with end rays r₁, r₂ spans the plane with normal n = r₁ × r₂ through the camera
centre, and a 3D direction v it images satisfies n·v = 0. A RANSAC over pairs of segments (v = n_a × n_b) finds
the direction most segments agree on within `inlier_deg`, and v is refined as the least-squares null vector of
the inliers' normals, weighted by their length (a long segment's normal is the better determined). It must lie
within `max_tilt` of the camera's up axis: the camera of a car or a hand-held camera held upright.

Why written here: OpenCV detects the segments (LSD); no maintained library estimates a vanishing point from them.
Frames: OpenCV camera (x right, y down, z forward), so the up axis of a level camera is (0, −1, 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from slam_prior.camera import Pinhole

CAMERA_UP = np.array([0.0, -1.0, 0.0])


@dataclass
class VerticalOptions:
    """Which segments count and when a vertical direction is accepted."""

    min_length: float = 0.12  # share of the image height a segment must span
    max_image_angle: float = 25.0  # degrees a segment may lean off the image's columns
    inlier_deg: float = 0.6  # degrees between a segment's plane and the direction for an inlier
    min_inliers: int = 8
    min_inlier_share: float = 0.5  # of the near-vertical segments
    min_spread: float = 0.25  # the inliers' columns span this share of the width (pitch needs both sides)
    max_tilt: float = 20.0  # degrees between the direction and the camera's up axis
    iterations: int = 300  # RANSAC pairs (seeded: the same image gives the same direction)


@dataclass
class VerticalEstimate:
    """The world's up direction (3,) unit in the camera frame and the segments that support it."""

    up: np.ndarray
    inliers: int
    segments: int


def line_segments(gray: np.ndarray) -> np.ndarray:
    """(S, 4) segments [x1, y1, x2, y2] in pixels of a grey image (uint8), by OpenCV's LSD."""
    lines = cv2.createLineSegmentDetector().detect(gray)[0]
    return np.zeros((0, 4)) if lines is None else lines.reshape(-1, 4).astype(np.float64)


def vertical_direction(gray: np.ndarray, camera: Pinhole, options: VerticalOptions | None = None,
                       seed: int = 0) -> VerticalEstimate | None:
    """The vertical vanishing direction of a grey image (H, W) uint8 taken by `camera`, or None where too few
    segments agree or they spread too little."""
    opt = options or VerticalOptions()
    seg = line_segments(gray)
    dx, dy = seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]
    length = np.hypot(dx, dy)
    lean = np.degrees(np.arctan2(np.abs(dx), np.abs(dy)))
    keep = (length >= opt.min_length * camera.height) & (lean <= opt.max_image_angle)
    seg, length = seg[keep], length[keep]
    if len(seg) < opt.min_inliers:
        return None
    ends = np.concatenate([seg[:, :2], seg[:, 2:]], axis=0)
    rays = np.stack([(ends[:, 0] - camera.cx) / camera.fx, (ends[:, 1] - camera.cy) / camera.fy,
                     np.ones(len(ends))], axis=1)
    normals = np.cross(rays[: len(seg)], rays[len(seg):])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    up = _ransac(normals, length, opt, np.random.default_rng(seed))
    if up is None:
        return None
    inliers = np.abs(normals @ up) < math.sin(math.radians(opt.inlier_deg))
    columns = (seg[inliers, 0] + seg[inliers, 2]) / 2
    spread = (columns.max() - columns.min()) / camera.width if inliers.any() else 0.0
    if inliers.sum() < max(opt.min_inliers, opt.min_inlier_share * len(seg)) or spread < opt.min_spread:
        return None
    return VerticalEstimate(up, int(inliers.sum()), len(seg))


def _ransac(normals: np.ndarray, length: np.ndarray, opt: VerticalOptions, rng) -> np.ndarray | None:
    """The direction, near the camera's up axis, on the most segments' planes, refined on its inliers."""
    pairs = rng.integers(0, len(normals), size=(opt.iterations, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    v = np.cross(normals[pairs[:, 0]], normals[pairs[:, 1]])
    norm = np.linalg.norm(v, axis=1)
    v, norm = v[norm > 1e-9], norm[norm > 1e-9]
    if not len(v):
        return None
    v = v / norm[:, None]
    v *= np.sign(v @ CAMERA_UP)[:, None]
    v = v[v @ CAMERA_UP >= math.cos(math.radians(opt.max_tilt))]
    if not len(v):
        return None
    bound = math.sin(math.radians(opt.inlier_deg))
    support = ((np.abs(v @ normals.T) < bound) * length).sum(1)
    best = v[int(np.argmax(support))]
    for _ in range(2):
        inliers = np.abs(normals @ best) < bound
        if inliers.sum() < 2:
            return None
        weighted = normals[inliers] * length[inliers, None]
        best = np.linalg.svd(weighted.T @ weighted)[2][-1]  # the least-squares null vector of the normals
        best *= np.sign(best @ CAMERA_UP)
    return best if best @ CAMERA_UP >= math.cos(math.radians(opt.max_tilt)) else None
