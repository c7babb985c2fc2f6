"""Synthetic world: geometry, photometric consistency, cameras, trajectories and determinism."""

import cv2
import numpy as np
import open3d as o3d
import pytest

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError
from slam_prior.synthetic import CLASS_IDS, CLASS_NAMES, make_sequence
from slam_prior.synthetic.textures import Texture, TextureAtlas, fractal_noise

SMALL = {"width": 240, "height": 96}


@pytest.fixture(scope="module")
def driving():
    return make_sequence("driving", frames=12, seed=5, noise_sigma=0.0, fog_density=0.0, **SMALL)


@pytest.fixture(scope="module")
def indoor():
    return make_sequence("indoor", frames=12, seed=5, noise_sigma=0.0, **SMALL)


def normals_from_depth(depth: np.ndarray, intrinsics: Pinhole) -> tuple[np.ndarray, np.ndarray]:
    """Normals from central differences of the back-projected depth, oriented to the camera; valid mask."""
    points = intrinsics.unproject_depth(depth)
    du = points[1:-1, 2:] - points[1:-1, :-2]
    dv = points[2:, 1:-1] - points[:-2, 1:-1]
    n = np.cross(du, dv)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    flip = (n * points[1:-1, 1:-1]).sum(-1) > 0
    n[flip] *= -1
    valid = np.ones(depth.shape, bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            valid[1:-1, 1:-1] &= np.roll(np.roll(depth > 0, dy, 0), dx, 1)[1:-1, 1:-1]
    out = np.zeros(points.shape)
    out[1:-1, 1:-1] = n
    return out, valid


def planar_interior(normal: np.ndarray) -> np.ndarray:
    """Pixels whose 3×3 neighbours all carry the same rendered normal (inside one flat face)."""
    same = np.ones(normal.shape[:2], bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            shifted = np.roll(np.roll(normal, dy, 0), dx, 1)
            same &= np.abs(shifted - normal).max(-1) < 1e-4
    same[[0, -1], :] = False
    same[:, [0, -1]] = False
    return same & (np.abs(normal).sum(-1) > 0)


@pytest.mark.parametrize("name", ["driving", "indoor"])
def test_rendered_normals_match_normals_of_rendered_depth(name, request):
    seq = request.getfixturevalue(name)
    angles = []
    for i in (0, 6):
        frame = seq[i]
        from_depth, valid = normals_from_depth(frame.gt_depth, frame.intrinsics)
        mask = valid & planar_interior(frame.gt_normal)
        cos = np.clip((from_depth[mask] * frame.gt_normal[mask]).sum(-1), -1, 1)
        angles.append(np.degrees(np.arccos(cos)))
    angles = np.concatenate(angles)
    assert len(angles) > 2000
    # measured: median 0.004° (driving) / 0.007° (indoor), 90 % quantile 0.021° / 0.022°
    assert np.median(angles) < 0.02
    assert np.quantile(angles, 0.9) < 0.05


@pytest.mark.parametrize("name", ["driving", "indoor"])
def test_normals_are_unit_and_face_the_camera(name, request):
    frame = request.getfixturevalue(name)[3]
    hit = frame.gt_depth > 0
    norms = np.linalg.norm(frame.gt_normal, axis=-1)
    np.testing.assert_allclose(norms[hit], 1.0, atol=1e-4)
    assert np.all(norms[~hit] == 0)
    rays = frame.intrinsics.rays()
    assert np.all((frame.gt_normal[hit] * rays[hit]).sum(-1) < 1e-6)


def _reprojection_error(seq, i: int, j: int, shift=(0.0, 0.0, 0.0)):
    """Mean |I_i − I_j(warp)| over textured, mutually visible pixels, warping with GT depth and pose."""
    a, b = seq[i], seq[j]
    K = a.intrinsics
    points = K.unproject_depth(a.gt_depth).reshape(-1, 3)
    T_ba = np.linalg.inv(b.gt_pose) @ a.gt_pose
    T_ba[:3, 3] += np.asarray(shift)
    in_b = points @ T_ba[:3, :3].T + T_ba[:3, 3]
    uv, z = K.project(in_b)
    uv = uv.reshape(K.height, K.width, 2).astype(np.float32)
    z = z.reshape(K.height, K.width)
    warped = cv2.remap(b.rgb, uv[..., 0], uv[..., 1], cv2.INTER_LINEAR, borderValue=(0, 0, 0)).astype(float)
    depth_b = cv2.remap(b.gt_depth, uv[..., 0], uv[..., 1], cv2.INTER_NEAREST)
    grey = cv2.cvtColor(a.rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    gradient = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1))
    inside = (uv[..., 0] > 1) & (uv[..., 0] < K.width - 2) & (uv[..., 1] > 1) & (uv[..., 1] < K.height - 2)
    visible = inside & (a.gt_depth > 0) & (np.abs(depth_b - z) < 0.01 * z)
    textured = visible & (gradient > 40)
    error = np.abs(warped - a.rgb.astype(float)).mean(-1)
    return error[textured].mean(), textured.sum()


@pytest.mark.parametrize("name", ["driving", "indoor"])
def test_photometric_reprojection_with_ground_truth_is_small(name, request):
    seq = request.getfixturevalue(name)
    error, count = _reprojection_error(seq, 4, 5)
    assert count > 1000
    assert error < 6.0  # grey levels, on pixels with strong texture gradients
    wrong, _ = _reprojection_error(seq, 4, 5, shift=np.array([0.3, 0.0, 0.0]))
    assert wrong > 2 * error


def test_depth_unprojects_onto_the_ground_truth_mesh(driving):
    frame = driving[2]
    hit = frame.gt_depth > 0
    points = frame.intrinsics.unproject_depth(frame.gt_depth)[hit]
    world = points @ frame.gt_pose[:3, :3].T + frame.gt_pose[:3, 3]
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(driving.mesh))
    sample = world[:: max(1, len(world) // 3000)].astype(np.float32)
    distance = scene.compute_distance(o3d.core.Tensor(sample)).numpy()
    assert np.quantile(distance, 0.99) < 0.01


def test_intrinsics_and_image_size_are_honoured():
    seq = make_sequence("indoor", frames=2, seed=1, width=97, height=73, fx=300.0)
    frame = seq[1]
    assert frame.rgb.shape == (73, 97, 3) and frame.rgb.dtype == np.uint8
    assert frame.gt_depth.shape == (73, 97) and frame.gt_depth.dtype == np.float32
    assert frame.gt_normal.shape == (73, 97, 3) and frame.gt_semantic.dtype == np.uint8
    assert (seq.intrinsics.fx, seq.intrinsics.fy, seq.intrinsics.cx, seq.intrinsics.cy) == (300.0, 300.0, 48.0, 36.0)
    assert frame.intrinsics == seq.intrinsics
    # Same pose, twice the focal length: pixel (36 + 2j, 48 + 2k) of the tele view sees along the ray of
    # pixel (36 + j, 48 + k) of the wide view, so the z-depths agree there.
    tele = make_sequence("indoor", frames=2, seed=1, width=97, height=73, fx=600.0)[1]
    wide_crop = frame.gt_depth[18:55, 24:73]
    tele_sub = tele.gt_depth[::2, ::2]
    assert wide_crop.shape == tele_sub.shape
    relative = np.abs(wide_crop - tele_sub) / wide_crop
    assert np.quantile(relative, 0.97) < 1e-4


def test_same_seed_gives_identical_frames_and_other_seeds_differ():
    a = make_sequence("driving", frames=3, seed=11, width=64, height=32)
    b = make_sequence("driving", frames=3, seed=11, width=64, height=32)
    c = make_sequence("driving", frames=3, seed=12, width=64, height=32)
    fa, fb, fc = a[2], b[2], c[2]
    assert fa.rgb.tobytes() == fb.rgb.tobytes()
    assert fa.gt_depth.tobytes() == fb.gt_depth.tobytes()
    assert fa.gt_normal.tobytes() == fb.gt_normal.tobytes()
    np.testing.assert_array_equal(a.trajectory.poses, b.trajectory.poses)
    assert fa.rgb.tobytes() != fc.rgb.tobytes()


@pytest.mark.parametrize("seed", [0, 1])
def test_long_driving_sequence_is_a_closed_loop_of_800_m_at_road_speeds(seed):
    seq = make_sequence("driving", frames=900, seed=seed, width=64, height=32)
    traj = seq.trajectory
    assert traj.path_length() >= 800.0
    np.testing.assert_allclose(np.diff(traj.timestamps), 0.1)
    speed = np.linalg.norm(np.diff(traj.positions, axis=0), axis=1) * 10.0
    assert speed.min() > 4.5 and speed.max() < 15.5
    step = speed[-1] / 10.0
    assert np.linalg.norm(traj.positions[-1] - traj.positions[0]) < 2 * step + 1.0  # back where it started
    R = traj.rotations
    np.testing.assert_allclose(R.transpose(0, 2, 1) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    forward = R[:-1, :, 2]
    motion = np.diff(traj.positions, axis=0)
    motion /= np.linalg.norm(motion, axis=1, keepdims=True)
    assert np.median((forward * motion).sum(1)) > 0.99  # camera looks where the car goes
    assert np.abs(R[:, 2, 0]).max() < np.sin(np.radians(5))  # camera x axis stays near level (small roll)
    assert np.all(R[:, 2, 1] < -0.98)  # image y points down


def test_driving_frames_are_mostly_structure_with_named_classes(driving):
    frame = driving[0]
    assert (frame.gt_depth == 0).mean() < 0.15  # little sky
    present = set(np.unique(frame.gt_semantic).tolist())
    assert {CLASS_IDS["road"], CLASS_IDS["building"]} <= present
    assert present <= set(CLASS_NAMES)
    assert np.all((frame.gt_semantic == CLASS_IDS["sky"]) == (frame.gt_depth == 0))


def test_indoor_walk_is_handheld_at_walking_speed(indoor):
    traj = make_sequence("indoor", frames=90, seed=5, width=32, height=16).trajectory
    speed = np.linalg.norm(np.diff(traj.positions, axis=0), axis=1) * 30.0
    assert 0.1 < np.median(speed) < 1.5
    heights = traj.positions[:, 2]
    assert heights.min() > 1.0 and heights.max() < 2.0
    assert (indoor[0].gt_depth > 0).all()  # a closed room: every ray hits
    assert indoor[0].gt_depth.max() < 12.0


def test_mesh_is_world_geometry_with_colours(driving):
    mesh = driving.mesh
    assert isinstance(mesh, o3d.geometry.TriangleMesh)
    assert len(mesh.triangles) > 1000 and mesh.has_vertex_colors()
    lo, hi = mesh.get_min_bound(), mesh.get_max_bound()
    assert np.all(driving.trajectory.positions >= lo) and np.all(driving.trajectory.positions <= hi)


def test_laps_drive_the_same_loop_again_so_places_are_revisited_mid_run():
    one = make_sequence("driving", frames=900, seed=2, width=64, height=32)
    two = make_sequence("driving", frames=900, seed=2, width=64, height=32, laps=2)
    assert two.config["laps"] == 2 and "laps" not in one.config
    for seq, returns in ((one, False), (two, True)):
        p = seq.trajectory.positions
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
        half = arc[-1] / 2
        later, earlier = p[(arc > half + 30) & (arc < 2 * half - 30)], p[arc < half - 10]
        # the nearest position of the first half of the path to each of the second half: two laps drive over the
        # first lap again (lane wander only), one lap goes round the other side of the loop
        gap = np.linalg.norm(later[:, None] - earlier[None], axis=-1).min(axis=1)
        assert (gap.max() < 1.0) == returns and (gap.min() > 20.0) != returns
    with pytest.raises(SlamPriorError, match="laps"):
        make_sequence("indoor", frames=2, laps=2)
    with pytest.raises(SlamPriorError, match="laps"):
        make_sequence("driving", frames=2, laps=0)


def test_bad_arguments_raise_clear_errors():
    with pytest.raises(SlamPriorError, match="unknown"):
        make_sequence("moon", frames=2)
    with pytest.raises(SlamPriorError, match="frames"):
        make_sequence("driving", frames=0)
    with pytest.raises(SlamPriorError, match="option"):
        make_sequence("driving", frames=2, colour="red")
    with pytest.raises(SlamPriorError, match="fx"):
        make_sequence("indoor", frames=2, fx=-5.0)


def test_atlas_bilinear_sampling_wraps_and_mip_maps():
    image = np.zeros((8, 8, 3), np.float32)
    image[..., 0] = np.arange(8)[None, :] / 8.0  # red ramps along u
    image[..., 1] = np.arange(8)[:, None] / 8.0  # green ramps along v
    atlas = TextureAtlas([Texture(image, size_u=0.8, size_v=0.8)])  # 0.1 m texels
    tex = np.zeros(3, np.int32)
    u = np.array([0.25, 0.25 + 0.8, 0.3], np.float32)  # texel centre 2, the same one tile later, halfway 2..3
    v = np.array([0.55, 0.55, 0.55], np.float32)
    out = atlas.sample(tex, u, v, np.full(3, 0.05, np.float32))
    np.testing.assert_allclose(out[:, 0], np.array([2, 2, 2.5]) / 8, atol=1 / 255)
    np.testing.assert_allclose(out[:, 1], 5 / 8, atol=1 / 255)
    far = atlas.sample(tex[:1], u[:1], v[:1], np.array([10.0], np.float32))  # coarsest level: 4×4 box means
    assert far[0, 0] == pytest.approx((image[:2, :2, 0].mean() + image[:2, 2:4, 0].mean()) / 2, abs=0.2)
    assert len(atlas.texels) == 8 * 8 + 4 * 4
    # At the tile seam (just below 0 and exactly at the tile size) the sample blends the last and first
    # texels (red 7/8 and 0) instead of reading past the tile.
    seam = atlas.sample(np.zeros(3, np.int32), np.array([-1e-7, 0.8, 0.05], np.float32),
                        np.array([-1e-7, 0.8, 0.05], np.float32), np.full(3, 0.05, np.float32))
    np.testing.assert_allclose(seam[:, 0], [3.5 / 8, 3.5 / 8, 0.0], atol=1 / 255)  # 0.05 m: centre of texel 0


def test_fractal_noise_is_normalised_and_tileable():
    noise = fractal_noise(np.random.default_rng(0), 64, 32, beta=2.0)
    assert noise.mean() == pytest.approx(0, abs=1e-9) and noise.std() == pytest.approx(1, abs=1e-9)
    inner = np.abs(np.diff(noise, axis=1)).mean()
    seam = np.abs(noise[:, 0] - noise[:, -1]).mean()  # across the tile border: as smooth as inside
    assert seam < 2 * inner


def ground_truth_flow(a, b) -> np.ndarray:
    """Optical flow (H×W×2 pixels) from frame a to frame b given by ground-truth depth and poses."""
    K = a.intrinsics
    points = K.unproject_depth(a.gt_depth).reshape(-1, 3)
    T_ba = np.linalg.inv(b.gt_pose) @ a.gt_pose
    uv, _ = K.project(points @ T_ba[:3, :3].T + T_ba[:3, 3])
    return uv.reshape(K.height, K.width, 2) - K.pixel_grid()


@pytest.mark.parametrize(("name", "bound"), [("driving", 1.5), ("indoor", 0.5)])
def test_dense_optical_flow_recovers_the_ground_truth_flow(name, bound, request):
    seq = request.getfixturevalue(name)
    a, b = seq[7], seq[8]
    grey = [cv2.cvtColor(f.rgb, cv2.COLOR_RGB2GRAY) for f in (a, b)]
    flow = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM).calc(grey[0], grey[1], None)
    truth = ground_truth_flow(a, b)
    hit = a.gt_depth > 0
    error = np.linalg.norm(flow - truth, axis=-1)[hit]
    assert np.median(np.linalg.norm(truth, axis=-1)[hit]) > 1.0  # the camera really moves
    assert np.median(error) < bound


def test_frames_are_byte_identical_across_processes():
    import hashlib
    import subprocess
    import sys

    code = ("import hashlib; from slam_prior.synthetic import make_sequence; "
            "f = make_sequence('driving', frames=2, seed=21, width=48, height=24)[1]; "
            "print(hashlib.sha256(f.rgb.tobytes() + f.gt_depth.tobytes() + f.gt_normal.tobytes()).hexdigest())")
    other = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                           env={"PYTHONHASHSEED": "123", "OMP_NUM_THREADS": "1", "PATH": ""}).stdout.strip()
    f = make_sequence("driving", frames=2, seed=21, width=48, height=24)[1]
    assert other == hashlib.sha256(f.rgb.tobytes() + f.gt_depth.tobytes() + f.gt_normal.tobytes()).hexdigest()


def test_sun_shadows_only_darken_and_leave_geometry_alone():
    options = {"frames": 3, "seed": 8, "width": 96, "height": 40, "noise_sigma": 0.0}
    plain = make_sequence("driving", **options)[2]
    shaded = make_sequence("driving", shadows=True, **options)[2]
    np.testing.assert_array_equal(shaded.gt_depth, plain.gt_depth)
    difference = plain.rgb.astype(int) - shaded.rgb.astype(int)
    assert difference.min() >= -1  # never brighter (rounding aside)
    assert (difference.max(-1) > 10).mean() > 0.05  # and really darker somewhere
    with pytest.raises(SlamPriorError, match="shadows"):
        make_sequence("indoor", frames=2, shadows=True)
