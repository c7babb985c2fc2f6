"""Reconstruction metrics between an estimated and a ground-truth surface, as point sets (metres):
accuracy (mean distance estimate -> truth), completeness (truth -> estimate), Chamfer distance
(their mean) and precision / recall / F-score at a distance threshold.

Meshes are sampled uniformly by area (Open3D) so that the metrics do not depend on tessellation.
When the truth is a mesh, distances from the estimate to it are exact point-to-surface distances
(Open3D raycasting scene), and the truth is cropped to the estimate's bounding box (grown by
`crop_margin`) before sampling for completeness: a run sees only part of a large scene.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import open3d as o3d

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError


@dataclass(frozen=True)
class ReconstructionResult:
    accuracy: float  # m, mean distance from estimated points to the truth
    completeness: float  # m, mean distance from true points to the estimate
    chamfer: float  # m, (accuracy + completeness) / 2
    precision: float  # fraction of estimated points within `threshold` of the truth
    recall: float  # fraction of true points within `threshold` of the estimate
    fscore: float  # harmonic mean of precision and recall
    threshold: float  # m
    n_estimated: int
    n_truth: int

    def as_dict(self) -> dict:
        return asdict(self)


def as_points(geometry, n_samples: int = 200_000, seed: int = 0) -> np.ndarray:
    """(N, 3) float64 points of an Open3D mesh (area-uniform samples), point cloud or an array."""
    if isinstance(geometry, o3d.geometry.TriangleMesh):
        if len(geometry.triangles) == 0:
            return np.asarray(geometry.vertices, dtype=np.float64).reshape(-1, 3)
        o3d.utility.random.seed(seed)
        return np.asarray(geometry.sample_points_uniformly(number_of_points=n_samples).points)
    if isinstance(geometry, o3d.geometry.PointCloud):
        return np.asarray(geometry.points, dtype=np.float64)
    points = np.asarray(geometry, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise SlamPriorError(f"reconstruction metric: expected N×3 points, got shape {points.shape}")
    return points


def _nearest_distances(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    a = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(source))
    b = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(target))
    return np.asarray(a.compute_point_cloud_distance(b))


def _distances_to_mesh(points: np.ndarray, mesh: o3d.geometry.TriangleMesh) -> np.ndarray:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    query = o3d.core.Tensor(points.astype(np.float32))
    return scene.compute_distance(query).numpy().astype(np.float64)


MAX_TRUTH_SAMPLES = 4_000_000  # cap when sampling a large ground-truth mesh to cover a small estimate


def _subsample(points: np.ndarray, n: int, seed: int) -> np.ndarray:
    """At most n of the points, drawn at random: Open3D returns its samples ordered by triangle, so the
    first n would cover only part of the surface."""
    if len(points) <= n:
        return points
    return points[np.sort(np.random.default_rng(seed).choice(len(points), n, replace=False))]


def _truth_samples_near(mesh: o3d.geometry.TriangleMesh, points: np.ndarray, margin: float, n: int,
                        seed: int = 0) -> np.ndarray:
    """About `n` area-uniform samples of `mesh` inside the bounding box of `points` grown by `margin`.

    Samples the whole mesh and keeps what falls in the box (triangles may be far larger than the box),
    sampling more densely when too little falls inside.
    """
    lo, hi = points.min(0) - margin, points.max(0) + margin
    total = n
    while True:
        samples = as_points(mesh, total, seed)
        inside = samples[np.all((samples >= lo) & (samples <= hi), axis=1)]
        if len(inside) >= n or total >= MAX_TRUTH_SAMPLES:
            return _subsample(inside, n, seed)
        total = min(MAX_TRUTH_SAMPLES, int(total * min(100.0, 1.2 * n / max(len(inside), 1))))


@dataclass(frozen=True)
class Views:
    """Cameras that saw the scene: T_wc poses (K, 4, 4) in the truth's frame, their pinhole camera and the
    farthest depth that counts as seen (m), e.g. the map's fusion range."""

    poses: np.ndarray
    camera: Pinhole
    depth_max: float


def seen_points(points: np.ndarray, mesh: o3d.geometry.TriangleMesh, views: Views,
                tolerance: float = 0.01) -> np.ndarray:
    """Mask of the (N, 3) points on `mesh` that some view sees: inside its image, 0 < z ≤ depth_max, and
    the ray from its centre reaches the point before any other surface (within `tolerance` m)."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    cam = views.camera
    seen = np.zeros(len(points), bool)
    for T_wc in views.poses:
        T_cw = np.linalg.inv(T_wc)
        local = points @ T_cw[:3, :3].T + T_cw[:3, 3]
        z = local[:, 2]
        front = (z > 1e-6) & (z <= views.depth_max)
        u = cam.fx * local[:, 0] / np.where(front, z, 1.0) + cam.cx
        v = cam.fy * local[:, 1] / np.where(front, z, 1.0) + cam.cy
        candidates = np.flatnonzero(front & ~seen & (u >= -0.5) & (u < cam.width - 0.5) & (v >= -0.5)
                                    & (v < cam.height - 0.5))
        if len(candidates) == 0:
            continue
        offset = points[candidates] - T_wc[:3, 3]
        distance = np.linalg.norm(offset, axis=1)
        rays = np.concatenate([np.broadcast_to(T_wc[:3, 3], offset.shape), offset / distance[:, None]], axis=1)
        hit = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
        seen[candidates[hit >= distance - tolerance]] = True
    return seen


def _seen_truth_samples(mesh: o3d.geometry.TriangleMesh, views: Views, n: int, seed: int = 0) -> np.ndarray:
    """About `n` area-uniform samples of the part of `mesh` the views saw (denser sampling when they saw
    little of a large mesh)."""
    total = n
    while True:
        samples = as_points(mesh, total, seed)
        seen = samples[seen_points(samples, mesh, views)]
        if len(seen) >= n or total >= MAX_TRUTH_SAMPLES:
            return _subsample(seen, n, seed)
        total = min(MAX_TRUTH_SAMPLES, int(total * min(100.0, 1.2 * n / max(len(seen), 1))))


def reconstruction_metrics(estimate, truth, threshold: float = 0.05, n_samples: int = 200_000,
                           max_distance: float | None = None, crop_margin: float | None = None,
                           views: Views | None = None) -> ReconstructionResult:
    """Compare `estimate` with `truth` (meshes, point clouds or N×3 arrays, same world frame, metres).

    `max_distance` (m), when given, caps each nearest distance so that a few stray points do not
    dominate the means; precision / recall are unaffected by it. `crop_margin` (m, default
    `threshold`) grows the estimate's bounding box that a ground-truth mesh is cropped to. With `views`
    (a truth mesh only), completeness and recall are over the part of the truth those cameras saw
    instead: a run cannot reconstruct what it never looked at.
    """
    if not threshold > 0:
        raise SlamPriorError(f"reconstruction metric: threshold must be positive metres, got {threshold}")
    est = as_points(estimate, n_samples)
    if len(est) == 0:
        raise SlamPriorError("reconstruction metric: empty estimate; nothing to compare")
    if isinstance(truth, o3d.geometry.TriangleMesh) and len(truth.triangles):
        d_est = _distances_to_mesh(est, truth)
        if views is None:
            gt = _truth_samples_near(truth, est, threshold if crop_margin is None else crop_margin, n_samples)
        else:
            gt = _seen_truth_samples(truth, views, n_samples)
    else:
        gt = as_points(truth, n_samples)
        d_est = _nearest_distances(est, gt) if len(gt) else np.zeros(0)
    if len(gt) == 0:
        raise SlamPriorError("reconstruction metric: empty ground truth (or none near the estimate)")
    d_gt = _nearest_distances(gt, est)
    precision = float(np.mean(d_est < threshold))
    recall = float(np.mean(d_gt < threshold))
    fscore = 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)
    if max_distance is not None:
        d_est, d_gt = np.minimum(d_est, max_distance), np.minimum(d_gt, max_distance)
    accuracy, completeness = float(d_est.mean()), float(d_gt.mean())
    return ReconstructionResult(accuracy, completeness, 0.5 * (accuracy + completeness), precision, recall,
                                fscore, float(threshold), len(est), len(gt))
