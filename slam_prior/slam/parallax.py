"""How far the keyframes' translation moves their pixels once the rotation is taken out: whether a monocular
run could observe its translation, and so its structure and scale, at all.

A camera that mostly turns (a hand-held sweep, a robot rotating in place) moves pixels by many pixels while its
translation moves them by a fraction of one; below the matcher's noise the translation, the depths and the
monocular scale are then weakly determined, and a run's result moves with the noise of its input. The measure
is that of the two-view start (`two_view.TwoViewOptions.min_parallax`): for a pixel x of keyframe i with
inverse depth ρ and the relative pose X_j = R·X_i + t, the distance between π(R·x + ρ·t) and π(R·x). It does
not depend on the run's scale (ρ·t does not). Pixels at the BA resolution; poses world-to-camera.
"""

from __future__ import annotations

import numpy as np

from slam_prior.camera import Pinhole


def pair_parallax(T_i: np.ndarray, T_j: np.ndarray, disp_i: np.ndarray, camera: Pinhole,
                  min_disp: float) -> float | None:
    """Median translation parallax (BA px) of keyframe i's pixels seen from keyframe j, over the pixels with an
    inverse depth above `min_disp` that lie in front of both cameras and inside j's image; None if none do.
    T_i, T_j: (4, 4) world-to-camera; disp_i: (h, w) inverse depths in the BA's units."""
    rel = T_j @ np.linalg.inv(T_i)
    R, t = rel[:3, :3], rel[:3, 3]
    good = disp_i > min_disp
    turned = camera.rays()[good] @ R.T  # where the rotation alone takes each ray
    moved = turned + disp_i[good][:, None] * t  # camera j's point, divided by the point's depth in i
    front = (turned[:, 2] > 0) & (moved[:, 2] > 0)
    to, rotated_only = camera.project(moved[front])[0], camera.project(turned[front])[0]
    seen = ((to[:, 0] >= -0.5) & (to[:, 0] <= camera.width - 0.5) & (to[:, 1] >= -0.5)
            & (to[:, 1] <= camera.height - 0.5))
    if not seen.any():
        return None
    shift = to[seen] - rotated_only[seen]
    return float(np.median(np.hypot(shift[:, 0], shift[:, 1])))


def keyframe_parallax(T_cw: np.ndarray, disps: np.ndarray, segments: np.ndarray, camera: Pinhole,
                      min_disp: float) -> np.ndarray:
    """`pair_parallax` of each keyframe and the next one of its segment (BA px; pairs that share no pixel are
    left out). T_cw: (K, 4, 4); disps: (K, h, w); segments: (K,)."""
    values = [pair_parallax(T_cw[k], T_cw[k + 1], disps[k], camera, min_disp)
              for k in range(len(T_cw) - 1) if segments[k] == segments[k + 1]]
    return np.array([v for v in values if v is not None], dtype=np.float64)
