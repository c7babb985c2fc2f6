"""Multi-view refinement of a keyframe's depth for the map: a photometric sweep along each pixel's ray.

Where the prior is too noisy to be fused once corrected to the BA depth (its error varies faster than the
1/8-resolution BA depth can follow), the corrected prior is still a good start: each pixel's depth is
searched in a band of ±`half_range` (relative) around it. Every hypothesis d·e^δ is projected into the
neighbouring keyframes at their BA poses and scored by zero-mean normalised cross-correlation (ZNCC) of a
(2·window + 1)² patch of grey values, by the neighbours that see the pixel with parallax (the band moves its
projection by `min_band_px` or more) and texture; the score is averaged over them, the
best δ refined by a parabola through its neighbours in δ. Pixels whose best mean cost (1 − ZNCC) stays
above `max_cost`, whose best δ lies on the band's edge, or that no neighbour sees are left out: what is
kept was confirmed by another view. A plane sweep restricted to a band around a prior, with OpenCV for the
warps and box filters: no library offers it for one pinhole keyframe and a few posed neighbours.

Units: depth metres (z-depth) at the working resolution of `camera`; poses camera-to-world T_wc.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from slam_prior.camera import Pinhole


@dataclass(frozen=True)
class SweepSettings:
    """The search band, its sampling, the neighbours, the patch and the acceptance threshold."""

    half_range: float = 0.15  # the band searched: depth × e^δ for |δ| ≤ this
    steps: int = 41  # hypotheses across the band (0.75 % apart)
    neighbours: int = 2  # keyframes on each side of the refined one (of the same tracking segment)
    window: int = 3  # ZNCC patch half-width, working pixels
    max_cost: float = 0.5  # a pixel is kept when its best mean 1 − ZNCC is below this
    min_band_px: float = 1.0  # a neighbour scores a pixel only if the band moves its projection this far
    min_texture: float = 1.0  # grey-value variance (0–255 scale) below which a patch is flat: not scored
    min_depth: float = 0.05  # metres: projections nearer to a neighbour camera are not scored


def grey(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """float32 grey values (0–255) of an RGB image resized (area) to `size` (W, H)."""
    if rgb.shape[1::-1] != tuple(size):
        rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)


def zncc_cost(reference: np.ndarray, warped: np.ndarray, valid: np.ndarray, window: int,
              min_texture: float = 1.0) -> np.ndarray:
    """1 − ZNCC of the patches around each pixel over the valid pixels of the warped image (H×W in [0, 2]);
    NaN where fewer than 80 % of a patch is valid or either patch is flat (variance ≤ `min_texture`)."""
    size = (2 * window + 1, 2 * window + 1)
    weight = valid.astype(np.float32)

    def mean(x: np.ndarray) -> np.ndarray:
        return cv2.boxFilter(x * weight, -1, size, normalize=False, borderType=cv2.BORDER_CONSTANT) / count

    count = np.maximum(cv2.boxFilter(weight, -1, size, normalize=False, borderType=cv2.BORDER_CONSTANT), 1.0)
    mean_a, mean_b = mean(reference), mean(warped)
    var_a = mean(reference * reference) - mean_a * mean_a
    var_b = mean(warped * warped) - mean_b * mean_b
    covariance = mean(reference * warped) - mean_a * mean_b
    ok = (count >= 0.8 * size[0] * size[1]) & (var_a > min_texture) & (var_b > min_texture)
    product = np.maximum(var_a * var_b, 1e-12)
    return np.where(ok, 1.0 - covariance / np.sqrt(product), np.nan).astype(np.float32)


def project(rotated: np.ndarray, t: np.ndarray, delta: float, camera: Pinhole, min_depth: float):
    """Pixel coordinates (u, v) and depth z in the neighbour of the hypothesis e^δ·R·X + t (H×W each)."""
    x = np.float32(np.exp(delta)) * rotated + t
    z = x[..., 2]
    inverse = 1.0 / np.where(z > min_depth, z, 1.0)
    u = (camera.fx * x[..., 0] * inverse + camera.cx).astype(np.float32)
    v = (camera.fy * x[..., 1] * inverse + camera.cy).astype(np.float32)
    return u, v, z


def sweep_refine(depth: np.ndarray, image: np.ndarray, neighbours: Sequence[tuple[np.ndarray, np.ndarray]],
                 camera: Pinhole, settings: SweepSettings = SweepSettings()) -> np.ndarray:
    """Refined z-depth (H×W, 0 = left out) of one keyframe: `depth` its start (0 = invalid), `image` its grey
    image, `neighbours` (grey image, T_nk: this keyframe's camera to the neighbour's) pairs."""
    height, width = depth.shape
    points = camera.rays().astype(np.float32) * depth[..., None]  # in this keyframe's camera, at δ = 0
    deltas = np.linspace(-settings.half_range, settings.half_range, settings.steps)
    total = np.zeros((settings.steps, height, width), np.float32)
    seen = np.zeros((settings.steps, height, width), np.float32)
    start = depth > 0
    for neighbour, T_nk in neighbours:
        rotated = points @ np.asarray(T_nk[:3, :3], np.float32).T  # R·X; a hypothesis is e^δ·R·X + t
        t = np.asarray(T_nk[:3, 3], np.float32)
        (u0, v0, _), (u1, v1, _) = (project(rotated, t, d, camera, settings.min_depth) for d in deltas[[0, -1]])
        parallax = start & (np.hypot(u1 - u0, v1 - v0) >= settings.min_band_px)  # else every δ looks alike
        for i, delta in enumerate(deltas):
            u, v, z = project(rotated, t, delta, camera, settings.min_depth)
            valid = parallax & (z > settings.min_depth) & (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)
            warped = cv2.remap(neighbour, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            cost = zncc_cost(image, warped, valid, settings.window, settings.min_texture)
            scored = np.isfinite(cost)
            total[i] += np.where(scored, cost, 0.0)
            seen[i] += scored
    mean_cost = np.where(seen > 0, total / np.maximum(seen, 1.0), np.inf)
    best = np.argmin(mean_cost, axis=0)
    inner = np.clip(best, 1, settings.steps - 2)
    c0, c1, c2 = (np.take_along_axis(mean_cost, (inner + o)[None], 0)[0] for o in (-1, 0, 1))
    with np.errstate(invalid="ignore"):  # inf costs where no neighbour scored a hypothesis
        curvature = c0 - 2.0 * c1 + c2
        curved = np.isfinite(curvature) & (curvature > 1e-6)
        offset = np.where(curved, 0.5 * (c0 - c2) / np.maximum(curvature, 1e-6), 0.0)
    step = deltas[1] - deltas[0]
    refined_delta = deltas[inner] + np.clip(offset, -1.0, 1.0) * step
    keep = (start & (best > 0) & (best < settings.steps - 1) & (np.min(seen, axis=0) >= 1)
            & (np.min(mean_cost, axis=0) < settings.max_cost))
    return np.where(keep, depth * np.exp(refined_delta), 0.0).astype(np.float32)


class KeyframeSweep:
    """`sweep_refine` of keyframe k against its neighbours among the run's keyframes (same segment only):
    poses (K, 4, 4) T_wc, segments (K,) ids, `rgb_of(k)` the k-th keyframe's image at any size."""

    def __init__(self, rgb_of: Callable[[int], np.ndarray], poses: np.ndarray, segments: np.ndarray,
                 camera: Pinhole, settings: SweepSettings = SweepSettings()) -> None:
        self.rgb_of, self.poses, self.segments = rgb_of, np.asarray(poses), np.asarray(segments)
        self.camera, self.settings = camera, settings
        self._images: dict[int, np.ndarray] = {}  # the grey images of the last few keyframes asked for

    def _grey(self, k: int) -> np.ndarray:
        if k not in self._images:
            if len(self._images) > 4 * self.settings.neighbours + 2:
                self._images.pop(next(iter(self._images)))  # keyframes come in order: drop the oldest
            self._images[k] = grey(self.rgb_of(k), self.camera.size)
        return self._images[k]

    def neighbours_of(self, k: int) -> list[int]:
        n = self.settings.neighbours
        return [j for j in range(k - n, k + n + 1)
                if j != k and 0 <= j < len(self.poses) and self.segments[j] == self.segments[k]]

    def __call__(self, k: int, depth: np.ndarray) -> np.ndarray:
        pairs = [(self._grey(j), np.linalg.inv(self.poses[j]) @ self.poses[k]) for j in self.neighbours_of(k)]
        if not pairs:
            return np.zeros_like(depth, dtype=np.float32)
        return sweep_refine(depth, self._grey(k), pairs, self.camera, self.settings)
