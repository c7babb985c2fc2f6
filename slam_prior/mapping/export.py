"""Atomic mesh and point cloud export (PLY, OBJ, … by suffix, through Open3D)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import open3d as o3d

from slam_prior.errors import SlamPriorError
from slam_prior.io.atomic import atomic_write


def write_mesh(path: str | Path, mesh: o3d.geometry.TriangleMesh) -> Path:
    def write(tmp: Path) -> None:
        if not o3d.io.write_triangle_mesh(str(tmp), mesh):
            raise SlamPriorError(f"{path}: Open3D could not write the mesh (is the suffix .ply/.obj/.glb?)")

    return atomic_write(path, write)


def write_point_cloud(path: str | Path, cloud: o3d.geometry.PointCloud) -> Path:
    def write(tmp: Path) -> None:
        if not o3d.io.write_point_cloud(str(tmp), cloud):
            raise SlamPriorError(f"{path}: Open3D could not write the point cloud (is the suffix .ply/.pcd?)")

    return atomic_write(path, write)


def edge_length(mesh: o3d.geometry.TriangleMesh) -> float:
    """Median edge length of a mesh's triangles (its units): the spacing of its vertices."""
    v, t = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    return float(np.median(np.linalg.norm(v[t[:, 0]] - v[t[:, 1]], axis=1))) if len(t) else 0.0


def simplify_mesh(mesh: o3d.geometry.TriangleMesh, max_triangles: int) -> o3d.geometry.TriangleMesh:
    """The mesh decimated to at most `max_triangles` by quadric error (Open3D), vertex colours kept and
    normals recomputed; the mesh itself when it is already small enough. A mesh over four times the budget is first
    clustered (vertices merged on a grid) to about twice it: quadric decimation of tens of millions of triangles
    takes many minutes and several GiB."""
    if max_triangles < 1:
        raise SlamPriorError(f"mesh simplification: max_triangles must be at least 1, got {max_triangles}")
    if len(mesh.triangles) <= max_triangles:
        return mesh
    if len(mesh.triangles) > 4 * max_triangles:  # a surface's triangles go with the inverse square of the spacing
        cell = edge_length(mesh) * math.sqrt(len(mesh.triangles) / (2 * max_triangles))
        mesh = mesh.simplify_vertex_clustering(voxel_size=cell)
    simple = mesh.simplify_quadric_decimation(target_number_of_triangles=int(max_triangles))
    simple.compute_vertex_normals()
    return simple


def thin_point_cloud(cloud: o3d.geometry.PointCloud, max_points: int, spacing: float) -> o3d.geometry.PointCloud:
    """The cloud down-sampled on a voxel grid to at most `max_points` (one point, colour averaged, per voxel);
    `spacing` (its units) is about the distance between neighbouring points of the surface it samples. The cloud
    itself when it is small enough."""
    thin, cell = cloud, spacing
    while len(thin.points) > max_points:
        cell *= max(1.1, math.sqrt(len(thin.points) / max_points))  # surface points go as the inverse square
        thin = cloud.voxel_down_sample(cell)
    return thin
