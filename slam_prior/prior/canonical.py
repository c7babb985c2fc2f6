"""Canonical camera space transform (CSTM) with canonical focal f_c (1000 px for the official models).

A network trained in canonical space predicts the depth a camera of focal f_c would see. For an image
whose focal is f (pixels, after any resizing): metric depth = canonical depth × f / f_c.
- CSTM_label: training labels are scaled by f_c / f; the image keeps its size.
- CSTM_image: the image is resized by f_c / f so that its focal becomes f_c; labels stay metric.
Both are linear in 1/f, so inference only needs the focal of the image the network actually saw.
- none: no transform (metric labels, keep-ratio resize); only for the ablation that shows why CSTM is needed.
"""

from __future__ import annotations

import numpy as np

from slam_prior.errors import SlamPriorError

CSTM_MODES = ("label", "image", "none")


def label_to_canonical(depth: np.ndarray, focal: float, canonical_focal: float, mode: str = "label") -> np.ndarray:
    """Metric depth (metres) → the network's label for an image of focal `focal` px (unchanged for 'none')."""
    return depth if mode == "none" else depth * (canonical_focal / focal)


def canonical_to_metric_scale(focal: float, canonical_focal: float, mode: str = "label") -> float:
    """Factor turning the network's depth into metres for an image of focal `focal` px (1 for 'none')."""
    return 1.0 if mode == "none" else focal / canonical_focal


def image_scale(mode: str, focal: float, fit_scale: float, canonical_focal: float) -> float:
    """Image resize factor before the network.

    label and none: `fit_scale` (keep-ratio fit into the model input). image: f_c / f, reduced to `fit_scale` when
    the canonical image would not fit into the model input.
    """
    if mode in ("label", "none"):
        return fit_scale
    if mode == "image":
        return min(canonical_focal / focal, fit_scale)
    raise SlamPriorError(f"unknown CSTM mode {mode!r}; use one of {CSTM_MODES}")
