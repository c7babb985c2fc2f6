"""TSDF fusion of metric depth maps into voxel block grids (Open3D), with mesh, point cloud and raycast
extraction. Units: metres; poses camera-to-world T_wc (Open3D wants world-to-camera, converted here only).

A long run's map is fused in parts: when a depth map would take the current grid past its block budget,
that grid's mesh is extracted and appended to the map's surface, the grid is freed and a new one
continues. So the TSDF in memory stays bounded however long the run is, and the extracted surface grows
with the surface mapped.
The budget also keeps each grid below the size at which Open3D's extraction crashes: with 16³-voxel blocks
`extract_triangle_mesh` dies with a segmentation fault beyond about 32,768 blocks (measured with Open3D
0.19: 30,704 blocks extract, 36,626 crash, whatever the attribute types and the vertex estimate).
"""

from __future__ import annotations

import logging

import numpy as np
import open3d as o3d
import open3d.core as o3c

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError

log = logging.getLogger(__name__)

MAX_GRID_VOXELS = 30_000 * 16**3  # per grid: below the extraction crash (32,768 blocks of 16³)


class TSDFMap:
    """A truncated signed distance field with colour, fused in parts of at most `max_blocks` blocks.

    voxel_size: metres; trunc_voxels: truncation distance in voxels; depth_max: depths beyond this
    (metres) are not fused; block_count: initial capacity in blocks of block_resolution³ voxels (a grid
    grows as needed); max_blocks: blocks of one part (12 bytes a voxel — float32 TSDF, uint16 weight and
    colour — so a part of 30,000 16³-voxel blocks takes about 1.4 GiB); at most MAX_GRID_VOXELS voxels;
    min_observations: the depth maps that must have seen a voxel for it to be part of the surface (Open3D
    keeps voxels whose weight exceeds the threshold, so the threshold is min_observations − 0.5).
    """

    def __init__(self, voxel_size: float = 0.1, trunc_voxels: float = 4.0, depth_max: float = 40.0,
                 block_resolution: int = 16, block_count: int = 1000, device: str = "CPU:0",
                 max_blocks: int = 30_000, min_observations: int = 2):
        if not (np.isfinite(voxel_size) and voxel_size > 0):
            raise SlamPriorError(f"TSDF voxel size must be a positive number of metres, got {voxel_size}")
        if not depth_max > 0:
            raise SlamPriorError(f"TSDF depth_max must be positive, got {depth_max}")
        limit = MAX_GRID_VOXELS // block_resolution**3
        if min_observations < 1:
            raise SlamPriorError(f"TSDF min_observations must be at least 1, got {min_observations}")
        if not 1 <= max_blocks <= limit:
            raise SlamPriorError(f"TSDF max_blocks must be in 1..{limit} for {block_resolution}³-voxel blocks "
                                 f"(larger grids crash Open3D's mesh extraction), got {max_blocks}")
        self.voxel_size = float(voxel_size)
        self.trunc_voxels = float(trunc_voxels)
        self.depth_max = float(depth_max)
        self.device = o3c.Device(device)
        self.block_resolution = int(block_resolution)
        self.initial_blocks = int(block_count)
        self.max_blocks = int(max_blocks)
        self.min_observations = int(min_observations)
        self.n_integrated = 0  # depth maps fused, all parts
        self.n_skipped = 0  # depth maps with nothing to fuse (no valid depth in range, or none Open3D could place)
        self._surface = o3d.geometry.TriangleMesh()  # the extracted meshes of the closed parts, appended
        self._closed_blocks: list[int] = []
        self._part_integrated = 0
        self.grid = self._new_grid()

    def _new_grid(self) -> o3d.t.geometry.VoxelBlockGrid:
        return o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight", "color"),
            attr_dtypes=(o3c.float32, o3c.uint16, o3c.uint16),  # colour stored ×255 in uint16
            attr_channels=((1,), (1,), (3,)),
            voxel_size=self.voxel_size,
            block_resolution=self.block_resolution,
            block_count=self.initial_blocks,
            device=self.device,
        )

    @property
    def weight_threshold(self) -> float:
        """Open3D's extraction threshold: a voxel of weight above it was seen by `min_observations` maps."""
        return self.min_observations - 0.5

    @property
    def block_count(self) -> int:
        """Blocks of the current part."""
        return int(self.grid.hashmap().size())

    @property
    def total_blocks(self) -> int:
        """Blocks of all parts."""
        return self.block_count + sum(self._closed_blocks)

    @property
    def parts(self) -> int:
        """Parts with fused depth maps."""
        return len(self._closed_blocks) + (self._part_integrated > 0)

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
        depth = np.where(np.isfinite(depth) & (depth > 0) & (depth <= self.depth_max), depth, 0.0).astype(np.float32)
        if not np.any(depth > 0):  # e.g. a monocular keyframe whose scale drifted beyond the map's range
            log.debug("TSDF: skipping a depth map with no valid pixel within %.3g", self.depth_max)
            self.n_skipped += 1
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
        blocks = self._touched(depth_image, intrinsic, extrinsic)
        if blocks is None:
            self.n_skipped += 1
            return
        if self._part_integrated and self.block_count + self._new_blocks(blocks) > self.max_blocks:
            self.close_part()  # the touched blocks come from the depth map alone: still valid in the new grid
        self.grid.integrate(blocks, depth_image, color_image, intrinsic, extrinsic, 1.0, self.depth_max,
                            self.trunc_voxels)
        self.n_integrated += 1
        self._part_integrated += 1

    def _touched(self, depth_image, intrinsic, extrinsic) -> o3c.Tensor | None:
        try:
            blocks = self.grid.compute_unique_block_coordinates(depth_image, intrinsic, extrinsic, 1.0,
                                                                self.depth_max, self.trunc_voxels)
        except RuntimeError as exc:  # Open3D: "No block is touched in TSDF volume"
            log.debug("TSDF: skipping a depth map Open3D cannot place (%s)", exc)
            return None
        if len(blocks) > self.max_blocks:  # one depth map alone over the budget: the part takes what it can
            log.warning("TSDF: one depth map touches %d blocks, more than a part holds (%d), and is fused only "
                        "in part; raise the voxel size or lower the depth range", len(blocks), self.max_blocks)
            blocks = blocks[: self.max_blocks]
        return blocks

    def _new_blocks(self, blocks: o3c.Tensor) -> int:
        """How many of `blocks` the current grid does not hold yet."""
        _, found = self.grid.hashmap().find(blocks)
        return int(len(blocks) - found.to(o3c.int64).sum().item())

    def _grid_mesh(self) -> o3d.geometry.TriangleMesh:
        """The current grid's marching-cubes mesh (legacy) with normals from its triangles; parts share no
        vertices, so these are the normals of the whole map's mesh too."""
        mesh = self.grid.extract_triangle_mesh(weight_threshold=self.weight_threshold).to_legacy()
        if len(mesh.vertices):
            mesh.compute_vertex_normals()
        if mesh.has_vertex_colors():  # interpolation along the edges overshoots [0, 1] a little
            mesh.vertex_colors = o3d.utility.Vector3dVector(np.clip(np.asarray(mesh.vertex_colors), 0.0, 1.0))
        return mesh

    def close_part(self) -> None:
        """Append the current grid's mesh to the surface, free the grid and start an empty one. Before
        extracting a long run's map this leaves only the mesh in memory; raycasting sees only later parts."""
        if self._part_integrated == 0:
            return
        log.info("TSDF: part %d closed (%d blocks, %d depth maps)", len(self._closed_blocks) + 1, self.block_count,
                 self._part_integrated)
        self._surface += self._grid_mesh()
        self._closed_blocks.append(self.block_count)
        self.grid = self._new_grid()
        self._part_integrated = 0

    def extract_mesh(self) -> o3d.geometry.TriangleMesh:
        """The marching-cubes mesh of all parts (legacy Open3D, world frame, vertex colours in [0, 1], vertex
        normals). After `close_part()` (or with one part) no copy of the closed parts is made."""
        if self._part_integrated == 0:
            return self._surface
        current = self._grid_mesh()
        return current if len(self._surface.vertices) == 0 else self._surface + current

    def extract_point_cloud(self) -> o3d.geometry.PointCloud:
        """The mesh vertices as a point cloud with colours and normals: the TSDF's zero crossings (world
        frame); taken from the mesh so that the map is not extracted twice."""
        mesh = self.extract_mesh()
        cloud = o3d.geometry.PointCloud(mesh.vertices)
        cloud.colors = mesh.vertex_colors
        cloud.normals = mesh.vertex_normals
        return cloud

    def raycast_depth(self, intrinsics: Pinhole, T_wc: np.ndarray) -> np.ndarray:
        """Render the current part's z-depth (H×W float32 m, 0 = no surface) seen from T_wc."""
        intrinsic, extrinsic = self._camera(intrinsics, T_wc)
        blocks = self.grid.hashmap().key_tensor()
        result = self.grid.ray_cast(blocks, intrinsic, extrinsic, intrinsics.width, intrinsics.height,
                                    render_attributes=["depth"], depth_scale=1.0, depth_min=0.05,
                                    depth_max=self.depth_max, weight_threshold=self.weight_threshold)
        return result["depth"].cpu().numpy()[..., 0].astype(np.float32)
