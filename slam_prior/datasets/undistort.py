"""Lens undistortion of frames on load: every frame of a distorted camera is remapped once onto the
pinhole camera with the same K (OpenCV's standard or fisheye model and remap tables), so that SLAM, the prior
and the map see only pinhole images. Pixels that fall outside the raw image become black (RGB) or invalid (labels)."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from slam_prior.camera import Pinhole
from slam_prior.types import Frame


class Undistortion:
    """Remap tables of one distorted camera (built once: about 20 ms for 640×480)."""

    def __init__(self, camera: Pinhole):
        self.raw = camera
        self.camera = camera.undistorted()
        K, dist = camera.K, np.array(camera.dist)
        if camera.fisheye:
            self.map_x, self.map_y = cv2.fisheye.initUndistortRectifyMap(K, dist, np.eye(3), K, camera.size,
                                                                         cv2.CV_32FC1)
        else:
            self.map_x, self.map_y = cv2.initUndistortRectifyMap(K, dist, None, K, camera.size, cv2.CV_32FC1)

    def image(self, rgb: np.ndarray) -> np.ndarray:
        """Bilinear remap of a raw image (H×W×C uint8) onto the pinhole camera."""
        return cv2.remap(rgb, self.map_x, self.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def labels(self, labels: np.ndarray) -> np.ndarray:
        """Nearest-neighbour remap of per-pixel labels (depth, normals, classes): values are not blended
        across edges; outside the raw image 0 (invalid). Normals keep their raw-ray direction, which differs
        from the pinhole ray by the small distortion angle."""
        return cv2.remap(labels, self.map_x, self.map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)

    def frame(self, frame: Frame) -> Frame:
        """The frame seen by the pinhole camera."""
        remap = {name: self.labels(value) for name in ("gt_depth", "gt_normal", "gt_semantic")
                 if (value := getattr(frame, name)) is not None}
        return replace(frame, rgb=self.image(frame.rgb), intrinsics=self.camera, **remap)
