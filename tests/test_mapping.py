import argparse

import numpy as np
import open3d as o3d
import pytest

from slam_prior import SlamPriorError
from slam_prior.camera import Pinhole
from slam_prior.evaluation.reconstruction import Views, reconstruction_metrics, seen_points
from slam_prior.map_size import FULL, parse_map_size
from slam_prior.mapping import TSDFMap, write_mesh, write_point_cloud
from slam_prior.mapping.export import edge_length, simplify_mesh, thin_point_cloud

K = Pinhole(120.0, 120.0, 79.5, 59.5, 160, 120)
CENTRE = np.array([0.0, 0.0, 3.0])  # sphere in world coordinates, metres
RADIUS = 1.0


def sphere_depth(T_wc: np.ndarray) -> np.ndarray:
    """Analytic z-depth of the sphere seen from camera T_wc (0 where the ray misses)."""
    rays_c = K.rays().reshape(-1, 3)
    R, t = T_wc[:3, :3], T_wc[:3, 3]
    d = rays_c @ R.T  # ray directions (z_cam = 1) in the world
    oc = t - CENTRE
    a = (d * d).sum(1)
    b = 2 * (d @ oc)
    c = oc @ oc - RADIUS**2
    disc = b * b - 4 * a * c
    s = np.where(disc > 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), 0.0)
    return np.where(s > 0, s, 0.0).reshape(K.height, K.width).astype(np.float32)  # s is z-depth (z_cam = 1)


def look_at(eye: np.ndarray) -> np.ndarray:
    z = CENTRE - eye
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = eye
    return T


POSES = [look_at(np.array([3 * np.sin(a), 0.3 * np.cos(3 * a), 3 - 3 * np.cos(a)])) for a in np.linspace(-1.2, 1.2, 9)]


@pytest.fixture(scope="module")
def sphere_map():
    tsdf = TSDFMap(voxel_size=0.04, depth_max=8.0)
    rgb = np.full((K.height, K.width, 3), (200, 60, 30), np.uint8)
    for T in POSES:
        tsdf.integrate(sphere_depth(T), rgb, K, T)
    return tsdf


def test_fused_surface_lies_on_the_sphere(sphere_map):
    points = np.asarray(sphere_map.extract_point_cloud().points)
    assert len(points) > 1000
    radial = np.abs(np.linalg.norm(points - CENTRE, axis=1) - RADIUS)
    assert np.median(radial) < 0.01 and np.percentile(radial, 99) < 0.04  # voxel 4 cm
    colors = np.asarray(sphere_map.extract_point_cloud().colors)
    np.testing.assert_allclose(np.median(colors, axis=0), [200 / 255, 60 / 255, 30 / 255], atol=0.01)


def test_raycast_of_the_map_matches_the_analytic_depth(sphere_map):
    T = POSES[4]
    truth = sphere_depth(T)
    rendered = sphere_map.raycast_depth(K, T)
    both = (truth > 0) & (rendered > 0)
    assert both.sum() > 0.8 * (truth > 0).sum()
    error = rendered[both] - truth[both]
    assert abs(np.median(error)) < 0.01 and np.median(np.abs(error)) < 0.03  # voxel 4 cm


def test_mesh_export_round_trip_and_reconstruction_metrics(sphere_map, tmp_path):
    mesh = sphere_map.extract_mesh()
    write_mesh(tmp_path / "map.ply", mesh)
    back = o3d.io.read_triangle_mesh(str(tmp_path / "map.ply"))
    assert len(back.triangles) == len(mesh.triangles) > 1000
    write_point_cloud(tmp_path / "map_points.ply", sphere_map.extract_point_cloud())
    truth = o3d.geometry.TriangleMesh.create_sphere(radius=RADIUS, resolution=60).translate(CENTRE)
    result = reconstruction_metrics(mesh, truth, threshold=0.03, n_samples=50_000)
    assert result.accuracy < 0.015 and result.precision > 0.95
    assert 0.4 < result.recall < 0.9  # the far side of the sphere was never seen
    assert list(tmp_path.iterdir()) and not any(p.name.startswith(".") for p in tmp_path.iterdir())


def test_simplified_mesh_keeps_the_surface_and_its_colours(sphere_map):
    mesh = sphere_map.extract_mesh()
    simple = simplify_mesh(mesh, 2000)
    assert 1000 < len(simple.triangles) <= 2000 < len(mesh.triangles)
    radial = np.abs(np.linalg.norm(np.asarray(simple.vertices) - CENTRE, axis=1) - RADIUS)
    assert np.median(radial) < 0.01  # voxel 4 cm
    np.testing.assert_allclose(np.median(np.asarray(simple.vertex_colors), axis=0), [200 / 255, 60 / 255, 30 / 255],
                               atol=0.02)
    assert simplify_mesh(simple, 5000) is simple
    with pytest.raises(SlamPriorError, match="at least 1"):
        simplify_mesh(mesh, 0)


def test_a_mesh_far_over_its_budget_is_clustered_then_decimated(sphere_map):
    mesh = sphere_map.extract_mesh()
    budget = len(mesh.triangles) // 10  # over four times the budget: vertex clustering first
    simple = simplify_mesh(mesh, budget)
    assert budget // 2 < len(simple.triangles) <= budget
    radial = np.abs(np.linalg.norm(np.asarray(simple.vertices) - CENTRE, axis=1) - RADIUS)
    assert np.median(radial) < 0.01 and edge_length(simple) > 2 * edge_length(mesh)


def test_a_point_cloud_is_thinned_to_its_budget_on_a_grid():
    # a 2 m × 2 m plane sampled every centimetre, half red and half blue
    u, v = np.meshgrid(np.arange(200) * 0.01, np.arange(200) * 0.01)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.stack([u, v, np.zeros_like(u)], -1).reshape(-1, 3)))
    cloud.colors = o3d.utility.Vector3dVector(np.where((u < 1.0).reshape(-1, 1), [1.0, 0, 0], [0, 0, 1.0]))
    thin = thin_point_cloud(cloud, 5000, spacing=0.01)
    points = np.asarray(thin.points)
    assert 2000 < len(points) <= 5000  # a surface thins with the square of the grid cell
    np.testing.assert_allclose(points.min(0)[:2], [0, 0], atol=0.03)
    np.testing.assert_allclose(points.max(0)[:2], [1.99, 1.99], atol=0.03)
    assert abs(np.asarray(thin.colors)[:, 0].mean() - 0.5) < 0.05  # colours averaged per cell, both halves kept
    assert thin_point_cloud(thin, 5000, spacing=0.03) is thin


def test_map_size_option():
    assert parse_map_size("full") == FULL and parse_map_size("2,000") == 2000 and parse_map_size("150") == 150
    for bad in ("0", "-5", "lots"):
        with pytest.raises(argparse.ArgumentTypeError, match="or full"):
            parse_map_size(bad)


def test_reconstruction_metrics_against_hand_computed_values():
    grid = np.stack(np.meshgrid(np.arange(20.0), np.arange(20.0), [0.0]), -1).reshape(-1, 3) * 0.1
    shifted = grid + [0, 0, 0.01]
    result = reconstruction_metrics(shifted, grid, threshold=0.02)
    assert result.accuracy == pytest.approx(0.01) and result.completeness == pytest.approx(0.01)
    assert result.chamfer == pytest.approx(0.01) and result.fscore == 1.0
    assert reconstruction_metrics(shifted, grid, threshold=0.005).fscore == 0.0
    half = grid[grid[:, 0] < 0.95]  # columns 0..9 of 20
    partial = reconstruction_metrics(half, grid, threshold=0.05)
    assert partial.precision == 1.0 and partial.recall == pytest.approx(0.5)
    assert partial.fscore == pytest.approx(2 / 3)
    # truth points in columns 10..19 are 0.1 … 1.0 m away from column 9
    assert partial.completeness == pytest.approx(np.mean(np.r_[np.zeros(200), np.repeat(np.arange(1, 11) * 0.1, 20)]))
    capped = reconstruction_metrics(half, grid, threshold=0.05, max_distance=0.2)
    assert capped.completeness == pytest.approx((20 * 0.1 + 180 * 0.2) / 400)


def test_bad_inputs():
    with pytest.raises(SlamPriorError, match="voxel size"):
        TSDFMap(voxel_size=0)
    tsdf = TSDFMap(voxel_size=0.1)
    with pytest.raises(SlamPriorError, match="depth is 10×10"):
        tsdf.integrate(np.ones((10, 10), np.float32), None, K, np.eye(4))
    with pytest.raises(SlamPriorError, match="finite 4×4"):
        tsdf.integrate(np.ones((120, 160), np.float32), None, K, np.full((4, 4), np.nan))
    tsdf.integrate(np.full((120, 160), np.nan, np.float32), None, K, np.eye(4))  # nothing valid: skipped
    tsdf.integrate(np.full((120, 160), 50.0, np.float32), None, K, np.eye(4))  # all beyond depth_max (40 m)
    assert tsdf.n_integrated == 0 and tsdf.n_skipped == 2 and len(tsdf.extract_mesh().vertices) == 0
    with pytest.raises(SlamPriorError, match="empty estimate"):
        reconstruction_metrics(np.zeros((0, 3)), np.zeros((5, 3)))


def test_fuse_keyframes_with_default_scale():
    from slam_prior.mapping import default_map_scale, fuse_keyframes

    depths = np.stack([sphere_depth(T) for T in POSES[::2]])
    poses = np.stack(POSES[::2])
    voxel, depth_max = default_map_scale(depths)
    sample = depths[:, ::4, ::4]  # the scale comes from every 4th row and column
    assert voxel == pytest.approx(np.clip(np.median(sample[sample > 0]) / 100, 0.01, 0.5))
    assert depth_max == pytest.approx(np.percentile(sample[sample > 0], 95))
    assert voxel == pytest.approx(np.clip(np.median(depths[depths > 0]) / 100, 0.01, 0.5), rel=0.02)
    small = np.full((12, 16, 3), 90, np.uint8)  # rgb of another size is resized to the depth maps
    tsdf = fuse_keyframes(depths, poses, K, lambda k: small, depth_max=8.0)
    assert tsdf.n_integrated == len(poses)
    points = np.asarray(tsdf.extract_point_cloud().points)
    assert np.median(np.abs(np.linalg.norm(points - CENTRE, axis=1) - RADIUS)) < voxel
    assert default_map_scale(np.zeros((2, 4, 4))) == (0.1, 10.0)


def test_reconstruction_against_a_mesh_uses_surface_distances_and_crops_the_truth():
    floor = o3d.geometry.TriangleMesh.create_box(100.0, 100.0, 0.01).translate([-50, -50, -0.01])  # top at z=0
    grid = np.stack(np.meshgrid(np.linspace(0, 1, 30), np.linspace(0, 1, 30), [0.02]), -1).reshape(-1, 3)
    result = reconstruction_metrics(grid, floor, threshold=0.05, n_samples=20_000)
    assert result.accuracy == pytest.approx(0.02, abs=1e-6)  # exact point-to-surface distance
    assert result.precision == 1.0
    # only the 1 m² under the estimate (plus the margin) counts for completeness, not the 10⁴ m² floor
    assert result.recall > 0.9 and result.completeness < 0.05


def test_a_full_part_is_extracted_and_fusion_goes_on_in_a_new_one():
    depths = [sphere_depth(T) for T in POSES]
    whole = TSDFMap(voxel_size=0.05)
    for depth, T in zip(depths, POSES, strict=True):
        whole.integrate(depth, None, K, T)
    first = TSDFMap(voxel_size=0.05)
    for depth, T in zip(depths[:3], POSES[:3], strict=True):
        first.integrate(depth, None, K, T)
    budget = first.block_count  # room for about three views (a surface needs two to pass the weight threshold)
    assert whole.block_count > budget
    parted = TSDFMap(voxel_size=0.05, max_blocks=budget)
    for depth, T in zip(depths, POSES, strict=True):
        parted.integrate(depth, None, K, T)
        assert parted.block_count <= budget
    assert parted.n_integrated == len(POSES) and parted.parts > 1 and parted.total_blocks >= whole.block_count
    points = np.asarray(parted.extract_mesh().vertices)  # the union of the parts: still the sphere
    assert len(points) >= len(whole.extract_mesh().vertices)
    assert np.median(np.abs(np.linalg.norm(points - CENTRE, axis=1) - RADIUS)) < 0.05
    assert len(parted.extract_point_cloud().points) >= len(whole.extract_point_cloud().points)
    before = len(parted.extract_mesh().vertices)
    parted.close_part()  # the last part's TSDF is freed; the mesh is what remains of the map
    assert parted.block_count == 0 and len(parted.extract_mesh().vertices) == before
    with pytest.raises(SlamPriorError, match="max_blocks"):
        TSDFMap(max_blocks=40_000)  # one grid that large crashes Open3D's extraction


def _box_room(size: float = 4.0) -> o3d.geometry.TriangleMesh:
    """The inside of a closed cube [−size/2, size/2]³ (all six walls)."""
    box = o3d.geometry.TriangleMesh.create_box(size, size, size).translate([-size / 2] * 3)
    return box.subdivide_midpoint(3)


def test_seen_points_are_in_view_in_range_and_not_occluded():
    room = _box_room()
    cube = o3d.geometry.TriangleMesh.create_box(0.4, 0.4, 0.4).translate([-0.2, -0.2, 1.0])  # z 1.0 .. 1.4
    scene = room + cube
    cam = Pinhole(100.0, 100.0, 63.5, 47.5, 128, 96)
    views = Views(np.eye(4)[None], cam, depth_max=10.0)  # at the centre, looking at the +z wall
    points = np.array([
        [1.0, 0.5, 2.0],  # front wall, in view
        [0.0, 0.0, 2.0],  # front wall behind the cube
        [0.0, 0.0, -2.0],  # back wall: behind the camera
        [1.9, 0.0, 2.0],  # front wall, outside the image (u > width)
        [0.1, 0.05, 1.0],  # the cube's face towards the camera
    ])
    np.testing.assert_array_equal(seen_points(points, scene, views), [True, False, False, False, True])
    near = Views(np.eye(4)[None], cam, depth_max=1.5)
    np.testing.assert_array_equal(seen_points(points, scene, near), [False, False, False, False, True])


def test_recall_over_the_seen_surface_only():
    room = _box_room()
    cam = Pinhole(100.0, 100.0, 63.5, 47.5, 128, 96)
    views = Views(np.eye(4)[None], cam, depth_max=10.0)
    # the estimate is exactly what the camera saw of the front wall
    u, v = np.meshgrid(np.linspace(0, 127, 128), np.linspace(0, 95, 96))
    seen_wall = np.stack([(u - cam.cx) / cam.fx * 2.0, (v - cam.cy) / cam.fy * 2.0, np.full(u.shape, 2.0)], -1)
    estimate = seen_wall.reshape(-1, 3)
    whole = reconstruction_metrics(estimate, room, threshold=0.05, n_samples=30_000, crop_margin=10.0)
    seen = reconstruction_metrics(estimate, room, threshold=0.05, n_samples=30_000, views=views)
    assert whole.recall < 0.15  # one view of one wall: a small part of the room
    assert seen.recall > 0.95 and seen.precision == 1.0


def test_a_voxel_needs_min_observations_depth_maps():
    wall = np.full((120, 160), 2.0, np.float32)
    counts = {}
    for needed in (1, 2):
        tsdf = TSDFMap(voxel_size=0.05, depth_max=5.0, min_observations=needed)
        tsdf.integrate(wall, None, K, np.eye(4))
        once = len(tsdf.extract_mesh().vertices)
        tsdf.integrate(wall, None, K, np.eye(4))
        counts[needed] = (once, len(tsdf.extract_mesh().vertices))
    assert counts[1][0] > 0 and counts[1][0] == counts[1][1]  # one map suffices, a second adds no surface
    assert counts[2] == (0, counts[1][0])  # nothing until a second map saw it
    with pytest.raises(SlamPriorError, match="min_observations"):
        TSDFMap(min_observations=0)
