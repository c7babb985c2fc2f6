"""The road plane from flow and a relative pose (slam/ground.py), the ground prior in the BA, and metric scale
from the camera's height on the analytic street with no depth prior."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from slam_scene import Street, drive, frames

from slam_prior.camera import Pinhole, pixel_coordinates
from slam_prior.errors import SlamPriorError
from slam_prior.evaluation.trajectory import align
from slam_prior.priors import ground_truth_prior
from slam_prior.slam import SlamConfig, SlamSystem
from slam_prior.slam.ground import (
    GroundOptions,
    GroundPlane,
    GroundTracker,
    angle_between,
    estimate_ground,
    height_under_camera,
    plane_in_other_frame,
    road_profile,
    triangulate_inverse_depth,
)
from slam_prior.slam.keyframes import KeyframeBuffer
from slam_prior.types import DepthPrediction, Trajectory

FLOW_CAMERA = Pinhole(370.0, 370.0, 319.5, 95.5, 640, 192)


def _rotation(yaw: float, pitch: float) -> np.ndarray:
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    return np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]]) @ np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])


def _scene_flow(depth: np.ndarray, R: np.ndarray, t: np.ndarray, camera: Pinhole = FLOW_CAMERA) -> np.ndarray:
    """Exact flow a -> b of pixels with z-depth `depth` in frame a for X_b = R·X_a + t."""
    grid = pixel_coordinates(camera.height, camera.width)
    x = (grid[..., 0] - camera.cx) / camera.fx
    y = (grid[..., 1] - camera.cy) / camera.fy
    X = np.stack([x * depth, y * depth, depth], -1) @ R.T + t
    u = camera.fx * X[..., 0] / X[..., 2] + camera.cx
    v = camera.fy * X[..., 1] / X[..., 2] + camera.cy
    return np.stack([u, v], -1) - grid


def _road_depth(normal: np.ndarray, height: float, camera: Pinhole = FLOW_CAMERA) -> np.ndarray:
    """z-depth of the plane normal·X = height (inf where the ray misses it)."""
    grid = pixel_coordinates(camera.height, camera.width)
    rays = np.stack([(grid[..., 0] - camera.cx) / camera.fx, (grid[..., 1] - camera.cy) / camera.fy,
                     np.ones(grid.shape[:2])], -1)
    along = rays @ normal
    return np.where(along > 1e-6, height / np.maximum(along, 1e-6), np.inf)


MOTION = (_rotation(0.01, 0.002), np.array([0.03, 0.01, -1.2]))  # X_b = R·X_a + t: 1.2 m forward, a slight turn
TILTED = np.array([0.0, np.cos(np.radians(4.0)), np.sin(np.radians(4.0))])  # a road 4° off the camera's axis


def _estimate(depth, noise=0.0, options=None, expected=None):
    R, t = MOTION
    flow = _scene_flow(depth, R, t)
    flow += np.random.default_rng(0).normal(0.0, noise, flow.shape)
    error = np.where(np.isfinite(flow).all(-1), 0.0, np.inf)
    return estimate_ground(np.nan_to_num(flow, nan=0.0, posinf=0.0, neginf=0.0), error, FLOW_CAMERA, R, t,
                           options or GroundOptions(), expected)


def test_triangulation_is_exact_without_noise():
    R, t = MOTION
    depth = _road_depth(TILTED, 1.65)
    flow = _scene_flow(depth, R, t)
    grid = pixel_coordinates(192, 640)
    rows = slice(120, 190, 7)
    uv = grid[rows].reshape(-1, 2)
    rays = np.concatenate([(uv - [FLOW_CAMERA.cx, FLOW_CAMERA.cy]) / FLOW_CAMERA.fx, np.ones((len(uv), 1))], 1)
    rho, _, ok = triangulate_inverse_depth(rays, uv + flow[rows].reshape(-1, 2), R, t, 0.5, FLOW_CAMERA)
    assert ok.all()
    np.testing.assert_allclose(rho, 1.0 / depth[rows].reshape(-1), rtol=1e-9)


def test_a_tilted_road_is_recovered_from_noisy_flow():
    plane = _estimate(_road_depth(TILTED, 1.65), noise=0.2)
    assert plane is not None
    assert angle_between(plane.normal, TILTED) < 0.5
    assert plane.height == pytest.approx(1.65, rel=0.01)
    assert plane.share > 0.9


def test_cars_filling_the_lower_image_are_not_the_road():
    depth = _road_depth(TILTED, 1.65)
    grid = pixel_coordinates(192, 640)
    car = (grid[..., 0] > 60) & (grid[..., 0] < 600) & (depth > 4.0)  # the side of a car 4 m ahead, 540 px wide
    depth = np.where(car, 4.0, depth)
    plane = _estimate(depth)
    assert plane is None or angle_between(plane.normal, TILTED) < 1.0


def test_what_stands_near_the_horizon_does_not_lift_the_plane():
    level = np.array([0.0, 1.0, 0.0])
    depth = _road_depth(level, 1.65)
    band = (pixel_coordinates(192, 640)[..., 1] >= 114) & (pixel_coordinates(192, 640)[..., 1] < 126)
    assert (depth[band] > 12 * 1.65).all()  # the band lies beyond max_depth camera heights
    depth = np.where(band, 0.9 * depth, depth)  # parked cars and facades 10 % in front of the far road
    everything = _estimate(depth, noise=0.1, options=GroundOptions(max_depth=0.0))
    near = _estimate(depth, noise=0.1)
    # measured: 1.6651 with the band's inliers, 1.6500 without them
    assert everything.height > 1.65 * 1.005
    assert near.height == pytest.approx(1.65, rel=1e-3)
    assert not near.inliers[band].any() and everything.inliers[band].any()


def test_no_ground_gives_no_plane_and_a_sudden_tilt_is_refused():
    wall = np.full((192, 640), 6.0)  # the lower image sees a wall
    assert _estimate(wall) is None
    level = np.array([0.0, 1.0, 0.0])
    assert _estimate(_road_depth(TILTED, 1.65), expected=level) is not None  # 4°: within the 6° bound
    steep = np.array([0.0, np.cos(np.radians(12.0)), np.sin(np.radians(12.0))])
    assert _estimate(_road_depth(steep, 1.65), expected=level) is None


def test_a_plane_seen_from_the_other_frame():
    R, t = MOTION
    from slam_prior.slam.ground import GroundPlane

    plane = GroundPlane(TILTED, 1.65, np.zeros((2, 2), bool), 1.0)
    other = plane_in_other_frame(plane, R, t)
    point_a = np.array([0.7, 0.0, 20.0])
    point_a[1] = (1.65 - TILTED[0] * point_a[0] - TILTED[2] * point_a[2]) / TILTED[1]  # on the plane
    point_b = R @ point_a + t
    assert other.normal @ point_b == pytest.approx(other.height, abs=1e-12)


def test_the_ground_and_depth_priors_are_one_log_residual_in_the_ba():
    buffer = KeyframeBuffer(2, 3, capacity=1)
    buffer.count = 1
    rng = np.random.default_rng(0)
    buffer.prior[0], buffer.alpha[0] = torch.from_numpy(rng.uniform(0.1, 1, (2, 3))), torch.tensor(
        [[1.0, 0, 2], [0, 3, 0]])
    buffer.ground[0], buffer.ground_alpha[0] = torch.from_numpy(rng.uniform(0.1, 1, (2, 3))), torch.tensor(
        [[0.5, 0, 0], [4, 1, 0]])
    prior, alpha = buffer.priors(torch.tensor([0]))
    for d in (0.2, 0.7, 1.3):  # the two terms differ from the merged one by a constant in log d
        two = buffer.alpha[0] * (math.log(d) - buffer.prior[0].log()) ** 2 + \
            buffer.ground_alpha[0] * (math.log(d) - buffer.ground[0].log()) ** 2
        one = alpha[0] * (math.log(d) - prior[0].clamp(min=1e-12).log()) ** 2
        if d == 0.2:
            offset = two - one
        torch.testing.assert_close(torch.where(alpha[0] > 0, two - one, 0.0), torch.where(alpha[0] > 0, offset, 0.0))
    torch.testing.assert_close(alpha[0], buffer.alpha[0] + buffer.ground_alpha[0])
    assert alpha[0, 0, 1] == 0 and prior[0, 0, 1] == 0
    assert buffer.constrains_scale(0, 0)


def test_a_depth_prior_that_disagrees_with_the_road_loses_weight():
    tracker = GroundTracker(1.5, GroundOptions(), FLOW_CAMERA, FLOW_CAMERA.resize(80, 24))
    assert tracker.prior_trust() == 1.0  # nothing measured yet
    road = np.zeros((24, 80))
    road[16:] = np.linspace(0.2, 0.6, 8)[:, None]
    tracker.record_prior_error(road, np.where(road > 0, 0.0, 0.5))  # no overlap with the road: nothing recorded
    tracker.record_prior_error(road, np.where(road > 0, road / 1.25, 0.0))  # the road 25 % too far
    assert tracker.prior_trust() == pytest.approx(1 / (1 + (math.log(1.25) / 0.05) ** 2))
    for _ in range(2):
        tracker.record_prior_error(road, road * 1.01)
    assert tracker.prior_trust() == pytest.approx(1 / (1 + (math.log(1.01) / 0.05) ** 2))  # the median of 3
    scattered = GroundTracker(1.5, GroundOptions(), FLOW_CAMERA, FLOW_CAMERA.resize(80, 24))
    for ratio in (1.05, 1 / 1.05, 1.02, 1 / 1.02, 1.0):  # errs from frame to frame, not on average: kept
        scattered.record_prior_error(road, road / ratio)
    assert scattered.prior_trust() == pytest.approx(1.0)
    buffer = KeyframeBuffer(24, 80, capacity=1)
    buffer.append(0, 0.0, 0, None, torch.tensor([0.0, 0, 0, 0, 0, 0, 1]), torch.ones(24, 80), torch.ones(24, 80),
                  torch.full((24, 80), 2.0))
    buffer.prior_trust = 0.25
    assert torch.equal(buffer.priors(torch.tensor([0]))[1], torch.full((1, 24, 80), 0.5))


def test_the_baselines_weigh_what_the_road_distrusts_of_a_depth_prior():
    buffer = KeyframeBuffer(4, 6, capacity=4)
    pose = torch.tensor([0.0, 0, 0, 0, 0, 0, 1])
    buffer.append(0, 0.0, 0, None, pose, torch.ones(4, 6))  # no depth prior
    buffer.append(1, 0.1, 0, None, pose, torch.ones(4, 6))
    buffer.append(2, 0.2, 0, None, pose, torch.ones(4, 6), torch.ones(4, 6), torch.ones(4, 6))
    buffer.baselines = [(0, 1, 1.5), (1, 2, 2.0)]
    buffer.prior_trust = 0.25
    monocular = buffer.baseline_constraints(1000.0, 0, 1)  # keyframes without a prior: the full weight
    assert monocular.weight == 1000.0 and monocular.ii.tolist() == [0] and monocular.length.tolist() == [1.5]
    with_prior = buffer.baseline_constraints(1000.0, 1, 2)
    assert with_prior.weight == pytest.approx(750.0)
    assert (with_prior.ii.tolist(), with_prior.jj.tolist(), with_prior.length.tolist()) == ([0], [1], [2.0])
    buffer.prior_trust = 1.0  # a prior the road found unbiased already holds the scale
    assert buffer.baseline_constraints(1000.0, 1, 2) is None
    assert buffer.baseline_constraints(1000.0, 0, 1).weight == 1000.0
    buffer.baselines = []
    assert buffer.baseline_constraints(1000.0, 0, 1) is None


def test_a_prior_with_a_scale_bias_yields_to_the_road():
    poses = drive(40)
    frame_list = frames(Street(seed=3), poses)

    def scale(tolerance):
        system = SlamSystem(SlamConfig(camera_height=1.5, ground=GroundOptions(prior_tolerance=tolerance)))
        for frame in frame_list:  # a prior that puts everything 25 % too far
            system.track(frame, DepthPrediction(depth=1.25 * ground_truth_prior(frame).depth))
        result = system.terminate()
        estimate = result.trajectory.relative_to_first()
        truth = Trajectory(estimate.timestamps, poses).relative_to_first()
        return align(truth, estimate, "sim3")[1].scale, result.stats["ground"]["prior_weight_factor"]

    # measured (AMD EPYC, AVX2): 0.993 with the prior's weight cut to 0.05 by the road, 0.924 at full weight
    with_trust, trust = scale(GroundOptions().prior_tolerance)
    assert with_trust == pytest.approx(1.0, abs=0.03) and trust < 0.1
    assert abs(scale(0.0)[0] - 1.0) > 0.05


def test_camera_height_is_checked():
    for bad in (0.0, -1.65, float("nan"), float("inf"), 10.5, "1.65"):
        with pytest.raises(SlamPriorError, match="camera height"):
            SlamConfig(camera_height=bad)
    for bad in (-1.0, float("nan")):
        with pytest.raises(SlamPriorError, match="keyframe_baseline"):
            GroundOptions(keyframe_baseline=bad)


def _run(camera_height):
    poses = drive(40)
    frame_list = frames(Street(seed=3), poses)
    system = SlamSystem(SlamConfig(camera_height=camera_height))
    roads = []
    for frame in frame_list:
        system.track(frame)
        roads += system.take_new_road()  # what the live view shows
    assert system.take_new_road() == []
    result = system.terminate()
    roads += system.take_new_road()  # the last pair's plane, fitted beside the tracking, is taken at the end
    estimate = result.trajectory.relative_to_first()
    truth = Trajectory(estimate.timestamps, poses).relative_to_first()
    result.stats["roads"] = roads
    return align(truth, estimate, "sim3")[1].scale, result.stats


def test_a_run_that_sees_no_road_warns_once_and_tracks_as_without_the_height(caplog):
    from slam_scene import pose

    poses = np.stack([pose(0.0, 0.8 * k, pitch=0.6) for k in range(14)])  # looking up: walls, no road
    frame_list = frames(Street(seed=5), poses)

    def run(camera_height):
        system = SlamSystem(SlamConfig(camera_height=camera_height, run_global_ba=False))
        for frame in frame_list:
            system.track(frame, ground_truth_prior(frame))
        return system.terminate()

    caplog.set_level("WARNING", logger="slam_prior.slam.system")
    with_height = run(1.5)
    warnings = [r.getMessage() for r in caplog.records if "road plane was found in only" in r.getMessage()]
    assert len(warnings) == 1 and "0 of" in warnings[0]
    assert with_height.stats["ground"]["keyframes_with_ground"] == 0
    np.testing.assert_array_equal(with_height.trajectory.poses, run(None).trajectory.poses)


def test_the_camera_height_makes_a_monocular_run_metric():
    scale_without, _ = _run(None)
    scale, stats = _run(1.5)  # the street's ground lies 1.5 m below the camera
    assert abs(scale_without - 1.0) > 0.3  # monocular: the scale is whatever the start made it
    # measured 1.025 (Intel Xeon, AMX; 1.029 without the baseline residuals): the road depths come out at 1.5 m,
    # the translations a few per cent short
    assert scale == pytest.approx(1.0, abs=0.05)
    ground = stats["ground"]
    assert ground["share"] > 0.5
    assert ground["median_height"] == pytest.approx(1.5, rel=0.02)
    roads = stats["roads"]  # the road pixels of every accepted plane, once, each below the horizon
    assert len(roads) == stats["ground_planes"] == ground["keyframes_with_ground"]
    assert [index for index, _ in roads] == sorted(int(k) for k in ground["heights"])
    for _, road in roads:
        assert road.any() and not road[: road.shape[0] // 2].any()
    again, stats_again = _run(1.5)  # the planes are fitted on a thread beside the tracking: the same run again
    assert again == scale and stats_again["ground"]["heights"] == ground["heights"]


def test_on_a_road_rising_ahead_the_monocular_scale_comes_from_the_road_under_the_camera():
    """The street rises from 6 m on into a vertical curve (4 % more slope every 10 m), the car on it: the planes
    fitted ahead put the camera too high above the road; carried along the curve to the road under the camera,
    they give the metric scale."""
    from slam_scene import drive_over

    street = Street(seed=3, rise=(6.0, 0.004))
    poses = drive_over(street, 28)
    frame_list = frames(street, poses)

    def scale(ground):
        system = SlamSystem(SlamConfig(camera_height=1.5, ground=ground))
        for frame in frame_list:
            system.track(frame)
        estimate = system.terminate().trajectory.relative_to_first()
        return align(Trajectory(estimate.timestamps, poses).relative_to_first(), estimate, "sim3")[1].scale

    # measured 1.014 and 1.139 (AMD EPYC Zen 5, AVX-512)
    assert scale(GroundOptions()) == pytest.approx(1.0, abs=0.04)
    assert scale(GroundOptions(road_profile=False)) > 1.08  # the planes' own heights: the trajectory too short


def test_keyframes_of_a_metric_monocular_run_lie_within_the_road_baseline():
    """Once the road has set the scale, a frame farther than `keyframe_baseline` camera heights from the last
    keyframe becomes one: at 0.8 m a frame and 0.6 m allowed, every frame (the flow rule alone waits for 2-3)."""
    poses = drive(24)
    ground = GroundOptions(keyframe_baseline=0.4)
    system = SlamSystem(SlamConfig(camera_height=1.5, ground=ground, run_global_ba=False))
    for frame in frames(Street(seed=3), poses):
        system.track(frame)
    result = system.terminate()
    first_plane = list(result.keyframe_indices).index(min(int(k) for k in result.stats["ground"]["heights"]))
    metric = result.keyframe_indices[first_plane + ground.lag + 2:]  # made after the first plane's rescale
    assert len(metric) >= 5
    assert (np.diff(metric) == 1).all()


def test_the_ground_height_plot(tmp_path):
    import cv2

    from slam_prior.evaluation.plots import plot_ground_heights

    ground = {"camera_height": 1.65, "keyframes_with_ground": 3, "share": 0.75,
              "heights": {"2": 1.64, "5": 1.66, "9": 1.65}}
    path = plot_ground_heights(ground, tmp_path / "ground_height.png")
    image = cv2.imread(str(path))
    assert image is not None and image.shape[0] > 200 and image.shape[1] > 500


def test_the_baseline_residual_jacobian_matches_finite_differences():
    from slam_prior.geometry import lie
    from slam_prior.slam.baseline import Baselines, linearise_baselines

    torch.manual_seed(0)
    poses = lie.retract(lie.identity(3), torch.randn(3, 6, dtype=torch.float64) * 0.5)
    pairs = Baselines(torch.tensor([0, 1]), torch.tensor([1, 2]), torch.tensor([0.7, 1.3], dtype=torch.float64), 1.0)
    r, J = linearise_baselines(poses, pairs)
    M = lie.matrix(poses)
    t01 = (M[1] @ lie.invert_matrix(M[:1])[0])[:3, 3]
    assert r[0] == pytest.approx((float(t01.norm()) - 0.7) / 0.7, rel=1e-12)
    eps = 1e-6
    for k, (a, b) in enumerate(((0, 1), (1, 2))):
        numeric = torch.zeros(12, dtype=torch.float64)
        for c in range(12):
            xi = torch.zeros(3, 6, dtype=torch.float64)
            xi[a if c < 6 else b, c % 6] = eps
            plus = linearise_baselines(lie.retract(poses, xi), pairs)[0][k]
            xi[a if c < 6 else b, c % 6] = -eps
            minus = linearise_baselines(lie.retract(poses, xi), pairs)[0][k]
            numeric[c] = (plus - minus) / (2 * eps)
        torch.testing.assert_close(J[k], numeric, atol=1e-8, rtol=0)
    assert pairs.select(1, 2).ii.tolist() == [0] and pairs.select(1, 2).jj.tolist() == [1]


def _curved_road(under: np.ndarray, height: float, kappa: float) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) and pixel mask (H, W) of FLOW_CAMERA's lower-image rays on a road whose depth below the
    camera along `under` is d(s) = height − κ·s²/2 at the distance s ahead (a vertical curve rising ahead for
    κ > 0), from 4 to 12 camera heights ahead."""
    forward = np.array([0.0, 0.0, 1.0]) - under[2] * under
    forward /= np.linalg.norm(forward)
    v, u = np.mgrid[int(FLOW_CAMERA.cy) + 10 : FLOW_CAMERA.height : 2, 0 : FLOW_CAMERA.width : 2]
    rays = FLOW_CAMERA.unproject(np.stack([u.ravel(), v.ravel()], 1).astype(np.float64), np.ones(u.size))
    z = height / (rays @ under)  # the ray's length per unit z: fixed point of z·(n·x) = d(z·(f·x))
    for _ in range(300):
        z = (height - kappa * (z * (rays @ forward)) ** 2 / 2) / (rays @ under)
    points = rays * z[:, None]
    s = points @ forward
    keep = (s > 4 * height) & (s < 12 * height) & (z > 0)
    mask = np.zeros((FLOW_CAMERA.height, FLOW_CAMERA.width), bool)
    mask[v.ravel()[keep], u.ravel()[keep]] = True
    return points[keep], mask


def _plane_through(points: np.ndarray, mask: np.ndarray) -> GroundPlane:
    """The least-squares plane n·X = h through the points, as the plane's inliers (mask) would give it."""
    m = np.linalg.lstsq(points, np.ones(len(points)), rcond=None)[0]  # m·X = 1
    return GroundPlane(m / np.linalg.norm(m), 1.0 / float(np.linalg.norm(m)), mask, 1.0)


def test_the_height_under_the_camera_follows_a_vertical_curve():
    """A road rising into a vertical curve ahead: the plane through what the camera sees of it puts the camera
    far too high; carried along the curve to the road under the camera (its normal known), the height is right."""
    under = np.array([0.0, np.cos(np.radians(1.0)), np.sin(np.radians(1.0))])  # the camera pitched 1° down
    points, mask = _curved_road(under, 1.5, 0.004)  # 3° of slope 13 m ahead
    plane = _plane_through(points, mask)
    assert plane.height / 1.5 - 1 > 0.08  # the plane alone
    profile = road_profile(plane, FLOW_CAMERA)
    assert height_under_camera(profile, under, max_angle=6.0) == pytest.approx(1.5, rel=0.005)
    flat_points, flat_mask = _curved_road(under, 1.5, 0.0)
    flat = road_profile(_plane_through(flat_points, flat_mask), FLOW_CAMERA)
    assert height_under_camera(flat, flat.normal, 6.0) == flat.height  # the road under the camera is the plane's
    assert height_under_camera(flat, under, 6.0) == pytest.approx(1.5, rel=1e-6)
    assert height_under_camera(profile, None, 6.0) == plane.height  # nothing known of the road under the camera
    steep = np.array([0.0, np.cos(np.radians(12.0)), np.sin(np.radians(12.0))])
    assert height_under_camera(profile, steep, 6.0) == plane.height  # not one road: the plane's own height


def test_the_road_under_a_camera_comes_from_the_planes_that_saw_it():
    """The first plane's road lies ahead of its camera; a later camera standing on it takes that road's normal,
    turned into its own frame, as the road under it, and the run's mount normal from such cameras; the first plane,
    which had no road under its camera, is then carried along the curve with the mount normal."""
    ba_camera = FLOW_CAMERA.resize(80, 24)
    under = np.array([0.0, np.cos(np.radians(1.0)), np.sin(np.radians(1.0))])
    points, mask = _curved_road(under, 1.5, 0.004)
    plane = _plane_through(points, mask)
    tracker = GroundTracker(1.5, GroundOptions(), FLOW_CAMERA, ba_camera)
    identity, origin = np.eye(3), np.zeros(3)
    assert tracker.accept(0, plane, identity, origin, 0) is not None
    assert tracker.heights[0] == plane.height and tracker.unseen == {0} and tracker.mount_normal() is None
    assert tracker.metric_scale(0) == pytest.approx(1.5 / plane.height)
    tracker.place(0, identity, origin, 0)
    _, point, world_normal = tracker.roads[0]
    np.testing.assert_allclose(point, points.mean(0), rtol=0.02)  # the road seen ahead of camera 0, BA units
    tracker.place(0, identity, origin, 0, scale=2.0)  # as after the first plane rescaled the segment
    np.testing.assert_allclose(tracker.roads[1][1], 2 * point)
    del tracker.roads[1]
    pitched = _rotation(0.0, np.radians(2.0)).T  # R_cw of a camera on that road, pitched by it
    np.testing.assert_allclose(tracker.road_under(pitched, point, 0), pitched @ world_normal)
    assert tracker.road_under(pitched, point + [0.0, 0.0, 5.0], 0) is None  # 5 m on: beyond 3 camera heights
    assert tracker.road_under(pitched, point, 1) is None  # another segment's poses are not comparable
    assert tracker.accept(1, plane, pitched, point, 0) is not None
    assert tracker.unseen == {0}
    np.testing.assert_allclose(tracker.mount_normal(), pitched @ world_normal)
    changed = tracker.refreshed_heights()
    expected = height_under_camera(road_profile(plane, FLOW_CAMERA), pitched @ world_normal, 6.0)
    assert changed == {0: pytest.approx(expected / plane.height)} and tracker.heights[0] == pytest.approx(expected)
    assert tracker.refreshed_heights() == {}  # nothing new measured
    off = GroundTracker(1.5, GroundOptions(road_profile=False), FLOW_CAMERA, ba_camera)
    off.accept(0, plane, identity, origin, 0)
    off.place(0, identity, origin, 0)
    off.accept(1, plane, pitched, point, 0)
    assert off.heights == {0: plane.height, 1: plane.height} and off.mount_normal() is None and not off.unseen
