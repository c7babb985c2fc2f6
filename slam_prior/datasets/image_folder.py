"""A folder of images (sorted naturally) with intrinsics from options or an intrinsics file.

Timestamps come from `times.txt` beside the images (one per image) or are index / fps. Ground-truth poses
from `ground_truth` (a KITTI or TUM file) or a `poses.txt` / `groundtruth.txt` beside the images.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from slam_prior.datasets.base import FrameSequence, list_images
from slam_prior.datasets.ground_truth import find_in_folder, frame_poses
from slam_prior.datasets.intrinsics import resolve_intrinsics
from slam_prior.errors import SlamPriorError
from slam_prior.io.images import read_rgb
from slam_prior.io.trajectory import read_timestamps
from slam_prior.types import Frame

logger = logging.getLogger(__name__)


class ImageFolder(FrameSequence):
    def __init__(self, path: str | Path, fps: float = 10.0, fx: float | None = None, fy: float | None = None,
                 cx: float | None = None, cy: float | None = None,
                 dist: tuple[float, ...] | None = None, ground_truth: str | Path | None = None):
        path = Path(path)
        self.root = path
        self.name = f"image_folder {path.name}"
        self.images = list_images(path)
        first = read_rgb(self.images[0])
        options = {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "dist": dist}
        self.intrinsics = resolve_intrinsics(options, path, first.shape[1], first.shape[0])
        times = path / "times.txt"
        if times.is_file():
            self.timestamps = read_timestamps(times)
            if len(self.timestamps) != len(self.images):
                raise SlamPriorError(f"{times}: {len(self.timestamps)} timestamps for {len(self.images)} images")
        else:
            if not fps > 0:
                raise SlamPriorError(f"fps must be positive, got {fps}")
            self.timestamps = np.arange(len(self.images)) / float(fps)
        self.gt_poses = [None] * len(self.images)
        if ground_truth is not None:
            self.gt_poses = frame_poses(ground_truth, self.timestamps)
        elif (found := find_in_folder(path)) is not None:
            try:
                self.gt_poses = frame_poses(found, self.timestamps)
            except SlamPriorError as exc:  # a file of another kind beside the images: not the user's request
                logger.warning("%s; the folder is read without ground truth (pass --gt to use a file)", exc)

    def __len__(self) -> int:
        return len(self.images)

    def _load(self, index: int) -> Frame:
        return Frame(
            index=index,
            timestamp=float(self.timestamps[index]),
            rgb=self._read_checked_rgb(self.images[index]),
            intrinsics=self.intrinsics,
            gt_pose=self.gt_poses[index],
            source=str(self.images[index]),
        )
