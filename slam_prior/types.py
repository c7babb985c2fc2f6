"""Core data types: Frame, DepthPrediction, Trajectory.

Frames and units as in DESIGN: metres, seconds, pixels; z-depth float32 with 0 = invalid; normals are
unit vectors in the OpenCV camera frame pointing towards the camera; poses are camera-to-world T_wc.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError


@dataclass
class Frame:
    """One input image with its intrinsics and, when known, ground truth."""

    index: int
    timestamp: float
    rgb: np.ndarray  # H×W×3 uint8
    intrinsics: Pinhole
    gt_depth: np.ndarray | None = None  # H×W float32 metres, 0 = invalid
    gt_normal: np.ndarray | None = None  # H×W×3 float32 unit, camera frame
    gt_pose: np.ndarray | None = None  # 4×4 float64 T_wc
    gt_semantic: np.ndarray | None = None  # H×W uint8 class id
    source: str = ""  # where the frame came from (file path), for messages

    def __post_init__(self) -> None:
        check_rgb(self.rgb, where=self.source or f"frame {self.index}")
        h, w = self.rgb.shape[:2]
        if (self.intrinsics.width, self.intrinsics.height) != (w, h):
            raise SlamPriorError(
                f"{self.source or f'frame {self.index}'}: image is {w}×{h} but the intrinsics are for "
                f"{self.intrinsics.width}×{self.intrinsics.height}"
            )

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.intrinsics.size


def check_rgb(rgb: object, where: str = "image") -> np.ndarray:
    """Raise SlamPriorError unless `rgb` is an H×W×3 uint8 array; return it."""
    if not isinstance(rgb, np.ndarray):
        raise SlamPriorError(f"{where}: expected an H×W×3 uint8 numpy array, got {type(rgb).__name__}")
    if rgb.ndim == 2 or (rgb.ndim == 3 and rgb.shape[2] == 1):
        raise SlamPriorError(f"{where}: image is grayscale {rgb.shape}; pass RGB (H×W×3), e.g. cv2.cvtColor")
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise SlamPriorError(f"{where}: expected H×W×3 RGB, got shape {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise SlamPriorError(f"{where}: expected dtype uint8 (0-255), got {rgb.dtype}")
    return rgb


@dataclass
class DepthPrediction:
    """Output of a depth prior for one image, at the input image size."""

    depth: np.ndarray  # H×W float32 metres (z-depth), 0 = invalid
    normal: np.ndarray | None = None  # H×W×3 float32 unit vectors, camera frame, facing the camera
    confidence: np.ndarray | None = None  # H×W float32, larger = more confident
    kappa: np.ndarray | None = None  # H×W float32 normal concentration


@dataclass
class Trajectory:
    """Camera-to-world poses T_wc (N×4×4 float64) with timestamps (N, seconds)."""

    timestamps: np.ndarray
    poses: np.ndarray
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.poses = np.asarray(self.poses, dtype=np.float64)
        self.timestamps = np.asarray(self.timestamps, dtype=np.float64).reshape(-1)
        if self.poses.ndim != 3 or self.poses.shape[1:] != (4, 4):
            raise SlamPriorError(f"trajectory poses must be N×4×4, got {self.poses.shape}")
        if len(self.timestamps) != len(self.poses):
            raise SlamPriorError(
                f"trajectory has {len(self.poses)} poses but {len(self.timestamps)} timestamps"
            )

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) camera centres in the world frame, metres."""
        return self.poses[:, :3, 3].copy()

    @property
    def rotations(self) -> np.ndarray:
        """(N, 3, 3) camera-to-world rotations."""
        return self.poses[:, :3, :3].copy()

    def at(self, indices) -> Trajectory:
        """The poses at `indices` (positions in this trajectory), in their order."""
        return Trajectory(self.timestamps[indices], self.poses[indices], dict(self.meta))

    def relative_to_first(self) -> Trajectory:
        """The same trajectory expressed in the frame of its first camera (first pose = identity)."""
        if len(self) == 0:
            return Trajectory(self.timestamps.copy(), self.poses.copy(), dict(self.meta))
        first_inv = np.linalg.inv(self.poses[0])
        return Trajectory(self.timestamps.copy(), first_inv[None] @ self.poses, dict(self.meta))

    def path_length(self) -> float:
        """Total distance travelled, metres."""
        if len(self) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum())
