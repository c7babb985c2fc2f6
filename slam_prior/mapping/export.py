"""Atomic mesh and point cloud export (PLY, OBJ, … by suffix, through Open3D)."""

from __future__ import annotations

from pathlib import Path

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


def simplify_mesh(mesh: o3d.geometry.TriangleMesh, max_triangles: int) -> o3d.geometry.TriangleMesh:
    """The mesh decimated to at most `max_triangles` by quadric error (Open3D), vertex colours kept and
    normals recomputed; the mesh itself when it is already small enough."""
    if max_triangles < 1:
        raise SlamPriorError(f"mesh simplification: max_triangles must be at least 1, got {max_triangles}")
    if len(mesh.triangles) <= max_triangles:
        return mesh
    simple = mesh.simplify_quadric_decimation(target_number_of_triangles=int(max_triangles))
    simple.compute_vertex_normals()
    return simple
