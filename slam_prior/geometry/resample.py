"""Resampling maps that have invalid pixels."""

from __future__ import annotations

import cv2
import numpy as np


def masked_area_resize(values: np.ndarray, valid: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(mean of the valid values over each target pixel's footprint, valid fraction of the footprint) at
    `size` = (W, H), by OpenCV area resampling (pixel centres aligned). Means are 0 where nothing is valid."""
    valid = valid.astype(np.float64)
    mass = cv2.resize(valid, size, interpolation=cv2.INTER_AREA)
    total = cv2.resize(np.where(valid > 0, values, 0.0).astype(np.float64), size, interpolation=cv2.INTER_AREA)
    return np.where(mass > 0, total / np.maximum(mass, 1e-12), 0.0), mass


def mean_inverse_depth(depth: np.ndarray, valid: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(mean inverse depth of the valid pixels over each target pixel's footprint, valid fraction) at
    `size` = (W, H): a depth map resampled as the BA sees depth, in inverse depth. `valid` must exclude
    depths ≤ 0."""
    inverse = np.where(valid, 1.0 / np.where(valid, depth, 1.0), 0.0)
    return masked_area_resize(inverse, valid, size)
