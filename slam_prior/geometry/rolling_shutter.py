"""Rolling-shutter correction for rotation: every image row is warped to the camera orientation at the
middle row's time, so that the tracker sees a global-shutter image.

A rolling-shutter sensor exposes row v at t_mid + (v − H/2) / H · readout (readout: seconds from the first
row to the last; the frame's timestamp is taken as the middle row's time). Under a camera-frame angular
velocity ω (rad/s) a direction d seen at t_mid is seen at row time t in direction exp(−[ω]× t) d, so the
corrected pixel x reads the captured image at K exp(−[ω]× t_v) K⁻¹ x, with t_v the time of x's own row —
first order in the row offset (the source row's time is taken as the target row's: ~1 ms off at 3 rad/s on
TUM fr1), and the translation within one readout is neglected. Written by hand: OpenCV and Open3D have no
rolling-shutter model.

The angular velocities come from a tracked trajectory (central differences), so a run corrects its frames
after a first tracking pass; see `pipeline.run_pipeline`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np
import pypose as pp
import torch

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError
from slam_prior.types import DepthPrediction, Frame, Trajectory

MAX_RATE = 10.0  # rad/s (~570°/s); larger rates come from a tracking restart, not from the camera


def _so3_exp(rotvecs: np.ndarray) -> np.ndarray:
    """(N, 3) rotation vectors (rad) → (N, 3, 3) rotation matrices."""
    return pp.so3(torch.from_numpy(np.ascontiguousarray(rotvecs, dtype=np.float64))).Exp().matrix().numpy()


def _so3_log(rotations: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices → (N, 3) rotation vectors (rad)."""
    so3 = pp.mat2SO3(torch.from_numpy(np.ascontiguousarray(rotations, dtype=np.float64)), check=False)
    return so3.Log().tensor().numpy()


def angular_velocities(trajectory: Trajectory) -> np.ndarray:
    """(N, 3) camera-frame angular velocity (rad/s) at each pose of a camera-to-world trajectory: central
    differences over the neighbouring poses (one-sided at the ends; zeros for a single pose). Rates above
    MAX_RATE (a relocalised or restarted segment's jump) and those of equal timestamps are set to zero."""
    n = len(trajectory)
    if n < 2:
        return np.zeros((n, 3))
    before = np.maximum(np.arange(n) - 1, 0)
    after = np.minimum(np.arange(n) + 1, n - 1)
    poses, stamps = trajectory.poses, trajectory.timestamps
    relative = np.linalg.inv(poses[before])[:, :3, :3] @ poses[after][:, :3, :3]
    dt = stamps[after] - stamps[before]
    rates = _so3_log(relative) / np.where(dt > 1e-6, dt, np.inf)[:, None]
    rates[np.linalg.norm(rates, axis=1) > MAX_RATE] = 0.0
    return rates


@dataclass(frozen=True)
class Unrolling:
    """The correction of one rolling-shutter frame. A pixel of row v of the corrected image looks along d (z = 1) in
    the middle row's camera frame; it is read from the captured image along R_v d, R_v = exp(−[ω]× t_v), with the
    time t_v of the corrected row, not of the captured row it lands on (first order, see the module's note)."""

    map_x: np.ndarray  # H×W float32: the captured image's column each corrected pixel reads (cv2.remap)
    map_y: np.ndarray  # H×W float32: its row
    depth_ratio: np.ndarray  # H×W float32: z in the middle row's frame over z in the captured row's, 1 / (R_v d)_z
    rotations: np.ndarray  # H×3×3 float64: R_v of each corrected row (captured-row frame ← middle-row frame)


def unrolling(camera: Pinhole, omega: np.ndarray, readout: float) -> Unrolling:
    """The maps that take a rolling-shutter image (and per-pixel geometry) to the middle row's orientation."""
    h, w = camera.height, camera.width
    times = (np.arange(h) - h / 2) / h * readout
    k = camera.K
    rotations = _so3_exp(-np.outer(times, omega))
    homographies = k @ rotations @ np.linalg.inv(k)  # one per row, H×3×3
    uv = camera.pixel_grid()
    pixels = np.stack([uv[..., 0], uv[..., 1], np.ones((h, w))], axis=1)  # H×3×W
    source = homographies @ pixels  # its third row is (R_v d)_z: K's third row is (0, 0, 1)
    return Unrolling((source[:, 0] / source[:, 2]).astype(np.float32), (source[:, 1] / source[:, 2]).astype(np.float32),
                     (1.0 / source[:, 2]).astype(np.float32), rotations)


def unroll_depth(depth: np.ndarray, correction: Unrolling) -> np.ndarray:
    """A captured frame's z-depth (metres, 0 = invalid) at the corrected pixels, in the middle row's frame
    (nearest neighbour: no depth mixed across an edge)."""
    source = cv2.remap(depth, correction.map_x, correction.map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                       borderValue=0)
    return (source * correction.depth_ratio).astype(np.float32)


def unroll_prediction(prediction: DepthPrediction, correction: Unrolling) -> DepthPrediction:
    """A depth prediction made on the captured image, moved to the corrected one: depth as `unroll_depth`,
    normals rotated into the middle row's frame, confidence and kappa resampled (nearest)."""

    def resample(values: np.ndarray | None) -> np.ndarray | None:
        if values is None:
            return None
        return cv2.remap(values, correction.map_x, correction.map_y, cv2.INTER_NEAREST,
                         borderMode=cv2.BORDER_REPLICATE)

    normal = resample(prediction.normal)
    if normal is not None:  # n_middle = R_vᵀ n_captured, row by row
        normal = np.einsum("vij,vwi->vwj", correction.rotations, normal).astype(np.float32)
    return DepthPrediction(depth=unroll_depth(prediction.depth, correction), normal=normal,
                           confidence=resample(prediction.confidence), kappa=resample(prediction.kappa))


def unroll_frame(frame: Frame, omega: np.ndarray, readout: float) -> Frame:
    """The frame with its image (bilinear) and ground-truth depth (`unroll_depth`) corrected for a camera-frame
    angular velocity `omega` (rad/s) and a row readout time `readout` (s); other fields unchanged."""
    if readout == 0 or not np.any(omega):
        return frame
    correction = unrolling(frame.intrinsics, np.asarray(omega, dtype=np.float64), readout)
    rgb = cv2.remap(frame.rgb, correction.map_x, correction.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    depth = None if frame.gt_depth is None else unroll_depth(frame.gt_depth, correction)
    return replace(frame, rgb=rgb, gt_depth=depth)


class UnrolledFrames(Sequence):
    """A frame sequence whose frames are corrected, as they are read, for the angular velocities of a
    trajectory tracked on them (one row per frame, in order)."""

    def __init__(self, frames: Sequence[Frame], omegas: np.ndarray, readout: float) -> None:
        if len(omegas) != len(frames):
            raise SlamPriorError(f"rolling shutter: {len(omegas)} rotation rates for {len(frames)} frames; the first "
                                 "pass must track every frame")
        self.frames, self.omegas, self.readout = frames, np.asarray(omegas), float(readout)
        self.gt_mesh_path = getattr(frames, "gt_mesh_path", None)

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, n):
        if isinstance(n, slice):
            return [self[i] for i in range(*n.indices(len(self)))]
        return unroll_frame(self.frames[n], self.omegas[n], self.readout)
