"""The road plane of a keyframe, from the optical flow to the next keyframe and the BA's relative pose, and the
inverse-depth prior that puts it at the camera's known height above the ground.

Why not from the BA depths: at the BA resolution only a few dozen of the lower image's pixels are matched on
a textureless road, and planes fitted to the BA depths tilt by ~20°. The flow at the flow resolution (4× the
BA's) is dense there; with the relative pose (R, t) of the pair, each flow vector triangulates its pixel's
inverse depth ρ (in the BA's units), and a plane n·X = h of the camera frame is linear in it: ρ = (n / h)·x for
the ray x = (x, y, 1) of the pixel. A RANSAC over three-point planes among the lower image's pixels, then a
least-squares refinement on the inliers, gives m = n / h; a plane passes when its normal is within
`max_tilt` of the camera's down axis (the first one) or within `max_change` of the previous keyframes'
ground normal in the world, when enough of the pixels agree and they spread across the image (a parked car,
a kerb or a wall is not the road). Frames: OpenCV camera (x right, y down, z forward); pixels at the flow
resolution.

The road a plane is fitted to lies 4-12 camera heights ahead, and where the slope changes there (a ramp rising
ahead) the plane carried back under the camera misses the road the car stands on. The height held is the
camera's above the road under it (`height_under_camera`): a vertical curve from there to the inliers, given
the road's normal under the camera, which the earlier planes whose road the camera now stands on measured
(`GroundTracker.road_under`), or for the first planes of a run the mount normal (their median in the camera:
a constant of a camera on a vehicle on its wheels).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from slam_prior.camera import Pinhole
from slam_prior.slam.plane_alignment import align_plane


@dataclass
class GroundOptions:
    """How road planes are found and weighted (the camera height itself is `SlamConfig.camera_height`)."""

    alpha: float = 2.0  # weight of a ground pixel's log residual (log d − log d_ground)²
    top: float = 0.1  # ground pixels lie below the principal point by this share of the image height
    sample_step: int = 2  # flow pixels between the sampled pixels
    min_parallax: float = 0.5  # flow px: a pixel's flow must move this much off the rotation-only flow
    fb_max: float = 1.0  # flow px of forward-backward disagreement above which a pixel is not used
    iterations: int = 200  # RANSAC hypotheses (seeded: the same pixels give the same plane)
    scored_pixels: int = 800  # pixels the hypotheses are ranked on (the best is then refined on all)
    inlier_px: float = 0.75  # flow px: how far the plane may put an inlier from where its flow ends
    max_depth: float = 12.0  # camera heights: inliers farther along the plane are left out of its refinement, its
    # alignment and the BA (their inverse depth hardly tells the height, and near the horizon parked cars and
    # facades match the plane too: they put it 1 % too far below the camera on the synthetic drives); 0: all kept
    min_inlier_share: float = 0.4  # of the usable lower-image pixels
    min_width_share: float = 0.3  # the inliers' spread (5th to 95th percentile of u) as a share of the width
    max_tilt: float = 25.0  # degrees between the first plane's normal and the camera's down axis
    max_change: float = 6.0  # degrees between a plane's world normal and the running ground normal
    refinements: int = 1  # flows seeded by the last plane after the first one seeded by the BA
    keyframe_baseline: float = 1.1  # camera heights: once the scale is metric, a frame farther than this from the
    # last keyframe becomes one (a keyframe pair then spans 1.1-2 heights on the synthetic drives and KITTI: farther
    # apart, most pairs' road flow is lost and their planes fail, eval/results/ground_accuracy.md); 0: no bound
    baselines: bool = True  # also hold the pair's translation to the length the plane gives (slam/baseline.py)
    lag: int = 2  # keyframes a pair's plane waits for, so that the window BA has settled the pair's poses
    prior_tolerance: float = 0.05  # scale bias of the depth prior against the road (|median log| of the ratio of
    # their inverse depths over the last `prior_trust_planes` planes) at which the prior's weight halves; 0: kept
    prior_trust_planes: int = 20
    photometric: bool = True  # refine the last plane on the images through its homography (slam/plane_alignment.py)
    max_photometric_change: float = 0.15  # relative height change beyond which the photometric plane is not taken
    road_profile: bool = True  # hold the camera's height above the road under it, a vertical curve from there to
    # the road the plane saw ahead (`height_under_camera`), not the plane's own height: on the KITTI 01 head, where
    # a ramp rises ahead, the planes put the camera 4 % too high with the true poses (11 % over its first 17 frames),
    # the road under the camera 0.9 % (ground_accuracy.md)
    under_radius: float = 3.0  # camera heights: earlier planes whose road lies this close to a camera give the
    # road's normal under it

    def __post_init__(self) -> None:
        from slam_prior.errors import SlamPriorError

        if self.refinements < 1:
            raise SlamPriorError(f"ground refinements {self.refinements}: at least 1 (the first plane is lenient)")
        if not self.keyframe_baseline >= 0:
            raise SlamPriorError(f"ground keyframe_baseline {self.keyframe_baseline}: camera heights, 0 or more "
                                 "(0: no bound)")


@dataclass
class GroundPlane:
    """A road plane n·X = height in a camera frame (height in the BA's units) and the pixels that support it."""

    normal: np.ndarray  # (3,) unit, pointing from the camera to the ground
    height: float  # distance of the camera from the plane, in the BA's units
    inliers: np.ndarray  # (H, W) bool at the flow resolution
    share: float  # inliers among the usable lower-image pixels


def triangulate_inverse_depth(rays: np.ndarray, targets: np.ndarray, R: np.ndarray, t: np.ndarray,
                              min_parallax: float, camera: Pinhole) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse depths ρ (N,) in frame a of pixels with rays (N, 3) (z = 1) seen at `targets` (N, 2) pixels of
    frame b, for X_b = R·X_a + t: the least-squares ρ of u_b(p_z + t_z ρ) = p_x + t_x ρ (and v) with p = R·x.
    Also the pixels a unit of ρ moves each point by (so that an error in ρ becomes one in pixels), and
    whether each is usable: ρ > 0 and a parallax (the flow's shift off the rotation-only flow) of at least
    `min_parallax` pixels."""
    p = rays @ R.T
    u = (targets[:, 0] - camera.cx) / camera.fx
    v = (targets[:, 1] - camera.cy) / camera.fy
    a = np.stack([u * t[2] - t[0], v * t[2] - t[1]], axis=1)
    b = np.stack([p[:, 0] - u * p[:, 2], p[:, 1] - v * p[:, 2]], axis=1)
    # an equation's error is one in pixels once divided by the point's depth ratio z_b / z_a = p_z + t_z·ρ:
    # solve with p_z first, then again with the ρ found
    depth_ratio = np.abs(p[:, 2])
    for _ in range(2):
        scale = np.array([camera.fx, camera.fy]) / np.maximum(depth_ratio, 1e-9)[:, None]
        a_px, b_px = a * scale, b * scale
        norm = (a_px * a_px).sum(1)
        rho = np.where(norm > 0, (a_px * b_px).sum(1) / np.maximum(norm, 1e-18), 0.0)
        ahead = p[:, 2] + t[2] * rho  # > 0: in front of camera b
        depth_ratio = np.abs(ahead)
    pixels_per_rho = np.sqrt(norm)
    return rho, pixels_per_rho, (rho > 0) & (ahead > 0) & (pixels_per_rho * np.abs(rho) >= min_parallax)


def near(rays: np.ndarray, m: np.ndarray, max_depth: float) -> np.ndarray:
    """Which rays meet the plane ρ = m·x within `max_depth` camera heights (1 / |m|) of the camera (0: all)."""
    return rays @ m > np.linalg.norm(m) / max_depth if max_depth else np.ones(len(rays), bool)


def fit_plane(rays: np.ndarray, rho: np.ndarray, pixels_per_rho: np.ndarray, options: GroundOptions,
              reference: np.ndarray, bound: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """m (3,) with ρ ≈ m·x and the inlier mask (the plane within `inlier_px` of the flow), by RANSAC over
    three-point planes whose normal lies within `bound` degrees of `reference` (a facade or a car side may
    have more pixels than the road), then least squares weighted by each pixel's sensitivity on the inliers
    within `max_depth`."""
    rng = np.random.default_rng(seed)
    n = len(rho)
    picks = rng.integers(0, n, size=(options.iterations, 3))
    picks = picks[(picks[:, 0] != picks[:, 1]) & (picks[:, 0] != picks[:, 2]) & (picks[:, 1] != picks[:, 2])]
    systems, values = rays[picks], rho[picks]
    solvable = np.abs(np.linalg.det(systems)) > 1e-12
    hypotheses = np.linalg.solve(systems[solvable], values[solvable][..., None])[..., 0]  # (M, 3)
    norms = np.linalg.norm(hypotheses, axis=1)
    cosine = hypotheses @ reference / np.maximum(norms, 1e-12)
    hypotheses = hypotheses[cosine >= math.cos(math.radians(bound))]
    scored = rng.permutation(n)[: options.scored_pixels]  # hypotheses are ranked on a subset
    errors = pixels_per_rho[scored] * np.abs(hypotheses @ rays[scored].T - rho[scored])  # (M, S) pixels
    counts = (errors < options.inlier_px).sum(1)
    if not len(counts):
        return np.zeros(3), np.zeros(n, bool)
    m = hypotheses[int(np.argmax(counts))]
    best = pixels_per_rho * np.abs(rays @ m - rho) < options.inlier_px
    best_count = int(best.sum())
    if best_count < 3:
        return np.zeros(3), best
    for _ in range(2):  # refine on the near inliers: errors in pixels
        use = best & near(rays, m, options.max_depth)
        if use.sum() < 3:
            break
        w = pixels_per_rho[use]
        m = np.linalg.lstsq(rays[use] * w[:, None], rho[use] * w, rcond=None)[0]
        best = pixels_per_rho * np.abs(rays @ m - rho) < options.inlier_px
    return m, best


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Degrees between two vectors."""
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def ground_rows(camera: Pinhole, options: GroundOptions) -> int:
    """The first image row where ground pixels are looked for."""
    return min(camera.height - 1, max(0, int(camera.cy + options.top * camera.height)))


def estimate_ground(flow: np.ndarray, backward_error: np.ndarray, camera: Pinhole, R: np.ndarray, t: np.ndarray,
                    options: GroundOptions, expected_normal: np.ndarray | None) -> GroundPlane | None:
    """The road plane in frame a from the flow a -> b (H, W, 2 at the resolution of `camera`), its
    forward-backward error (H, W), and X_b = R·X_a + t; `expected_normal`: the ground normal in frame a that
    the previous keyframes give (None: the first plane, checked against the camera's down axis). None when
    no plane passes."""
    H, W = flow.shape[:2]
    step = options.sample_step
    v, u = np.mgrid[ground_rows(camera, options):H:step, 0:W:step]  # the sampled pixels of the lower image
    sampled_flow = flow[v, u]
    good = (backward_error[v, u] < options.fb_max) & np.isfinite(sampled_flow).all(-1)
    if good.sum() < 30:
        return None
    uv = np.stack([u[good], v[good]], 1).astype(np.float64)
    rays = camera.unproject(uv, np.ones(len(uv)))  # z = 1
    rho, pixels_per_rho, ok = triangulate_inverse_depth(rays, uv + sampled_flow[good], R, t, options.min_parallax,
                                                        camera)
    if ok.sum() < 30:
        return None
    reference, bound = (np.array([0.0, 1.0, 0.0]), options.max_tilt) if expected_normal is None else \
        (expected_normal, options.max_change)
    m, inliers = fit_plane(rays[ok], rho[ok], pixels_per_rho[ok], options, reference, bound)
    norm = float(np.linalg.norm(m))
    if not norm > 0:
        return None
    close = near(rays[ok], m, options.max_depth)  # the pixels that set the plane: its checks count those
    share = float((inliers & close).sum() / max(close.sum(), 1))
    if share < options.min_inlier_share:
        return None
    normal = m / norm
    if angle_between(normal, reference) > bound:  # the refinement may still turn it
        return None
    u_in = uv[ok][inliers & close][:, 0]
    if len(u_in) < 3 or np.percentile(u_in, 95) - np.percentile(u_in, 5) < options.min_width_share * W:
        return None
    mask = np.zeros((H, W), bool)
    at = uv[ok][inliers & close].astype(np.int64)
    mask[at[:, 1], at[:, 0]] = True
    return GroundPlane(normal, 1.0 / norm, mask, share)


def ground_inverse_depth(plane: GroundPlane, camera_height: float, ba_camera: Pinhole, inliers_ba: np.ndarray
                         ) -> np.ndarray:
    """Metric inverse depth (1/m) of the plane at the ground pixels of the BA grid (0 elsewhere): ρ = n·x / h."""
    rho = ba_camera.rays() @ plane.normal / camera_height
    return np.where(inliers_ba & (rho > 0), rho, 0.0)


def plane_seed(plane: GroundPlane, R: np.ndarray, t: np.ndarray, ba_camera: Pinhole, seed: np.ndarray) -> np.ndarray:
    """BA-resolution coordinates in frame b of frame a's pixels (h, w, 2): where the plane is in front of the
    camera, its point's projection (X_b = R·X_a + t); elsewhere `seed`. A flow seeded so finds the road's
    stretched motion that a seed from the sparse BA depths misses."""
    rays = ba_camera.rays()
    rho = rays @ plane.normal / plane.height
    X = rays @ R.T + t * rho[..., None]
    good = (rho > 0) & (X[..., 2] > 1e-6)
    z = np.where(good, X[..., 2], 1.0)
    coords = np.stack([ba_camera.fx * X[..., 0] / z + ba_camera.cx, ba_camera.fy * X[..., 1] / z + ba_camera.cy], -1)
    return np.where(good[..., None], coords, seed).astype(np.float32)


def plane_in_other_frame(plane: GroundPlane, R: np.ndarray, t: np.ndarray) -> GroundPlane:
    """The plane in frame b (X_b = R·X_a + t): n_b = R·n, h_b = h + n_b·t."""
    normal = R @ plane.normal
    return GroundPlane(normal, float(plane.height + normal @ t), plane.inliers, plane.share)


@dataclass
class RoadProfile:
    """What an accepted plane keeps: its normal and height (BA units at the fit), and where along the road its
    inliers lie, for `height_under_camera`; s: the inliers' distance ahead along the plane, in plane heights."""

    normal: np.ndarray  # (3,) camera frame
    height: float
    s_mean: float  # E[s]
    s_square: float  # E[s²]
    s_cov: float  # E[(s − E[s])·(s² − E[s²])]
    centre: np.ndarray  # (3,) mean inlier point in the camera frame, in plane heights


def forward_along(normal: np.ndarray) -> np.ndarray:
    """The camera's forward axis projected onto a plane with this normal, unit."""
    forward = np.array([0.0, 0.0, 1.0]) - normal[2] * normal
    return forward / np.linalg.norm(forward)


def road_profile(plane: GroundPlane, camera: Pinhole) -> RoadProfile:
    """The profile of a plane from its inlier pixels (`camera`: the resolution of `plane.inliers`)."""
    v, u = np.nonzero(plane.inliers)
    rays = camera.unproject(np.stack([u, v], 1).astype(np.float64), np.ones(len(u)))
    points = rays / (rays @ plane.normal)[:, None]  # on the plane, in plane heights
    s = points @ forward_along(plane.normal)
    s_square = float(np.mean(s * s))
    return RoadProfile(plane.normal, plane.height, float(np.mean(s)), s_square,
                       float(np.mean((s - s.mean()) * (s * s - s_square))), points.mean(0))


def height_under_camera(profile: RoadProfile, under: np.ndarray | None, max_angle: float) -> float:
    """The camera's height (the profile's units) above the road under it, whose normal in the camera frame is
    `under`, when the road between there and the inliers ahead is a vertical curve (a parabola d(s) = H − κs²/2
    of the depth d below the camera along `under`, at the distance s ahead; a road's vertical curves are
    parabolas, though one may start ahead of the camera or end before the inliers): the least-squares line
    d = A + B·s through the inliers has slope B = −κ·cov(s, s²)/(2·var s), and so
    H = A + κ/2·(E[s²] − E[s]·cov(s, s²)/var s). The moments weigh the inlier pixels alike, where the plane fit
    weighs the near ones more: on a curve the height comes out about a tenth of the correction past the truth.
    The plane's height where `under` is None, the inliers do not spread along the road, or the normals are more
    than `max_angle` degrees apart (not one road; the runs pass `GroundOptions.max_change`, the bound between a
    plane and the running ground normal)."""
    h = profile.height
    if under is None or angle_between(profile.normal, under) > max_angle:
        return h
    variance = profile.s_square - profile.s_mean ** 2
    if not variance > 1e-6 or not abs(profile.s_cov) > 1e-9:
        return h
    n = profile.normal
    along = float(n @ under)
    A = h / along  # in the profile's units
    B = -float(n @ forward_along(under)) / along
    kappa = -2.0 * B * variance / profile.s_cov / h  # 1 / the profile's units
    return A + kappa / 2.0 * h * h * (profile.s_square - profile.s_mean * profile.s_cov / variance)


ROADS_KEPT = 30  # recent planes searched for the road under a camera (it was seen 4-12 camera heights ahead)


class GroundTracker:
    """Per keyframe pair (a, a + 1) of a segment: the road plane of keyframe a from the working-resolution flow
    and the BA's relative pose, as an inverse-depth prior on a's ground pixels at the known camera height.

    The flow runs at the working resolution (the BA's flow resolution is half of it): on the KITTI 06 head with
    the ground-truth relative poses the half-resolution flow put the camera 1.85 m above the road, the working
    resolution 1.66 m (1.65 m measured by KITTI). Each plane is found three times: from the flow seeded by the
    BA (the sparse road depths make it miss the road's stretched motion, so only a lenient plane comes out),
    then twice from a flow seeded by the last plane's homography in both directions."""

    def __init__(self, camera_height: float, options: GroundOptions, camera: Pinhole, ba_camera: Pinhole,
                 source=None):
        import cv2

        from slam_prior.slam.correspondence import DisFlow, DisFlowOptions

        self.camera_height = camera_height
        self.options = options
        self.camera, self.ba_camera = camera, ba_camera
        stride = camera.width // ba_camera.width
        self.flow = DisFlow(DisFlowOptions(stride, 1, cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST))
        # the first, lenient plane comes from the BA's own (coarser) DIS flow where it has one: a quarter of the
        # pixels, and only the seed of the working-resolution flow that gives the plane. A DIS object of its own:
        # the fit may run beside the tracking (slam/system.py), and one DIS object is not to be shared by threads
        self.coarse = DisFlow(source.options) if isinstance(source, DisFlow) else None
        if self.coarse is not None:
            factor = self.coarse.factor
            self.coarse_camera = ba_camera.resize(ba_camera.width * factor, ba_camera.height * factor)
        self.features: dict[int, object] = {}  # keyframe -> working-resolution features, the last lag + 2 kept
        self.world_normals: list[np.ndarray] = []  # accepted ground normals in the world frame, latest last
        self.profiles: dict[int, RoadProfile] = {}  # keyframe -> its accepted plane's profile
        self.heights: dict[int, float] = {}  # keyframe -> its camera's height above the road under it (BA units)
        self.unseen: set[int] = set()  # keyframes whose road under the camera no earlier plane saw
        # (segment, world point, world normal) of the recent planes: where their inliers lie, BA units
        self.roads: deque[tuple[int, np.ndarray, np.ndarray]] = deque(maxlen=ROADS_KEPT)
        self.mount_samples: list[np.ndarray] = []  # the road's normal under a camera, in its frame
        self.scaled_segments: set[int] = set()
        self.prior_errors: list[float] = []  # per road plane: log of the road's over the depth prior's inverse depth

    def record_prior_error(self, ground: np.ndarray, prior: np.ndarray) -> None:
        """How far a keyframe's depth prior is from its road plane (inverse depths at the BA resolution, 0 where
        unknown)."""
        both = (ground > 0) & (prior > 0)
        if both.any():
            self.prior_errors.append(math.log(float(np.median(ground[both] / prior[both]))))

    def prior_trust(self) -> float:
        """The factor on the depth prior's weight: 1 / (1 + (e / prior_tolerance)²) for the prior's scale bias
        e = |median log ratio| over the last planes. A prior whose road is 25 % off (the shipped tiny-synth on the
        demo drive) bends the trajectory where the flow and the road would not; a prior whose scale errs from
        frame to frame but not on average (noisy-gt: σ 5 % a frame) keeps its weight: the BA averages that
        error over the keyframes, as it does the road planes' own scatter."""
        o = self.options
        if not o.prior_tolerance or not self.prior_errors:
            return 1.0
        error = abs(float(np.median(self.prior_errors[-o.prior_trust_planes:])))
        return 1.0 / (1.0 + (error / o.prior_tolerance) ** 2)

    def add_image(self, k: int, rgb: np.ndarray) -> None:
        self.features[k] = self.flow.features(rgb)
        for old in [j for j in self.features if j < k - 1 - self.options.lag]:
            del self.features[old]

    def expected_normal(self, R_cw: np.ndarray) -> np.ndarray | None:
        """The running ground normal (mean of the last accepted world normals) in a camera with rotation R_cw."""
        if not self.world_normals:
            return None
        mean = np.mean(self.world_normals[-5:], axis=0)
        return R_cw @ (mean / np.linalg.norm(mean))

    def fit(self, features_a, features_b, R: np.ndarray, t: np.ndarray, seed_ab: np.ndarray, seed_ba: np.ndarray,
            expected: np.ndarray | None, coarse_features: tuple | None = None) -> GroundPlane | None:
        """The plane of keyframe a (X_b = R·X_a + t) or None, from the working-resolution features of a pair
        (a, b) (`add_image`'s, taken from `features` while kept); seeds: BA-resolution coordinates a -> b,
        b -> a; expected: `expected_normal` in a (None: the first plane); coarse_features: the BA source's
        features of a and b. Reads nothing the tracking changes, so that it may run beside it."""
        o = self.options
        # the first plane only seeds the next flow: lenient bounds, the last plane passes the options' own
        lenient = GroundOptions(**{**o.__dict__, "min_inlier_share": o.min_inlier_share / 4,
                                   "min_width_share": o.min_width_share / 3, "max_change": 2 * o.max_change})
        first_row = ground_rows(self.camera, o)
        if self.coarse is not None and coarse_features is not None:
            coarse_row = ground_rows(self.coarse_camera, o)
            flow, error = self.coarse.dense_flow(*coarse_features, seed_ab, None, coarse_row)
            plane = estimate_ground(flow, error, self.coarse_camera, R, t, lenient, expected)
        else:
            flow, error = self.flow.dense_flow(features_a, features_b, seed_ab, None, first_row)
            plane = estimate_ground(flow, error, self.camera, R, t, lenient, expected)
        for _ in range(self.options.refinements):
            if plane is None:
                return None
            forward = plane_seed(plane, R, t, self.ba_camera, seed_ab)
            backward = plane_seed(plane_in_other_frame(plane, R, t), R.T, -R.T @ t, self.ba_camera, seed_ba)
            flow, error = self.flow.dense_flow(features_a, features_b, forward, backward, first_row)
            plane = estimate_ground(flow, error, self.camera, R, t, o, expected)
        if plane is not None and o.photometric:
            plane = self.aligned(plane, features_a.gray, features_b.gray, R, t, expected)
        return plane

    def aligned(self, plane: GroundPlane, gray_a: np.ndarray, gray_b: np.ndarray, R: np.ndarray, t: np.ndarray,
                expected: np.ndarray | None) -> GroundPlane:
        """The plane refined on the images of the pair (working resolution) over its inlier pixels; the flow's
        plane where the alignment turns it out of the normal's bound, moves the height by more than
        `max_photometric_change` or fits the images worse."""
        o = self.options
        v, u = np.nonzero(plane.inliers)
        result = align_plane(gray_a, gray_b, self.camera, R, t, plane.normal / plane.height, np.stack([u, v], 1))
        norm = float(np.linalg.norm(result.m))
        if not norm > 0 or not result.residual <= result.start_residual:
            return plane
        normal, height = result.m / norm, 1.0 / norm
        reference, bound = (np.array([0.0, 1.0, 0.0]), o.max_tilt) if expected is None else (expected, o.max_change)
        if angle_between(normal, reference) > bound or abs(height / plane.height - 1) > o.max_photometric_change:
            return plane
        return GroundPlane(normal, height, plane.inliers, plane.share)

    def road_under(self, R_cw: np.ndarray, centre: np.ndarray, segment: int) -> np.ndarray | None:
        """The road's normal under a camera (rotation R_cw, centre in the world, BA units) in its frame: the mean
        world normal of the recent planes of its segment whose inliers' mean point lies within `under_radius`
        camera heights of it (BA units taken for metres: the segment is metric once its first plane applied);
        None where none does."""
        o = self.options
        recent = [(point, normal) for seg, point, normal in self.roads if seg == segment] if o.road_profile else []
        if not recent:
            return None
        points = np.array([point for point, _ in recent])
        normals = np.array([normal for _, normal in recent])
        close = np.linalg.norm(points - centre, axis=1) < o.under_radius * self.camera_height
        if not close.any():
            return None
        mean = normals[close].mean(0)
        return R_cw @ (mean / np.linalg.norm(mean))

    def mount_normal(self) -> np.ndarray | None:
        """The road's normal under the camera in its frame as the run measured it so far (the per-axis median of
        `road_under`'s, normalised): a constant of a camera rigidly mounted on a vehicle on its wheels; None before
        any."""
        if not self.mount_samples:
            return None
        median = np.median(self.mount_samples, axis=0)
        return median / np.linalg.norm(median)

    def metric_scale(self, a: int) -> float:
        """Metres per BA unit that keyframe a's plane gives: the camera height over its height above the road."""
        return self.camera_height / self.heights[a]

    def accept(self, a: int, plane: GroundPlane, R_cw: np.ndarray, centre: np.ndarray, segment: int
               ) -> tuple[np.ndarray, np.ndarray] | None:
        """Keyframe a's ground prior (inverse depth 1/m, weight) at the BA resolution, its profile and camera
        height recorded (camera rotation R_cw, centre in the world and segment: the BA's now); None (nothing
        recorded) when no BA pixel is mostly road."""
        import cv2

        step = self.options.sample_step
        density = cv2.resize(plane.inliers.astype(np.float32), self.ba_camera.size, interpolation=cv2.INTER_AREA)
        ground = density * step * step >= 0.5  # half of a block's sampled pixels are inliers
        profile = road_profile(plane, self.camera)
        under = self.road_under(R_cw, centre, segment)
        height = height_under_camera(profile, self.mount_normal() if under is None else under, self.options.max_change)
        rho = ground_inverse_depth(plane, self.camera_height * (plane.height / height), self.ba_camera, ground)
        if not (rho > 0).any():
            return None
        if under is not None:
            self.mount_samples.append(under)
        self.profiles[a], self.heights[a] = profile, height
        if under is None and self.options.road_profile:
            self.unseen.add(a)
        self.world_normals.append(R_cw.T @ plane.normal)
        alpha = np.where(rho > 0, self.options.alpha, 0.0)
        return rho, alpha

    def place(self, a: int, R_cw: np.ndarray, centre: np.ndarray, segment: int, scale: float = 1.0) -> None:
        """Record where keyframe a's road lies in the world, for the cameras that later drive over it: under the
        BA's pose of a (R_cw, centre: BA units) once its plane has been applied, `scale`: the factor it then
        rescaled its segment by (the first plane of a monocular segment), 1 if none."""
        profile = self.profiles[a]
        point = profile.centre * profile.height * scale  # camera a, BA units
        self.roads.append((segment, R_cw.T @ point + centre, R_cw.T @ profile.normal))

    def refreshed_heights(self) -> dict[int, float]:
        """For the keyframes whose road no earlier plane saw (the first of a run, of a segment), the camera's
        height above the road under it from the mount normal measured since: {keyframe: new height / the height
        its prior has}."""
        mount = self.mount_normal()
        changed = {}
        for a in self.unseen:
            height = height_under_camera(self.profiles[a], mount, self.options.max_change)
            if height != self.heights[a]:
                changed[a] = height / self.heights[a]
                self.heights[a] = height
        return changed
