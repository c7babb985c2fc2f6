"""Fuse the BA-refined keyframe depths of a SLAM run into a TSDF map."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import cv2
import numpy as np

from slam_prior.camera import Pinhole
from slam_prior.mapping.tsdf import TSDFMap

MIN_VOXEL, MAX_VOXEL = 0.01, 0.5  # metres (or SLAM units without a metric prior)
VOXELS_PER_MEDIAN_DEPTH = 100  # default voxel = median keyframe depth / 100 (15 cm at 15 m)
DEPTH_MAX_PERCENTILE = 95  # default fusion range: this percentile of the keyframe depths


STATS_STRIDE = 4  # pixels: the default scale is taken from every 4th row and column of each map


def default_map_scale(depths: Sequence[np.ndarray]) -> tuple[float, float]:
    """(voxel size, depth_max) suited to keyframe depth maps (K maps H×W, 0 = invalid), in their units;
    from a strided sample of each map, so that a long run's maps are not all held at once."""
    sample = [np.asarray(depths[k])[::STATS_STRIDE, ::STATS_STRIDE] for k in range(len(depths))]
    valid = np.concatenate([d[d > 0] for d in sample]) if sample else np.zeros(0, np.float32)
    if valid.size == 0:
        return 0.1, 10.0
    voxel = float(np.clip(np.median(valid) / VOXELS_PER_MEDIAN_DEPTH, MIN_VOXEL, MAX_VOXEL))
    return voxel, float(np.percentile(valid, DEPTH_MAX_PERCENTILE))


def fuse_keyframes(depths: Sequence[np.ndarray], poses: np.ndarray, intrinsics: Pinhole,
                   rgb_of: Callable[[int], np.ndarray | None], voxel_size: float | None = None,
                   depth_max: float | None = None, min_observations: int = 2,
                   scale_depths: Sequence[np.ndarray] | None = None) -> TSDFMap:
    """TSDF of K keyframes: depths K maps H×W (z-depth at `intrinsics`; an array, or a sequence whose maps
    are made one at a time), poses K×4×4 T_wc, `rgb_of(k)` the k-th keyframe's image at any size (resized
    here) or None; min_observations: keyframes that must have seen a voxel (see `TSDFMap`); scale_depths:
    the maps the default voxel and range come from (default `depths`; a cheaper stand-in for maps that are
    costly to make)."""
    auto_voxel, auto_max = default_map_scale(depths if scale_depths is None else scale_depths)
    tsdf = TSDFMap(voxel_size=voxel_size or auto_voxel, depth_max=depth_max or auto_max,
                   min_observations=min_observations)
    for k in range(len(depths)):
        depth, rgb = depths[k], rgb_of(k)
        if rgb is not None and rgb.shape[:2] != depth.shape:
            rgb = cv2.resize(rgb, intrinsics.size, interpolation=cv2.INTER_AREA)
        tsdf.integrate(depth, rgb, intrinsics, poses[k])
    return tsdf
