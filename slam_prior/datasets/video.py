"""A video file read through OpenCV, intrinsics as for an image folder (options or an intrinsics
file beside the video). Frames are decoded on demand; reading in order does not seek. Ground-truth poses
from `ground_truth` (a KITTI or TUM file; frame times are index / fps)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from slam_prior.datasets.base import FrameSequence
from slam_prior.datasets.ground_truth import frame_poses
from slam_prior.datasets.intrinsics import resolve_intrinsics
from slam_prior.errors import SlamPriorError
from slam_prior.types import Frame

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")


class Video(FrameSequence):
    def __init__(self, path: str | Path, fx: float | None = None, fy: float | None = None,
                 cx: float | None = None, cy: float | None = None,
                 dist: tuple[float, ...] | None = None, ground_truth: str | Path | None = None):
        path = Path(path)
        if not path.is_file():
            raise SlamPriorError(f"{path}: video file not found; check the path")
        self.path = path
        self.name = f"video {path.name}"
        self._capture = self._open()
        self.fps = self._capture.get(cv2.CAP_PROP_FPS) or 0.0
        self._frame_count = self._count_frames()
        if self._frame_count == 0:
            raise SlamPriorError(f"{path}: no frames could be decoded; is it a video OpenCV can read?")
        self._capture = self._open()
        self._next = 0
        first = self._read(0)
        height, width = first.shape[:2]
        options = {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "dist": dist}
        self.intrinsics = resolve_intrinsics(options, path.parent, width, height)
        self.gt_poses = [None] * self._frame_count
        if ground_truth is not None:
            self.gt_poses = frame_poses(ground_truth, np.array([self._timestamp(i) for i in range(len(self))]))

    def _open(self) -> cv2.VideoCapture:
        capture = cv2.VideoCapture(str(self.path))
        if not capture.isOpened():
            raise SlamPriorError(f"{self.path}: OpenCV cannot open this video (unknown container or codec)")
        return capture

    def _count_frames(self) -> int:
        # CAP_PROP_FRAME_COUNT is an estimate from the container header; counting is exact.
        count = 0
        while self._capture.grab():
            count += 1
        return count

    def __len__(self) -> int:
        return self._frame_count

    def _read(self, index: int) -> np.ndarray:
        if index != self._next:
            self._capture.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, bgr = self._capture.read()
        if not ok or bgr is None:
            raise SlamPriorError(f"{self.path}: cannot decode frame {index}")
        self._next = index + 1
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def _load(self, index: int) -> Frame:
        rgb = self._read(index)
        h, w = rgb.shape[:2]
        if (w, h) != self.intrinsics.size:
            raise SlamPriorError(f"{self.path}: frame {index} is {w}×{h}, the first frame is {self.intrinsics.size}")
        return Frame(index=index, timestamp=self._timestamp(index), rgb=rgb, intrinsics=self.intrinsics,
                     gt_pose=self.gt_poses[index], source=f"{self.path}#{index}")

    def _timestamp(self, index: int) -> float:
        return index / self.fps if self.fps > 0 else float(index)
