"""Direct photometric alignment of a plane between two images: the plane-induced homography that maps
frame a's road pixels onto frame b, refined on the grey levels themselves.

Why by hand: DIS patches only translate, so on the close road under forward motion (a flow stretched by
tens of per cent across a patch) they fall short of the true flow, and a plane triangulated from them sits
too far below the camera (with the true relative pose: 2–15 % on the synthetic drives). Aligning the
images through the plane's own homography has no such bias. OpenCV's `findTransformECC` refines a general
homography (8 parameters, no relative pose); here the pose is known and only the plane's 3 parameters and
an affine brightness change are free, which is what makes a textureless road well determined.

Model: a pixel of frame a with ray x = K⁻¹(u, v, 1) on the plane m·X = 1 (m = n / h, camera frame a) has
inverse depth ρ = m·x, and X_b = R·x + t·ρ (up to its depth); its grey level in b is g·I_a + o. Gauss–Newton
with the efficient second-order gradient (Benhimane and Malis) and Tukey weights over a coarse-to-fine
pyramid: with a Huber loss, the road pixels that parked cars hide in frame b moved the plane by 5 %. Frames
as in slam/ground.py (OpenCV camera, pixels of the images given).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from slam_prior.camera import Pinhole


@dataclass
class PlaneAlignmentOptions:
    levels: int = 2  # pyramid levels (each halves the image)
    iterations: int = 4  # Gauss–Newton steps per level at most
    tukey: float = 4.685  # Tukey biweight cut-off in robust standard deviations of the residual (MAD)
    min_pixels: int = 200  # pixels a level needs inside both images to take a step
    step_tolerance: float = 1e-3  # relative change of m that ends a level


@dataclass
class PlaneAlignment:
    """The aligned plane and how well it and the starting plane explain the images (finest level)."""

    m: np.ndarray  # (3,) n / h of the aligned plane in frame a
    residual: float  # robust standard deviation (grey levels) of the photometric residual at the finest level
    start_residual: float  # the same for the starting plane
    pixels: int  # pixels used at the finest level


def _sample(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples of a float32 image at (N, 2) pixel coordinates."""
    maps = uv.astype(np.float32).reshape(-1, 1, 2)
    return cv2.remap(image, maps, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1)


def _gradients(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (cv2.Sobel(image, cv2.CV_32F, 1, 0, ksize=3) / 8.0, cv2.Sobel(image, cv2.CV_32F, 0, 1, ksize=3) / 8.0)


def _robust_sigma(r: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(r - np.median(r)))) + 1e-6


class _Level:
    """One pyramid level: frame a's sampled pixels (coordinates, rays, grey levels, gradients) and frame b with
    its gradients."""

    def __init__(self, image_a: np.ndarray, image_b: np.ndarray, camera: Pinhole, pixels: np.ndarray, scale: float):
        self.camera = camera.resize(image_a.shape[1], image_a.shape[0]) if scale != 1 else camera
        h, w = image_a.shape
        at = np.round((pixels + 0.5) * scale - 0.5).astype(np.int64)
        at = at[(at[:, 0] >= 1) & (at[:, 1] >= 1) & (at[:, 0] < w - 1) & (at[:, 1] < h - 1)]
        chosen = np.zeros((h, w), bool)  # one sample per pixel of the level
        chosen[at[:, 1], at[:, 0]] = True
        v, u = np.nonzero(chosen)
        uv = np.stack([u, v], 1)
        c = self.camera
        self.rays = c.unproject(uv, np.ones(len(uv)))  # z = 1
        self.intensity = image_a[uv[:, 1], uv[:, 0]].astype(np.float64)
        gx_a, gy_a = _gradients(image_a)
        self.gradient_a = np.stack([gx_a[uv[:, 1], uv[:, 0]], gy_a[uv[:, 1], uv[:, 0]]], 1).astype(np.float64)
        self.uv = uv.astype(np.float64)
        self.image_b = image_b
        self.gx_b, self.gy_b = _gradients(image_b)

    def residual(self, R: np.ndarray, t: np.ndarray, m: np.ndarray, gain: float, offset: float):
        """Photometric residuals (grey levels) of the pixels that land inside frame b, which ones, their
        points X_b (up to depth) and targets in b."""
        X = self.rays @ R.T + np.outer(self.rays @ m, t)
        z = X[:, 2]
        c = self.camera
        target = np.stack([c.fx * X[:, 0] / np.maximum(z, 1e-9) + c.cx, c.fy * X[:, 1] / np.maximum(z, 1e-9) + c.cy], 1)
        h, w = self.image_b.shape
        ok = (z > 1e-6) & (target[:, 0] >= 0) & (target[:, 1] >= 0) & (target[:, 0] <= w - 1) & \
            (target[:, 1] <= h - 1)
        r = _sample(self.image_b, target[ok]) - (gain * self.intensity[ok] + offset)
        return r, ok, X[ok], target[ok]

    def linearise(self, R: np.ndarray, t: np.ndarray, m: np.ndarray, gain: float, offset: float):
        """Residuals (N,) of the pixels inside frame b and their Jacobian (N, 5) in (m, gain, offset)."""
        r, ok, X, target = self.residual(R, t, m, gain, offset)
        gx, gy = _sample(self.gx_b, target), _sample(self.gy_b, target)
        z, c = X[:, 2], self.camera
        # efficient second-order minimisation: the mean of b's gradient at the target and a's carried there
        # through the homography's local Jacobian (dw/du), which converges in about half the steps
        H = c.K @ (R + np.outer(t, m)) @ np.linalg.inv(c.K)  # the plane's homography a -> b in pixels
        depth = np.concatenate([self.uv[ok], np.ones((len(z), 1))], 1) @ H[2]
        A = (H[None, :2, :2] - target[:, :, None] * H[None, 2:3, :2]) / depth[:, None, None]  # dw/du (N, 2, 2)
        det = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0]
        ga = self.gradient_a[ok]
        # a's gradient in b's pixels: (dw/du)^-T · ∇I_a
        gx = 0.5 * (gx + gain * (A[:, 1, 1] * ga[:, 0] - A[:, 1, 0] * ga[:, 1]) / det)
        gy = 0.5 * (gy + gain * (A[:, 0, 0] * ga[:, 1] - A[:, 0, 1] * ga[:, 0]) / det)
        # d(target)/d(rho) for X_b = R x + t rho, and d(rho)/dm = x
        du = c.fx * (t[0] - X[:, 0] / z * t[2]) / z
        dv = c.fy * (t[1] - X[:, 1] / z * t[2]) / z
        J = np.concatenate([(gx * du + gy * dv)[:, None] * self.rays[ok], -self.intensity[ok][:, None],
                            -np.ones((len(z), 1))], 1)
        return r, J


def align_plane(gray_a: np.ndarray, gray_b: np.ndarray, camera: Pinhole, R: np.ndarray, t: np.ndarray,
                m: np.ndarray, pixels: np.ndarray, options: PlaneAlignmentOptions | None = None) -> PlaneAlignment:
    """The plane m (3,) = n / h in frame a that best maps frame a's pixels `pixels` (N, 2 integer u, v at the
    resolution of `camera` and of both grey images) onto frame b, for X_b = R·X_a + t (t in the units of
    1 / |m|), starting from `m`."""
    o = options or PlaneAlignmentOptions()
    m = np.asarray(m, np.float64).copy()
    images = [(gray_a.astype(np.float32), gray_b.astype(np.float32))]
    for _ in range(o.levels - 1):
        images.append(tuple(cv2.pyrDown(img) for img in images[-1]))
    finest = _Level(*images[0], camera, pixels, 1.0)
    r, ok, _, _ = finest.residual(R, t, m, 1.0, 0.0)
    start_residual = _robust_sigma(r) if ok.sum() >= o.min_pixels else np.inf
    gain, offset = 1.0, 0.0
    for level in reversed(range(o.levels)):
        data = finest if level == 0 else _Level(*images[level], camera, pixels, 0.5 ** level)
        for _ in range(o.iterations):
            r, J = data.linearise(R, t, m, gain, offset)
            if len(r) < o.min_pixels:
                break
            c = o.tukey * _robust_sigma(r)
            w = np.clip(1 - (r / c) ** 2, 0, None) ** 2  # Tukey's biweight: occluded road pixels count nothing
            A = J.T @ (J * w[:, None])
            step = np.linalg.solve(A + 1e-9 * np.trace(A) * np.eye(5), -J.T @ (w * r))
            m = m + step[:3]
            gain, offset = gain + step[3], offset + step[4]
            if np.linalg.norm(step[:3]) < o.step_tolerance * np.linalg.norm(m):
                break
    r, ok, _, _ = finest.residual(R, t, m, gain, offset)
    residual = _robust_sigma(r) if ok.sum() >= o.min_pixels else np.inf
    return PlaneAlignment(m, residual, start_residual, int(ok.sum()))
