"""`make_sequence`: a synthetic scene, camera trajectory and appearance from one seed, rendered lazily.

Everything is drawn from numpy generators seeded by (seed, stream), so the same arguments give
byte-identical frames. Frames follow DESIGN: RGB uint8, z-depth float32 metres (0 = no hit),
camera-frame unit normals facing the camera, T_wc poses, semantic ids from `CLASS_NAMES`.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from functools import cached_property

import numpy as np

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError
from slam_prior.synthetic import driving, indoor
from slam_prior.synthetic.classes import CLASS_NAMES
from slam_prior.synthetic.renderer import Lighting, Renderer
from slam_prior.types import Frame, Trajectory

log = logging.getLogger(__name__)

SCENES = ("driving", "indoor")
DEFAULT_FPS = {"driving": 10.0, "indoor": 30.0}
DEFAULT_FOCAL_PER_WIDTH = {"driving": 0.58, "indoor": 0.8}  # KITTI-like and NYU-like fields of view
DEFAULT_SPEED = {"driving": (5.0, 15.0), "indoor": (0.3, 1.0)}  # m/s
OPTIONS = ("noise_sigma", "fog_density", "shadows", "speed", "threads", "laps")
DEFAULT_NOISE_SIGMA = 1.0  # 8-bit grey levels
_LAYOUT, _TRAJECTORY, _APPEARANCE = 0, 1, 2  # generator streams of one seed


class SyntheticSequence(Sequence):
    """Frames of one synthetic sequence, rendered on access. `len(seq)`, `seq[i] -> Frame`."""

    def __init__(self, scene: str, renderer: Renderer, intrinsics: Pinhole, trajectory: Trajectory,
                 config: dict, camera_height: float | None = None):
        self.scene = scene
        self.camera_height = camera_height  # m, the optical centre above the road (driving); None indoors
        self.intrinsics = intrinsics
        self.trajectory = trajectory
        self.class_names = dict(CLASS_NAMES)
        self.config = config  # the arguments that reproduce this sequence
        self.name = f"synthetic {scene} seed {config['seed']}"
        self._renderer = renderer

    def __len__(self) -> int:
        return len(self.trajectory)

    def __getitem__(self, index: int) -> Frame:  # type: ignore[override]
        if not isinstance(index, int | np.integer):
            raise TypeError(f"frame index must be an integer, got {type(index).__name__}")
        n = len(self)
        if index < 0:
            index += n
        if not 0 <= index < n:
            raise IndexError(f"frame {index} out of range for a sequence of {n} frames")
        pose = self.trajectory.poses[index]
        view = self._renderer.render(self.intrinsics, pose, noise_seed=[self.config["seed"], 3, int(index)])
        return Frame(
            index=int(index),
            timestamp=float(self.trajectory.timestamps[index]),
            rgb=view.rgb,
            intrinsics=self.intrinsics,
            gt_depth=view.depth,
            gt_normal=view.normal,
            gt_pose=pose.copy(),
            gt_semantic=view.semantic,
            source=f"{self.name} frame {index}",
        )

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self[i]

    @property
    def gt_trajectory(self) -> Trajectory:
        """The ground-truth trajectory (T_wc), named as on the dataset loaders."""
        return self.trajectory

    @property
    def timestamps(self) -> np.ndarray:
        """Frame times in seconds (N)."""
        return self.trajectory.timestamps

    @cached_property
    def mesh(self):
        """The ground-truth open3d.geometry.TriangleMesh in world coordinates (vertex colours = mean albedo)."""
        return self._renderer.geometry.to_open3d(self._renderer.atlas.mean_colour)

    def describe(self) -> str:
        k = self.intrinsics
        return (f"{self.name}: {len(self)} frames of {k.width}×{k.height}, fx={k.fx:.1f}, "
                f"{self.trajectory.path_length():.0f} m, {len(self._renderer.geometry.triangles)} triangles")


def _check_arguments(scene, frames, width, height, fx, fps, options) -> None:
    if scene not in SCENES:
        raise SlamPriorError(f"synthetic scene {scene!r} is unknown; choose one of {', '.join(SCENES)}")
    for name, value, low in (("frames", frames, 1), ("width", width, 8), ("height", height, 8)):
        if not isinstance(value, int | np.integer) or value < low:
            raise SlamPriorError(f"synthetic sequence: {name}={value!r} must be a whole number ≥ {low}")
    for name, value in (("fx", fx), ("fps", fps)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise SlamPriorError(f"synthetic sequence: {name}={value!r} must be a positive number (or None)")
    unknown = sorted(set(options) - set(OPTIONS))
    if unknown:
        raise SlamPriorError(f"synthetic sequence: unknown option(s) {', '.join(unknown)}; known: {', '.join(OPTIONS)}")
    if options.get("shadows") and scene != "driving":
        raise SlamPriorError("synthetic sequence: shadows are for outdoor scenes (a closed room shades itself); "
                             "drop --shadows (shadows=True) for indoor scenes")
    laps = options.get("laps", 1)
    if not (isinstance(laps, int | np.integer) and laps >= 1) or (laps > 1 and scene != "driving"):
        raise SlamPriorError(f"synthetic sequence: laps={laps!r} must be a whole number ≥ 1 (driving only: the "
                             "drive goes round its loop that many times)")
    speed = options.get("speed")
    if speed is not None and not (len(speed) == 2 and 0 < speed[0] <= speed[1]):
        raise SlamPriorError(f"synthetic sequence: speed={speed!r} must be (low, high) m/s with 0 < low ≤ high")


def _lighting(rng: np.random.Generator, scene: str, noise_sigma: float, fog_density: float | None,
              shadows: bool) -> Lighting:
    outdoor = scene == "driving"
    elevation = np.deg2rad(rng.uniform(20, 65) if outdoor else rng.uniform(50, 85))
    azimuth = rng.uniform(0, 2 * np.pi)
    sun = (np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation))
    if fog_density is None:
        fog_density = rng.uniform(0.0, 0.004) if outdoor else 0.0
    return Lighting(
        sun=tuple(float(x) for x in sun),
        ambient=float(rng.uniform(0.35, 0.5) if outdoor else rng.uniform(0.45, 0.6)),
        diffuse=float(rng.uniform(0.55, 0.8) if outdoor else rng.uniform(0.35, 0.5)),
        exposure=float(rng.uniform(0.85, 1.15)),
        white_balance=tuple(float(x) for x in 1 + rng.uniform(-0.06, 0.06, 3)),
        fog_density=float(fog_density),
        noise_sigma=float(noise_sigma),
        shadows=bool(shadows),
    )


def make_sequence(scene: str = "driving", frames: int = 100, seed: int = 0, width: int = 640, height: int = 192,
                  fx: float | None = None, fps: float | None = None, **options) -> SyntheticSequence:
    """A synthetic sequence of `frames` frames at `fps` (default 10 Hz driving, 30 Hz indoor).

    fx (pixels, fy = fx) defaults to a KITTI-like (driving) or NYU-like (indoor) field of view; the
    principal point is the image centre. Options: noise_sigma (8-bit levels, default 1),
    fog_density (1/m; default drawn from the seed), shadows (driving only: sun shadows, default False, slower),
    speed ((low, high) m/s), threads (raycasting, 0 = all cores), laps (driving: the loop is 1/laps of the path,
    so the drive goes round it `laps` times and revisits every place; default 1, one loop closing at the end when
    the drive is long enough).
    """
    _check_arguments(scene, frames, width, height, fx, fps, options)
    fps = float(fps if fps is not None else DEFAULT_FPS[scene])
    fx = float(fx if fx is not None else DEFAULT_FOCAL_PER_WIDTH[scene] * width)
    intrinsics = Pinhole(fx, fx, (width - 1) / 2, (height - 1) / 2, width, height)
    speed = tuple(options.get("speed") or DEFAULT_SPEED[scene])

    def stream(k: int) -> np.random.Generator:
        return np.random.default_rng([int(seed), k])

    if scene == "driving":
        motion = stream(_TRAJECTORY)
        speeds = driving.speed_profile(motion, frames, fps, speed)
        loop_length = float(speeds.sum() / fps) / int(options.get("laps", 1))  # closed when long enough
        builder, textures, loop, street = driving.build_driving_scene(stream(_LAYOUT), loop_length)
        poses = driving.drive(motion, loop, street, speeds, fps)
        camera_height = float(poses[0, 2, 3])  # the road is the plane z = 0 and the camera keeps its height
    else:
        builder, textures, room = indoor.build_indoor_scene(stream(_LAYOUT))
        poses = indoor.walk(stream(_TRAJECTORY), room, frames, fps, speed)
        camera_height = None  # a hand-held camera: its height changes
    lighting = _lighting(stream(_APPEARANCE), scene, options.get("noise_sigma", DEFAULT_NOISE_SIGMA),
                         options.get("fog_density"), options.get("shadows", False))
    renderer = Renderer(builder.build(), textures.atlas(), lighting, threads=int(options.get("threads", 0)))
    trajectory = Trajectory(np.arange(frames) / fps, poses, {"source": f"synthetic {scene} seed {seed}"})
    config = {"scene": scene, "frames": int(frames), "seed": int(seed), "width": int(width), "height": int(height),
              "fx": fx, "fps": fps, **{k: (list(v) if isinstance(v, tuple) else v) for k, v in options.items()
                                       if k != "threads"}}
    sequence = SyntheticSequence(scene, renderer, intrinsics, trajectory, config, camera_height)
    log.debug("%s", sequence.describe())
    return sequence
