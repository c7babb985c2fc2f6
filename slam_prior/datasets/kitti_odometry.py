"""KITTI odometry sequence: `image_2/*.png`, `calib.txt` (P2 -> intrinsics), `times.txt`,
ground-truth poses `ROOT/poses/XX.txt` when present, and optional per-frame ground truth folders
`depth_2/` (16-bit PNG, metres = value / 256, 0 invalid), `normal_2/`, `semantic_2/`
(same file names as the images) and `mesh.ply` (the ground-truth surface in the first camera's frame),
as slam_prior.synthetic writes them.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from slam_prior.camera import Pinhole
from slam_prior.datasets.base import FrameSequence, list_images
from slam_prior.errors import SlamPriorError
from slam_prior.io.images import KITTI_DEPTH_SCALE, read_depth_png, read_label_png, read_normal_png, read_rgb
from slam_prior.io.trajectory import read_kitti, read_timestamps
from slam_prior.types import Frame

log = logging.getLogger(__name__)

KITTI_FPS = 10.0
KITTI_CAMERA_HEIGHT = 1.65  # m, the published height of KITTI's cameras above the road


def read_calib_projection(path: Path, name: str) -> np.ndarray:
    """The 3×4 projection matrix `name` (e.g. 'P2') of a KITTI calib.txt."""
    if not path.is_file():
        raise SlamPriorError(f"{path}: calibration file not found; a KITTI sequence needs calib.txt with {name}")
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        key, _, rest = line.partition(":")
        if key.strip() != name:
            continue
        try:
            values = np.array([float(v) for v in rest.split()], dtype=np.float64)
        except ValueError:
            raise SlamPriorError(f"{path}:{number}: {name} has a value that is not a number") from None
        if values.shape != (12,):
            raise SlamPriorError(f"{path}:{number}: {name} needs 12 numbers, found {values.size}")
        return values.reshape(3, 4)
    raise SlamPriorError(f"{path}: no {name} line; the calibration of camera {name[1:]} is needed")


class KittiOdometry(FrameSequence):
    """One KITTI odometry sequence folder (or a root folder plus `sequence`, e.g. '00')."""

    def __init__(
        self,
        path: str | Path,
        sequence: str | None = None,
        camera: int | str = 2,
        depth_dir: str | Path | None = None,
        poses: str | Path | None = None,
    ):
        path = Path(path)
        if str(camera) not in ("0", "1", "2", "3"):
            raise SlamPriorError(f"KITTI camera must be 0, 1, 2 or 3 (image_0 … image_3), got {camera!r}")
        camera = int(camera)
        if not path.exists():
            raise SlamPriorError(f"{path}: KITTI sequence folder not found; check the path")
        if sequence is not None:
            sequence = f"{int(sequence):02d}" if str(sequence).isdigit() else str(sequence)
            path = path / "sequences" / sequence
        elif (path / "sequences").is_dir() and not (path / f"image_{camera}").is_dir():
            found = sorted(p.name for p in (path / "sequences").iterdir() if p.is_dir())
            raise SlamPriorError(
                f"{path}: this is a KITTI root with sequences {', '.join(found) or 'none'}; "
                f"pass one, e.g. {path}/sequences/00 or --sequence 00"
            )
        self.root = path
        self.name = f"kitti_odometry {path.name}"
        image_dir = path / f"image_{camera}"
        if not image_dir.is_dir():
            present = sorted(p.name for p in path.glob("image_*")) if path.is_dir() else []
            hint = f"found {', '.join(present)}; choose another camera" if present else "is this a KITTI sequence?"
            raise SlamPriorError(f"{image_dir}: image folder not found ({hint})")
        self.images = list_images(image_dir)
        P = read_calib_projection(path / "calib.txt", f"P{camera}")
        first = read_rgb(self.images[0])
        try:
            self.intrinsics = Pinhole(P[0, 0], P[1, 1], P[0, 2], P[1, 2], first.shape[1], first.shape[0])
        except SlamPriorError as exc:
            raise SlamPriorError(f"{path / 'calib.txt'}: P{camera}: {exc}") from None

        times_path = path / "times.txt"
        if times_path.is_file():
            self.timestamps = read_timestamps(times_path)
            if len(self.timestamps) != len(self.images):
                raise SlamPriorError(
                    f"{times_path}: {len(self.timestamps)} timestamps for {len(self.images)} images in {image_dir}"
                )
        else:
            log.warning("%s: no times.txt; assuming %g Hz", path, KITTI_FPS)
            self.timestamps = np.arange(len(self.images)) / KITTI_FPS

        pose_file = Path(poses) if poses is not None else self._find_pose_file(path)
        self.gt_trajectory = None if pose_file is None else read_kitti(pose_file, self.timestamps)

        self.depth_dir = Path(depth_dir) if depth_dir is not None else path / f"depth_{camera}"
        if depth_dir is not None and not self.depth_dir.is_dir():
            raise SlamPriorError(f"{self.depth_dir}: ground-truth depth folder not found")
        self.normal_dir = path / f"normal_{camera}"
        self.semantic_dir = path / f"semantic_{camera}"
        mesh = path / "mesh.ply"  # ground-truth surface in the first camera's frame (synthetic sequences)
        self.gt_mesh_path = mesh if mesh.is_file() else None

    @staticmethod
    def _find_pose_file(path: Path) -> Path | None:
        for candidate in (path.parent.parent / "poses" / f"{path.name}.txt", path / "poses.txt"):
            if candidate.is_file():
                return candidate
        return None

    def __len__(self) -> int:
        return len(self.images)

    def _optional(self, folder: Path, image: Path, reader):
        candidate = folder / f"{image.stem}.png"
        return reader(candidate) if candidate.is_file() else None

    def _load(self, index: int) -> Frame:
        image = self.images[index]
        depth = self._optional(self.depth_dir, image, lambda p: read_depth_png(p, KITTI_DEPTH_SCALE))
        return Frame(
            index=index,
            timestamp=float(self.timestamps[index]),
            rgb=self._read_checked_rgb(image),
            intrinsics=self.intrinsics,
            gt_depth=depth,
            gt_normal=self._optional(self.normal_dir, image, read_normal_png),
            gt_pose=None if self.gt_trajectory is None else self.gt_trajectory.poses[index].copy(),
            gt_semantic=self._optional(self.semantic_dir, image, read_label_png),
            source=str(image),
        )

