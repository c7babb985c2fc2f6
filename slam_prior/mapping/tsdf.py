"""TSDF fusion of metric depth maps into a voxel block grid (Open3D), with mesh, point cloud and
raycast extraction. Units: metres; poses camera-to-world T_wc (Open3D wants world-to-camera, converted
here only)."""

from __future__ import annotations

import logging

import numpy as np
import open3d as o3d
import open3d.core as o3c

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError

log = logging.getLogger(__name__)


class TSDFMap:
    """A truncated signed distance field with colour.

    voxel_size: metres; trunc_voxels: truncation distance in voxels; depth_max: depths beyond this
    (metres) are not fused; block_count: initial capacity in blocks of block_resolution³ voxels
    (the hash map grows as needed); max_blocks: the budget of blocks (12 bytes a voxel — float32 TSDF,
    uint16 weight and colour, as Open3D allows — so 16³-voxel blocks take 48 KiB each, the default 60,000
    about 2.8 GiB): a depth map that would take the map past it is not fused, so a long run cannot exhaust
    memory in the map.
    """

    def __init__(self, voxel_size: float = 0.1, trunc_voxels: float = 4.0, depth_max: float = 40.0,
                 block_resolution: int = 16, block_count: int = 1000, device: str = "CPU:0",
                 max_blocks: int = 60_000):
        if not (np.isfinite(voxel_size) and voxel_size > 0):
            raise SlamPriorError(f"TSDF voxel size must be a positive number of metres, got {voxel_size}")
        if not depth_max > 0:
            raise SlamPriorError(f"TSDF depth_max must be positive, got {depth_max}")
        self.voxel_size = float(voxel_size)
        self.trunc_voxels = float(trunc_voxels)
        self.depth_max = float(depth_max)
        self.device = o3c.Device(device)
        self.grid = o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight", "color"),
            attr_dtypes=(o3c.float32, o3c.uint16, o3c.uint16),  # colour stored ×255 in uint16
            attr_channels=((1,), (1,), (3,)),
            voxel_size=self.voxel_size,
            block_resolution=block_resolution,
            block_count=block_count,
            device=self.device,
        )
        self.max_blocks = int(max_blocks)
        self.n_integrated = 0
        self.n_over_budget = 0

    @property
    def block_count(self) -> int:
        """Blocks allocated so far."""
        return int(self.grid.hashmap().size())

    def _camera(self, intrinsics: Pinhole, T_wc: np.ndarray) -> tuple[o3c.Tensor, o3c.Tensor]:
        T_wc = np.asarray(T_wc, dtype=np.float64)
        if T_wc.shape != (4, 4) or not np.all(np.isfinite(T_wc)):
            raise SlamPriorError(f"TSDF: pose must be a finite 4×4 camera-to-world matrix, got {T_wc.shape}")
        intrinsic = o3c.Tensor(intrinsics.K, o3c.float64)
        extrinsic = o3c.Tensor(np.linalg.inv(T_wc), o3c.float64)  # world-to-camera
        return intrinsic, extrinsic

    def integrate(self, depth: np.ndarray, rgb: np.ndarray | None, intrinsics: Pinhole, T_wc: np.ndarray) -> None:
        """Fuse one z-depth map (H×W float32 m, 0/NaN = invalid) with its RGB (uint8) seen from T_wc."""
        depth = np.asarray(depth, dtype=np.float32)
        if depth.shape != (intrinsics.height, intrinsics.width):
            raise SlamPriorError(
                f"TSDF: depth is {depth.shape[1]}×{depth.shape[0]} but the intrinsics are for "
                f"{intrinsics.width}×{intrinsics.height}"
            )
        depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
        if not np.any(depth > 0):
            log.debug("TSDF: skipping a depth map with no valid pixel")
            return
        if rgb is None:
            color = np.full(depth.shape + (3,), 0.7, np.float32)
        else:
            if rgb.shape[:2] != depth.shape:
                raise SlamPriorError(f"TSDF: rgb is {rgb.shape[:2]} but depth is {depth.shape}")
            color = np.ascontiguousarray(rgb, dtype=np.float32) / 255.0
        intrinsic, extrinsic = self._camera(intrinsics, T_wc)
        depth_image = o3d.t.geometry.Image(o3c.Tensor(depth[..., None], device=self.device))
        color_image = o3d.t.geometry.Image(o3c.Tensor(color, device=self.device))
        blocks = self.grid.compute_unique_block_coordinates(
            depth_image, intrinsic, extrinsic, 1.0, self.depth_max, self.trunc_voxels
        )
        if self.block_count + len(blocks) > self.max_blocks:  # an upper bound: some blocks exist already
            if self.n_over_budget == 0:
                log.warning("TSDF: the block budget (%d) is reached; further depth maps are not fused "
                            "(raise max_blocks or the voxel size)", self.max_blocks)
            self.n_over_budget += 1
            return
        self.grid.integrate(blocks, depth_image, color_image, intrinsic, extrinsic, 1.0, self.depth_max,
                            self.trunc_voxels)
        self.n_integrated += 1

    def extract_mesh(self, weight_threshold: float = 1.0) -> o3d.geometry.TriangleMesh:
        """Marching-cubes mesh (legacy Open3D), vertex colours in [0, 1], world frame."""
        if self.n_integrated == 0:
            return o3d.geometry.TriangleMesh()
        mesh = self.grid.extract_triangle_mesh(weight_threshold=weight_threshold).to_legacy()
        mesh.compute_vertex_normals()
        return mesh

    def extract_point_cloud(self, weight_threshold: float = 1.0) -> o3d.geometry.PointCloud:
        """Zero-crossing points of the TSDF (legacy Open3D), world frame."""
        if self.n_integrated == 0:
            return o3d.geometry.PointCloud()
        return self.grid.extract_point_cloud(weight_threshold=weight_threshold).to_legacy()

    def raycast_depth(self, intrinsics: Pinhole, T_wc: np.ndarray) -> np.ndarray:
        """Render the map's z-depth (H×W float32 m, 0 = no surface) seen from T_wc."""
        intrinsic, extrinsic = self._camera(intrinsics, T_wc)
        blocks = self.grid.hashmap().key_tensor()
        result = self.grid.ray_cast(blocks, intrinsic, extrinsic, intrinsics.width, intrinsics.height,
                                    render_attributes=["depth"], depth_scale=1.0, depth_min=0.05,
                                    depth_max=self.depth_max, weight_threshold=1.0)
        return result["depth"].cpu().numpy()[..., 0].astype(np.float32)
