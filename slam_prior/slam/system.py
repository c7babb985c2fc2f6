"""SlamSystem: construct, `track()` every frame, `terminate()` for the trajectory and keyframe depths.

Internally poses are world-to-camera (as the BA wants them); `_camera_to_world` is the one place
where they become the camera-to-world T_wc of the public API.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, fields, is_dataclass, replace

import cv2
import numpy as np
import torch

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError
from slam_prior.geometry import lie
from slam_prior.geometry.projective import reproject
from slam_prior.geometry.resample import masked_area_resize, mean_inverse_depth
from slam_prior.geometry.vertical import vertical_direction
from slam_prior.slam.ba import BAOptions
from slam_prior.slam.backend import BackendOptions, global_ba
from slam_prior.slam.correspondence import CorrespondenceSource, DisFlow, DisFlowOptions
from slam_prior.slam.filler import FrameRecord, fill
from slam_prior.slam.frontend import Frontend, FrontendOptions
from slam_prior.slam.graph import FactorGraph
from slam_prior.slam.ground import GroundOptions, GroundTracker
from slam_prior.slam.keyframes import KeyframeBuffer
from slam_prior.slam.loops import LoopCloser, LoopOptions
from slam_prior.slam.motion_filter import MATCHED_WEIGHT, Motion, MotionFilter, chained_seed
from slam_prior.slam.parallax import keyframe_parallax
from slam_prior.slam.se3_library import se3_library
from slam_prior.slam.two_view import TwoViewOptions, fit_two_view
from slam_prior.slam.verticals import VerticalPriorOptions
from slam_prior.types import DepthPrediction, Frame, Trajectory

logger = logging.getLogger(__name__)

MAX_CAMERA_HEIGHT = 10.0  # m: above it no road is seen well enough to measure it (and a typo is likelier)
GROUND_WARNING_SHARE = 0.5  # with a camera height, fewer keyframes than this with a road plane are warned about
FLOW_PRESETS = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
                "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}


@dataclass
class SlamConfig:
    """Settings of the SLAM. Flows and thresholds are in pixels at the BA resolution unless stated."""

    height: int = 192  # working image height; the width follows the aspect, rounded to ba_stride
    ba_stride: int = 8  # working pixels per BA pixel (DROID-SLAM: 1/8 resolution)
    flow_stride: int = 2  # working pixels per optical-flow pixel
    flow_preset: str = "ultrafast"  # DIS preset: ultrafast | fast | medium (run down to full flow resolution)
    keyframe_flow: float = 4.0  # mean flow against the last keyframe that makes a new keyframe
    min_texture: float = 2.0  # mean squared grey gradient below which a frame is skipped as textureless
    keyframe_matched: float = 0.25  # matched fraction below which the frame becomes a keyframe anyway
    min_matched: float = 0.15  # matched fraction below which a frame is unmatched, unless its guess is confirmed:
    min_explained: float = 0.85  # share of the matched pixels its motion-only fit puts within 0.5 px,
    min_explained_matched: float = 0.05  # the matched fraction, and
    max_confirmed_turn: float = 1.0  # the degrees the fit turns the guess, that keep a frame tracked
    lost_after: int = 3  # consecutive unmatched frames (none of the recent keyframes matched) that start a new
    # segment; fewer are skipped (a blurred or glitched frame) and take their pose from the filler
    relocalise_keyframes: int = 4  # recent keyframes of the segment an unmatched frame is tried against
    promote_explained: float = 0.75  # share of a failed match its fit explains from which the frame before becomes
    # a keyframe (the match weakened: 0.84 on the demo drive at 12 % matched; a 12 m jump back: 0.67 at 6 %)
    prior_alpha: float = 0.5  # weight of the prior's log residual (log d − log d_prior)²
    prior_confidence: bool = True  # scale the prior weight by the prediction's confidence when present
    camera_height: float | None = None  # m, the optical centre above the road it drives on: road planes then
    # hold the BA to metric scale (slam/ground.py); None: no ground constraint
    ground: GroundOptions = field(default_factory=GroundOptions)
    vertical_lines: bool = True  # hold each keyframe to the world's vertical seen in its lines (slam/verticals.py)
    vertical: VerticalPriorOptions = field(default_factory=VerticalPriorOptions)
    close_loops: bool = True  # loop closure while tracking (slam/loops.py; runs with a metric scale only)
    loops: LoopOptions = field(default_factory=LoopOptions)
    run_global_ba: bool = True  # global BA at terminate()
    refine_filled: bool = True  # motion-only refinement of non-keyframe poses
    lie_library: str = "pypose"  # or "lietorch" (princeton-vl lietorch, optional): see slam/se3_library.py
    two_view: TwoViewOptions = field(default_factory=TwoViewOptions)  # start of a monocular segment
    frontend: FrontendOptions = field(default_factory=FrontendOptions)
    global_ba: BackendOptions = field(default_factory=BackendOptions)
    ba: BAOptions = field(default_factory=BAOptions)

    @classmethod
    def from_dict(cls, data: dict, where: str = "slam settings") -> SlamConfig:
        """The inverse of `pipeline.config_dict` (the `slam:` section of a run's config.yaml); the names of
        older versions are read too."""
        renamed = {"backend": "run_global_ba", "lie_backend": "lie_library"}
        return _from_dict(cls, {renamed.get(k, k): v for k, v in data.items()}, where)

    def __post_init__(self) -> None:
        if self.flow_preset not in FLOW_PRESETS:
            raise SlamPriorError(f"flow_preset {self.flow_preset!r}: use one of {', '.join(FLOW_PRESETS)}")
        if self.ba_stride % self.flow_stride:
            raise SlamPriorError(f"flow_stride {self.flow_stride} must divide ba_stride {self.ba_stride}")
        if self.height % self.ba_stride:
            raise SlamPriorError(f"height {self.height} must be a multiple of ba_stride {self.ba_stride}")
        if self.lost_after < 1:
            raise SlamPriorError(f"lost_after {self.lost_after}: at least 1 unmatched frame must end a segment")
        height = self.camera_height
        if height is not None and not (isinstance(height, int | float) and 0 < height <= MAX_CAMERA_HEIGHT):
            raise SlamPriorError(f"camera height {height!r}: give the optical centre's height above the ground "
                                 f"in metres, above 0 and at most {MAX_CAMERA_HEIGHT:g} (KITTI: 1.65)")


class KeyframeDepths(Sequence):
    """Keyframe z-depths (metres, 0 = invalid) at the working resolution, made on access from the BA
    inverse depths (bilinear in inverse depth): all of them at the working resolution would take 0.5 MB a
    keyframe, 1 GB for a KITTI-length drive. `supported` (K, h, w) bool marks the BA pixels whose depth
    something measured (the prior, when the keyframe has one); the others are invalid, so that the map does
    not fuse the fill value of pixels nothing constrained (the sky of a drive)."""

    def __init__(self, disps: np.ndarray, size: tuple[int, int], min_disp: float,
                 supported: np.ndarray | None = None):
        self.disps = np.ascontiguousarray(disps, dtype=np.float32)  # (K, h, w) at the BA resolution
        self.size = size  # (W, H) working resolution
        self.min_disp = min_disp
        self.supported = supported

    def __len__(self) -> int:
        return len(self.disps)

    def __getitem__(self, k: int) -> np.ndarray:
        if isinstance(k, slice):
            raise TypeError("KeyframeDepths: index one keyframe at a time, or np.asarray() for all")
        disp = cv2.resize(self.disps[k], self.size, interpolation=cv2.INTER_LINEAR)
        good = disp > self.min_disp
        if self.supported is not None:
            support = cv2.resize(self.supported[k].astype(np.float32), self.size, interpolation=cv2.INTER_LINEAR)
            good &= support > 0.5
        out = np.zeros(disp.shape, dtype=np.float32)
        out[good] = 1.0 / disp[good]
        return out

    @property
    def shape(self) -> tuple[int, int, int]:
        return (len(self), self.size[1], self.size[0])

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        out = np.stack([self[k] for k in range(len(self))]) if len(self) else np.zeros(self.shape, np.float32)
        return out if dtype is None else out.astype(dtype)


@dataclass
class SlamResult:
    """Output of a run. Poses are camera-to-world T_wc; depths are z-depth in metres (scale-free without
    a metric prior) at the working resolution of `intrinsics`, 0 = invalid."""

    trajectory: Trajectory  # one pose per input frame
    keyframe_indices: np.ndarray  # (K,) input frame index of each keyframe
    keyframe_poses: np.ndarray  # (K, 4, 4) T_wc
    keyframe_depths: KeyframeDepths  # K maps (H, W) float32, made on access
    intrinsics: Pinhole  # working resolution
    segments: np.ndarray  # (K,) segment id of each keyframe; a new segment starts after a tracking loss
    stats: dict


def _from_dict(cls, data: dict, where: str):
    """A (nested) settings dataclass from the plain dict `config_dict` wrote: lists become the tuples the
    defaults are, dtype names dtypes; unknown keys are an error naming them."""
    if not isinstance(data, dict):
        raise SlamPriorError(f"{where}: expected a mapping of settings, got {type(data).__name__}")
    unknown = sorted(set(data) - {f.name for f in fields(cls)})
    if unknown:
        raise SlamPriorError(f"{where}: unknown settings {unknown}; was the file written by another version?")
    template = cls()
    values = {}
    for name, value in data.items():
        default = getattr(template, name)
        if is_dataclass(default):
            value = _from_dict(type(default), value, f"{where}.{name}")
        elif isinstance(default, tuple):
            value = tuple(value)
        elif isinstance(default, torch.dtype):  # written as its name, e.g. "torch.float32"
            value = getattr(torch, str(value).removeprefix("torch."), None)
            if not isinstance(value, torch.dtype):
                raise SlamPriorError(f"{where}.{name}: {data[name]!r} is not a torch dtype such as torch.float32")
        values[name] = value
    return cls(**values)


def working_camera(camera: Pinhole, config: SlamConfig) -> Pinhole:
    """The camera of the images the SLAM tracks: `config.height` rows, the width keeping the aspect, rounded to
    whole BA pixels."""
    stride = config.ba_stride
    width = max(stride, round(camera.width * config.height / camera.height / stride) * stride)
    return camera.resize(width, config.height)


def _timed(function: Callable, arguments: tuple):
    """function(*arguments) and the wall seconds it took."""
    start = time.perf_counter()
    value = function(*arguments)
    return value, time.perf_counter() - start


def _camera_to_world(poses_cw: torch.Tensor) -> np.ndarray:
    """World-to-camera poses (N, 7) -> camera-to-world matrices (N, 4, 4) float64."""
    return lie.matrix(lie.inverse(poses_cw)).numpy().astype(np.float64)


@dataclass
class _TrackedFrame:
    """A frame tracked against the last keyframe without becoming one: what making it a keyframe later needs."""

    frame: Frame
    rgb: np.ndarray  # working resolution
    features: object
    pose: torch.Tensor  # (7,) world-to-camera, its motion-only fit
    prediction: object  # its depth prior (a DepthPrediction, a callable made on demand, or None)


class SlamSystem:
    """DROID-style dense SLAM with an optional metric depth prior, on the CPU."""

    def __init__(self, config: SlamConfig | None = None, source: CorrespondenceSource | None = None):
        self.config = config or SlamConfig()
        self.se3 = se3_library(self.config.lie_library)
        c = self.config
        self.source = source or DisFlow(DisFlowOptions(c.ba_stride, c.flow_stride, FLOW_PRESETS[c.flow_preset]))
        self.input_camera: Pinhole | None = None
        self.camera: Pinhole | None = None  # working resolution
        self.ba_camera: Pinhole | None = None
        self.records: list[FrameRecord] = []
        self.segment = 0
        self._start_seed: np.ndarray | None = None  # matches of the frame before, while a segment starts
        self._unmatched = 0  # consecutive unmatched frames
        self._previous: _TrackedFrame | None = None  # the frame before, tracked against the last keyframe
        self._promoted: list[tuple[int, int]] = []  # (frame index, buffer index) of the frames made keyframes after
        # their own track() (`take_promoted`)
        self._no_velocity: set[int] = set()  # keyframes placed by relocalisation
        self._prior_wait = [0.0, 0.0]  # wall and CPU seconds of on-demand predictions in this track()
        self._new_road: list[tuple[int, np.ndarray]] = []  # (frame index, road pixels) not yet taken
        self.stats = {"frames": 0, "keyframes": 0, "textureless": 0, "tracking_lost": 0,
                      "unmatched_frames": 0, "relocalised": 0, "promoted": 0, "waited_for_parallax": 0,
                      "started_without_parallax": 0, "ground_planes": 0, "ground_rejected": 0,
                      "ground_seconds": 0.0, "ground_worker_seconds": 0.0, "vertical_keyframes": 0,
                      "vertical_seconds": 0.0, "loop_seconds": 0.0,
                      "track_seconds": 0.0, "track_cpu_seconds": 0.0}

    # ------------------------------------------------------------------ set-up
    def _setup(self, camera: Pinhole) -> None:
        c = self.config
        self.input_camera = camera
        self.camera = working_camera(camera, c)
        self.ba_camera = camera.resize(self.camera.width // c.ba_stride, c.height // c.ba_stride)
        self.intrinsics = self.ba_camera.as_tensor()
        self.buffer = KeyframeBuffer(self.ba_camera.height, self.ba_camera.width)
        self.buffer.vertical_prior = c.vertical if c.vertical_lines else None
        self.graph = FactorGraph(self.buffer, self.source, self.intrinsics)
        self.frontend = Frontend(self.graph, c.frontend, c.ba)
        self.motion = MotionFilter(self.source, self.intrinsics, c.ba)
        self.loop_closer = LoopCloser(self.graph, c.loops, c.ba) if c.close_loops else None
        self.ground = None if c.camera_height is None else GroundTracker(c.camera_height, c.ground, self.camera,
                                                                           self.ba_camera, self.source)
        # the road planes are fitted on a thread of their own beside the tracking (OpenCV and numpy release the
        # GIL): in line with it they took 12–17 % of the tracking's time on the drives (camera_height.md)
        self._ground_worker = None if self.ground is None else ThreadPoolExecutor(1, thread_name_prefix="ground")
        self._ground_job = None

    def _working_image(self, frame: Frame) -> np.ndarray:
        if self.input_camera is None:
            self._setup(frame.intrinsics)
        elif frame.intrinsics != self.input_camera:
            raise SlamPriorError(
                f"{frame.source or f'frame {frame.index}'}: intrinsics changed within the sequence "
                f"({frame.intrinsics} after {self.input_camera}); one camera per run"
            )
        size = self.camera.size
        shrink = size[0] < frame.rgb.shape[1]
        return cv2.resize(frame.rgb, size, interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)

    def _check_size(self, prediction: DepthPrediction) -> None:
        shape = np.shape(prediction.depth)
        if shape != (self.input_camera.height, self.input_camera.width):
            raise SlamPriorError(
                f"depth prior is {shape[1]}×{shape[0]} but the image is "
                f"{self.input_camera.width}×{self.input_camera.height}; predict at the input size"
            )

    def _prior(self, prediction: DepthPrediction | None) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Prior inverse depth and weight at the BA resolution (block means, pixel centres aligned)."""
        if prediction is None:
            return None, None
        self._check_size(prediction)
        depth = np.asarray(prediction.depth, dtype=np.float64)
        valid = np.isfinite(depth) & (depth > 0)
        conf = np.ones_like(depth)
        if self.config.prior_confidence and prediction.confidence is not None:
            raw = np.asarray(prediction.confidence, dtype=np.float64)
            good = valid & np.isfinite(raw) & (raw > 0)
            scale = float(np.median(raw[good])) if good.any() else 1.0
            conf = np.where(good, np.clip(raw / scale, 0.0, 2.0), 0.0)
            valid = good
        inv_ba, mass = mean_inverse_depth(depth, valid, self.ba_camera.size)
        conf_ba, _ = masked_area_resize(conf, valid, self.ba_camera.size)
        ok = (mass >= 0.5) & (inv_ba > 0)
        prior = np.where(ok, inv_ba, 0.0)
        alpha = np.where(ok, self.config.prior_alpha * conf_ba, 0.0)
        return torch.from_numpy(prior), torch.from_numpy(alpha)

    # ------------------------------------------------------------------ tracking
    def _initial_disps(self, prior: torch.Tensor | None, k_last: int | None) -> torch.Tensor:
        shape = (self.buffer.height, self.buffer.width)
        if prior is not None and bool((prior > 0).any()):
            fill_value = float(prior[prior > 0].median())
            return torch.where(prior > 0, prior, torch.full(shape, fill_value, dtype=torch.float64))
        if k_last is None:
            return torch.ones(shape, dtype=torch.float64)
        return torch.full(shape, float(self.buffer.disps[k_last].median()), dtype=torch.float64)

    def _predict(self, timestamp: float) -> torch.Tensor:
        """Constant-velocity guess of the new frame's pose from the last two keyframes of the segment."""
        b = self.buffer
        k = b.count - 1
        if k == 0 or b.segment[k - 1] != b.segment[k] or k in self._no_velocity:
            return b.poses[k].clone()
        dt = b.timestamp[k] - b.timestamp[k - 1]
        ratio = (timestamp - b.timestamp[k]) / dt if dt > 0 else 1.0
        se3 = self.se3
        rel = se3.log(se3.compose(b.poses[k], se3.inverse(b.poses[k - 1])))
        return se3.compose(se3.exp(min(max(ratio, 0.0), 3.0) * rel), b.poses[k])

    def _resolve(self, prediction) -> DepthPrediction | None:
        """The prediction itself, or, for one made on demand (a callable), its result; the time it takes is
        kept out of the tracking time."""
        if not callable(prediction):
            return prediction
        start, start_cpu = time.perf_counter(), time.process_time()
        value = prediction()
        self._prior_wait[0] += time.perf_counter() - start
        self._prior_wait[1] += time.process_time() - start_cpu
        return value

    def _add_keyframe(self, frame, rgb, features, pose, prediction) -> int:
        prior, alpha = self._prior(self._resolve(prediction))
        last = self.buffer.count - 1 if self.buffer.count else None
        disps = self._initial_disps(prior, last)
        k = self.buffer.append(frame.index, frame.timestamp, self.segment, features, pose, disps, prior, alpha,
                               self._vertical(rgb))
        if self.ground is not None:
            self.ground.add_image(k, rgb)
            self._take_ground()
        if self.loop_closer is not None:
            began = time.perf_counter()
            self.loop_closer.add_image(k, rgb)
            self.stats["loop_seconds"] += time.perf_counter() - began
        self.stats["keyframes"] += 1
        return k

    def _vertical(self, rgb: np.ndarray) -> np.ndarray | None:
        """The world's up direction in the working image's camera frame, when asked for and seen."""
        if not self.config.vertical_lines:
            return None
        began = time.perf_counter()
        estimate = vertical_direction(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), self.camera, self.config.vertical.lines)
        self.stats["vertical_seconds"] += time.perf_counter() - began
        self.stats["vertical_keyframes"] += estimate is not None
        return None if estimate is None else estimate.up

    def _submit_ground(self, k: int) -> None:
        """Start the road plane of keyframe a = k − 1 − `GroundOptions.lag` from the pair (a, a + 1) under the
        poses the window BA of k gave, on the ground worker beside the tracking; `_take_ground` applies it when
        the next keyframe is added, before its window BA (so the BA sees it when it would have seen it had it
        been fitted here)."""
        g, b = self.ground, self.buffer
        a = k - 1 - self.config.ground.lag
        if g is None or a < b.segment_start(k) or a not in g.features:
            return
        c = a + 1
        began = time.perf_counter()
        M = lie.matrix(b.poses[[a, c]])
        relative = (M[1] @ lie.invert_matrix(M[:1])[0]).numpy()
        R, t, R_cw = relative[:3, :3], relative[:3, 3], M[0, :3, :3].numpy()
        rep = reproject(b.poses[: b.count], b.disps[: b.count], self.intrinsics, torch.tensor([a, c]),
                        torch.tensor([c, a]))
        seeds = torch.where(rep.valid[..., None], rep.coords, torch.full_like(rep.coords, float("nan"))).numpy()
        # the arguments are read now, not by the worker: the next keyframe drops g.features[a]
        arguments = (g.features[a], g.features[c], R, t, seeds[0], seeds[1], g.expected_normal(R_cw),
                     (b.features[a], b.features[c]))
        self._ground_job = (a, c, t, R_cw, self._ground_worker.submit(_timed, g.fit, arguments))
        self.stats["ground_seconds"] += time.perf_counter() - began

    def _take_ground(self) -> None:
        """Apply the road plane started by `_submit_ground`, if one is pending: keyframe a's ground prior, the
        pair's baseline, and for the first plane of a segment without a depth prior a rescale of the segment
        (through its newest keyframe) to it."""
        if self._ground_job is None:
            return
        began = time.perf_counter()
        (a, c, t, R_cw, job), self._ground_job = self._ground_job, None
        plane, seconds = job.result()
        self.stats["ground_worker_seconds"] += seconds  # the fit itself; ground_seconds: what the tracking waited
        g, b = self.ground, self.buffer
        prior = None
        if plane is not None:
            _, centre, segment = self._camera_place(a)
            prior = g.accept(a, plane, R_cw, centre, segment)
        if prior is None:
            self.stats["ground_rejected"] += 1
        else:
            if self.config.ground.baselines:
                b.baselines.append((a, c, float(np.linalg.norm(t)) * g.metric_scale(a)))
            start, newest = b.segment_start(a), b.count - 1
            while b.segment[newest] != b.segment[a]:  # the newest keyframe may have started a new segment
                newest -= 1
            scale = 1.0
            if b.segment[a] not in g.scaled_segments and not b.constrains_scale(start, newest):
                scale = g.metric_scale(a)
                self._rescale_segment(start, newest, scale)
                logger.debug("keyframe %d: first road plane, segment %d rescaled by %.3f", a, b.segment[a], scale)
            g.scaled_segments.add(b.segment[a])
            g.place(a, *self._camera_place(a), scale)
            self._refresh_unseen_heights()
            ground, alpha = (torch.from_numpy(v) for v in prior)
            g.record_prior_error(prior[0], b.prior[a].numpy())
            b.prior_trust = g.prior_trust()
            b.ground[a], b.ground_alpha[a] = ground, alpha
            self._new_road.append((b.frame_index[a], (alpha > 0).numpy()))
            self.stats["ground_planes"] += 1
        self.stats["ground_seconds"] += time.perf_counter() - began

    def _camera_place(self, a: int) -> tuple[np.ndarray, np.ndarray, int]:
        """Keyframe a's rotation R_cw, centre in the world (BA units) and segment, under the BA's pose now."""
        M = lie.matrix(self.buffer.poses[a : a + 1])
        return M[0, :3, :3].numpy(), lie.invert_matrix(M)[0, :3, 3].numpy(), self.buffer.segment[a]

    def _refresh_unseen_heights(self) -> None:
        """The planes whose road under the camera no earlier plane saw (the first of a run, of a segment, after a
        gap) take the camera's height from the mount normal measured since (slam/ground.py `refreshed_heights`):
        their ground priors and baselines follow. After each accepted plane (the mount normal changes with no
        other), before that plane's own prior is stored (it was computed with the mount normal of now)."""
        b = self.buffer
        changed = self.ground.refreshed_heights()
        for a, factor in changed.items():
            b.ground[a] *= factor  # the camera `factor` × as high: the road 1 / factor as far in metres
        if changed:
            b.baselines = [(a, c, length / changed.get(a, 1.0)) for a, c, length in b.baselines]

    def _rescale_segment(self, first: int, last: int, scale: float) -> None:
        """Scale keyframes first..last about the first one: translations relative to it × scale, inverse
        depths ÷ scale."""
        b = self.buffer
        M = lie.matrix(b.poses[first : last + 1])
        relative = M @ lie.invert_matrix(M[:1])
        relative[:, :3, 3] *= scale
        b.poses[first : last + 1] = lie.from_matrix(relative @ M[:1])
        b.disps[first : last + 1] /= scale

    def track(self, frame: Frame, prediction: DepthPrediction | Callable[[], DepthPrediction | None] | None = None,
              ) -> None:
        """Process the next frame (in time order), with an optional depth prior for it: a prediction, or a
        callable that makes it, called only if the frame becomes a keyframe (the decision does not depend on
        the frame's own prior); the time it takes is not tracking time."""
        start, start_cpu = time.perf_counter(), time.process_time()
        self._prior_wait = [0.0, 0.0]
        self._track(frame, prediction)
        self.stats["track_seconds"] += time.perf_counter() - start - self._prior_wait[0]
        self.stats["track_cpu_seconds"] += time.process_time() - start_cpu - self._prior_wait[1]

    def _track(self, frame: Frame, prediction) -> None:
        previous, self._previous = self._previous, None
        rgb = self._working_image(frame)
        if isinstance(prediction, DepthPrediction):  # one made on demand is checked when it is made
            self._check_size(prediction)
        features = self.source.features(rgb)
        self.stats["frames"] += 1
        if self.buffer.count == 0:
            k = self._add_keyframe(frame, rgb, features, lie.identity(1)[0], prediction)
            self.records.append(FrameRecord(frame.index, frame.timestamp, features, k, True))
            return
        last = self.buffer.count - 1
        is_keyframe = False
        if self.source.texture(features) < self.config.min_texture:
            self.stats["textureless"] += 1
            logger.debug("frame %d: textureless, skipped", frame.index)
        else:
            starting = self._starting(last)
            guess = self._predict(frame.timestamp)
            motion = self.motion.measure(self.buffer, last, features, guess, self._start_seed if starting else None)
            if (not self._tracked(motion) and previous is not None and not starting
                    and motion.explained >= self.config.promote_explained):
                # the match weakened but still mostly fits: the frame before, which held, becomes a keyframe and
                # this frame is matched against it, instead of a keyframe farther on from a weaker match
                # (robustness_zen5.md)
                last = self._promote(previous)
                motion = self.motion.measure(self.buffer, last, features, self._predict(frame.timestamp))
            if not self._tracked(motion):
                # a poor guess warps the image the wrong way: try again from the keyframe's own pose
                retry = self.motion.measure(self.buffer, last, features, self.buffer.poses[last].clone())
                motion = retry if retry.matched > motion.matched else motion
            if not self._tracked(motion) and not starting:
                last, motion = self._relocalise(last, features, motion)
            if not self._tracked(motion):
                self._unmatched_frame(frame, rgb, features, last, motion, prediction)
                return
            self._unmatched = 0
            if last != self.buffer.count - 1:  # relocalised against an older keyframe: far from the last one
                k = self._add_keyframe(frame, rgb, features, motion.pose, prediction)
                self._no_velocity.add(k)  # the step from the last keyframe is no motion to extrapolate
                # no extra edge to the keyframe it matched: one tried on the test street's 12 m set-back
                # placed the following frames 3.5 m off instead of 0.05 m; proximity edges find it when close
                self.frontend.add_keyframe(k)
                self.records.append(FrameRecord(frame.index, frame.timestamp, features, k, True))
                return
            if starting:
                pose = self._two_view_pose(frame.index, last, motion)
            elif (motion.mean_flow > self.config.keyframe_flow or motion.matched < self.config.keyframe_matched
                  or self._road_baseline_reached(last, motion.pose)):
                pose = motion.pose
            else:
                pose = None
            if pose is not None:
                last, is_keyframe = self._new_keyframe(frame, rgb, features, pose, prediction), True
            elif not starting:
                self._previous = _TrackedFrame(frame, rgb, features, motion.pose, prediction)
        self.records.append(FrameRecord(frame.index, frame.timestamp, features, last, is_keyframe))

    def _new_keyframe(self, frame: Frame, rgb, features, pose: torch.Tensor, prediction) -> int:
        """Add a tracked frame as the next keyframe: its edges and window BA, its road plane, a loop search."""
        k = self._add_keyframe(frame, rgb, features, pose, prediction)
        self.frontend.add_keyframe(k)
        self._submit_ground(k)
        if self.loop_closer is not None:
            began = time.perf_counter()
            self.loop_closer.check(k)
            self.stats["loop_seconds"] += time.perf_counter() - began
        return k

    def _promote(self, previous: _TrackedFrame) -> int:
        """Make the frame before (tracked, the last record) a keyframe; its buffer index."""
        self.stats["promoted"] += 1
        logger.debug("frame %d becomes a keyframe: the frame after it no longer matched the last keyframe",
                     previous.frame.index)
        k = self._new_keyframe(previous.frame, previous.rgb, previous.features, previous.pose, previous.prediction)
        self._promoted.append((previous.frame.index, k))
        self.records[-1] = replace(self.records[-1], anchor=k, is_keyframe=True)
        return k

    def _road_baseline_reached(self, last: int, pose: torch.Tensor) -> bool:
        """With a camera height and a metric scale, whether a frame at `pose` lies more than
        `ground.keyframe_baseline` camera heights from keyframe `last`. The flow rule alone spaces a monocular
        run's keyframes wider than a prior's (the held-out drive: 3.6 m against 2.5 m), where most of the road's
        flow is lost."""
        b, c = self.buffer, self.config
        if self.ground is None or not c.ground.keyframe_baseline:
            return False
        # metric: a road plane has scaled the segment, or the keyframe has a depth prior (not the whole segment's
        # priors scanned at every frame)
        if b.segment[last] not in self.ground.scaled_segments and not b.constrains_scale(last, last):
            return False
        centres = _camera_to_world(torch.stack([b.poses[last], pose.to(b.poses.dtype)]))[:, :3, 3]
        return float(np.linalg.norm(centres[1] - centres[0])) > c.ground.keyframe_baseline * c.camera_height

    def _unmatched_frame(self, frame: Frame, rgb, features, last: int, motion: Motion, prediction) -> None:
        """Record a frame no keyframe matched: skipped (its pose comes from the filler), or, as the
        `lost_after`-th in a row, the first keyframe of a new segment at the last pose."""
        if self._unmatched + 1 < self.config.lost_after:
            self._unmatched += 1
            self.stats["unmatched_frames"] += 1
            logger.info("frame %d: unmatched (%.0f%% of pixels); skipped, its pose comes from its neighbours",
                        frame.index, 100 * motion.matched)
            self.records.append(FrameRecord(frame.index, frame.timestamp, features, last, False, matched=False))
            return
        self._unmatched = 0
        self.stats["tracking_lost"] += 1
        self.segment += 1
        self._start_seed = None
        logger.warning(
            "frame %d: tracking lost (%.0f%% of pixels matched, %d frames in a row); starting segment %d at the "
            "last pose", frame.index, 100 * motion.matched, self.config.lost_after, self.segment,
        )
        k = self._add_keyframe(frame, rgb, features, self.buffer.poses[last].clone(), prediction)
        self.records.append(FrameRecord(frame.index, frame.timestamp, features, k, True))

    def _tracked(self, motion: Motion) -> bool:
        """Whether a frame's match to its keyframe holds: enough pixels matched, or fewer (a wide baseline at
        speed) that its motion-only fit explains without turning far from the guess. A retry from the
        keyframe's own pose would match more of them on a street of repeated facades by locking onto the
        next window (on the demo drive: 19–31 % matched, half of them 3 px or more off, against 10–15 %
        matched within 0.1 px of the truth, the fit within 0.5° of the guess); a jump to a look-alike place
        is also explained by a few matches, but only by turning the guess 2°."""
        c = self.config
        confirmed = (motion.explained >= c.min_explained and motion.matched >= c.min_explained_matched
                     and motion.turn <= c.max_confirmed_turn)
        return motion.matched >= c.min_matched or confirmed

    def _relocalise(self, last: int, features, motion: Motion) -> tuple[int, Motion]:
        """(keyframe, motion) of the best match among the `relocalise_keyframes` keyframes of the segment before
        `last`, each tried from its own pose, when it matches at least `keyframe_matched`; else (last,
        motion)."""
        b = self.buffer
        best = (last, motion)
        for k in range(last - 1, max(b.segment_start(last), last - self.config.relocalise_keyframes) - 1, -1):
            tried = self.motion.measure(b, k, features, b.poses[k].clone())
            if tried.matched > best[1].matched:
                best = (k, tried)
        # a stricter bar than for the last keyframe: chance matches of a corrupt frame reach ~18 %
        if best[0] != last and best[1].matched >= self.config.keyframe_matched:
            self.stats["relocalised"] += 1
            logger.info("relocalised against keyframe %d (%.0f%% of pixels matched; the last keyframe %.0f%%)",
                        best[0], 100 * best[1].matched, 100 * motion.matched)
            return best
        return last, motion

    def _starting(self, last: int) -> bool:
        """Whether keyframe `last` is the only one of a monocular segment (its second keyframe is yet to come)."""
        return last == self.buffer.segment_start(last) and not bool((self.buffer.alpha[last] > 0).any())

    def _two_view_pose(self, index: int, last: int, motion: Motion) -> torch.Tensor | None:
        """World-to-camera pose of the second keyframe of a monocular segment, or None to wait: the frame
        becomes it once the pair has the parallax and inliers of `two_view`, with the two-view pose, and the
        first keyframe takes its triangulated inverse depth. Meanwhile every frame is matched to the first
        keyframe from the previous frame's matches. A pair about to lose its matches starts anyway: from the
        two-view fit if it has half the parallax, else (rotation in place) from the motion-only fit and
        the flat depth."""
        b, options = self.buffer, self.config.two_view
        fit = fit_two_view(motion.target, motion.weight, self.ba_camera, float(1.0 / b.disps[last].median()),
                           options)
        leaving = motion.matched < self.config.keyframe_matched
        wanted = leaving or motion.mean_flow > self.config.keyframe_flow  # the rule of every other keyframe
        # a pair about to lose its view takes the fit with half the parallax; below that (rotation in place)
        # the triangulated depth is noise and the flat start is kept
        if not (wanted and fit.accepted(options)) and not leaving:
            if wanted:
                self.stats["waited_for_parallax"] += 1
            logger.debug("frame %d: first keyframe pair not started (parallax %.2f px, inliers %.0f%%)",
                         index, fit.parallax, 100 * fit.inlier_fraction)
            self._start_seed = chained_seed(motion)
            return None
        self._start_seed = None
        if not fit.accepted(options):
            self.stats["started_without_parallax"] += 1
            logger.warning("frame %d: segment %d starts with little two-view parallax (%.2f BA px, %.0f%% "
                           "inliers); its first depths are weakly determined", index, self.segment, fit.parallax,
                           100 * fit.inlier_fraction)
            if not fit.accepted(options, parallax_share=0.5):
                return motion.pose
        b.disps[last] = torch.from_numpy(fit.inverse_depth)
        return lie.from_matrix(torch.from_numpy(fit.pose) @ lie.matrix(b.poses[last]))

    def take_new_loops(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """For a live view: the segment's keyframe camera centres (K, 3) before and after each loop closed since
        the last call (world frame)."""
        if self.loop_closer is None:
            return []
        new, self.loop_closer.corrections = self.loop_closer.corrections, []
        return new

    def take_new_road(self) -> list[tuple[int, np.ndarray]]:
        """For a live view: (frame index, (h, w) bool road pixels at the BA resolution) of each keyframe whose
        road plane was accepted since the last call."""
        new, self._new_road = self._new_road, []
        return new

    def take_promoted(self) -> list[tuple[int, np.ndarray]]:
        """(frame index, T_wc now) of the frames tracked before the last one that became keyframes since the last
        call (the caller then keeps their depth prior as for any keyframe)."""
        new, self._promoted = self._promoted, []
        return [(index, _camera_to_world(self.buffer.poses[k : k + 1])[0]) for index, k in new]

    def live_pose(self) -> tuple[np.ndarray, bool]:
        """For a live view: T_wc of the keyframe the last tracked frame is anchored to (its final pose
        comes from the filler at terminate()), and whether that frame is the keyframe itself."""
        if not self.records:
            raise SlamPriorError("SlamSystem.live_pose: no frames were tracked yet")
        record = self.records[-1]
        return _camera_to_world(self.buffer.poses[record.anchor : record.anchor + 1])[0], record.is_keyframe

    # ------------------------------------------------------------------ results
    def terminate(self) -> SlamResult:
        """Run the global BA, give every frame a pose and return the result."""
        if not self.records:
            raise SlamPriorError("SlamSystem.terminate: no frames were tracked; call track() first")
        start = time.perf_counter()
        if self.ground is not None:
            self._take_ground()
            self._ground_worker.shutdown()
        if self.loop_closer is not None and self.buffer.count:
            began = time.perf_counter()
            self.loop_closer.check(self.buffer.count - 1, last=True)
            self.stats["loop_seconds"] += time.perf_counter() - began
        if self.config.run_global_ba:
            global_ba(self.graph, self.config.global_ba, self.config.ba)
        poses_cw = fill(self.records, self.buffer, self.source, self.intrinsics, self.config.refine_filled, self.se3,
                        self.config.ba)
        if self.loop_closer is not None:
            self.stats["loops"] = self.loop_closer.summary()
        if self.ground is not None:
            self.stats["ground"] = self._ground_summary()
            if self.stats["ground"]["share"] < GROUND_WARNING_SHARE:
                logger.warning("camera height %g m: a road plane was found in only %d of %d keyframes, so the height "
                               "constrained little of the run (no road in view: indoor, aerial or the road hidden?)",
                               self.config.camera_height, self.stats["ground"]["keyframes_with_ground"],
                               self.buffer.count)
        self._check_parallax()
        self.stats["terminate_seconds"] = time.perf_counter() - start
        self.stats["keyframe_seconds"] = self.frontend.seconds
        self.stats["keyframe_cpu_seconds"] = self.frontend.cpu_seconds
        n = self.buffer.count
        times = np.array([r.timestamp for r in self.records], dtype=np.float64)
        trajectory = Trajectory(times, _camera_to_world(poses_cw), {"source": "slam_prior.slam"})
        keyframe_poses = _camera_to_world(self.buffer.poses[:n])
        return SlamResult(
            trajectory=trajectory,
            keyframe_indices=np.array(self.buffer.frame_index, dtype=np.int64),
            keyframe_poses=keyframe_poses,
            keyframe_depths=self._keyframe_depths(),
            intrinsics=self.camera,
            segments=np.array(self.buffer.segment, dtype=np.int64),
            stats=dict(self.stats),
        )

    def _check_parallax(self) -> None:
        """Record the keyframe pairs' median translation parallax (BA px, slam/parallax.py) and warn when a
        monocular run (no depth prior, no camera height) had too little of it to observe its translation."""
        b = self.buffer
        n = b.count
        # only the pixels the flow matched: the others (sky, blank walls) keep whatever depth they started with
        disps = np.where(self.graph.matched(n, MATCHED_WEIGHT), b.disps[:n].numpy(), 0.0)
        parallax = keyframe_parallax(lie.matrix(b.poses[:n]).numpy(), disps, np.array(b.segment[:n]),
                                     self.ba_camera, self.config.ba.min_disp)
        median = float(np.median(parallax)) if len(parallax) else None
        self.stats["keyframe_parallax"] = median
        monocular = self.config.camera_height is None and not bool((b.prior[:n] > 0).any())
        if monocular and median is not None and median < self.config.two_view.min_parallax:
            logger.warning("the keyframes' translation moves their pixels by only %.2f BA px (median, the rotation "
                           "taken out; %.2f or more observes it): the camera mostly turns or sees only far things, "
                           "so this monocular run's translation, depths and scale are weakly determined and move "
                           "with small changes of the input; depth (--prior, an RGB-D sensor) or --camera-height "
                           "observes them", median, self.config.two_view.min_parallax)

    def _ground_summary(self) -> dict:
        """Keyframes with an accepted road plane and the camera height the BA ends with (m): per keyframe the
        median over its ground pixels of n·x / d for the final inverse depths d (the plane's distance), carried
        to the road under the camera as its prior was (slam/ground.py `height_under_camera`)."""
        b, g = self.buffer, self.ground
        rays = self.ba_camera.rays()
        heights = {}
        for a, profile in sorted(g.profiles.items()):
            mask = (b.ground_alpha[a] > 0).numpy()
            disps = b.disps[a].numpy()[mask]
            along = rays[mask] @ profile.normal  # the plane's distance, then the camera's above the road under it
            to_camera = g.heights[a] / profile.height
            heights[b.frame_index[a]] = float(np.median(along / np.maximum(disps, 1e-9))) * to_camera
        values = list(heights.values())
        return {"camera_height": self.config.camera_height, "keyframes_with_ground": len(heights),
                "share": len(heights) / max(b.count, 1),
                "median_height": float(np.median(values)) if values else None,
                "prior_weight_factor": b.prior_trust,  # the road's check of the depth prior (1: no prior / kept)
                "heights": {str(k): round(v, 4) for k, v in heights.items()}}

    def _keyframe_depths(self) -> KeyframeDepths:
        n = self.buffer.count
        prior_valid = (self.buffer.prior[:n] > 0).numpy()
        has_prior = prior_valid.any(axis=(1, 2), keepdims=True)
        supported = prior_valid | ~has_prior  # keyframes without a prior: every pixel (monocular)
        return KeyframeDepths(self.buffer.disps[:n].numpy(), self.camera.size, self.config.ba.min_disp, supported)
