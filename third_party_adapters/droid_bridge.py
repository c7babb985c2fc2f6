"""DROID-SLAM's RGB-D mode fed with our metric depth (the Metric3D v2 paper's "Droid + Ours"), optional.

Needs princeton-vl DROID-SLAM (https://github.com/princeton-vl/DROID-SLAM: its `droid_slam` folder on
`sys.path` or installed, its compiled CUDA extensions, `droid.pth`) and a CUDA GPU; `require()` says
which is missing. The conversions between our frames and DROID's inputs and outputs are plain numpy and
need neither:

- DROID takes BGR uint8 images 1×3×H×W with H, W multiples of 8 (its demo resizes to about 384·512
  pixels and crops to multiples of 8), intrinsics (fx, fy, cx, cy) of that image, and in RGB-D mode a
  z-depth map H×W in metres of the same image (0 = no depth).
- `Droid.terminate` returns one row [tx, ty, tz, qx, qy, qz, qw] per frame: camera-to-world poses
  (the inverse of its world-to-camera keyframe poses) in the frame of the first camera.
"""

from __future__ import annotations

import math
from argparse import Namespace
from collections.abc import Callable, Sequence

import cv2
import numpy as np

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError
from slam_prior.geometry.rotation import quat_xyzw_to_matrix
from slam_prior.types import DepthPrediction, Frame, Trajectory

DROID_PIXELS = 384 * 512  # image area DROID's demo resizes to
# DROID-SLAM's demo defaults (its demo.py); `frontend_*` / `backend_*` are the keyframe-graph settings
DROID_OPTIONS = {
    "buffer": 512, "beta": 0.3, "filter_thresh": 2.4, "warmup": 8, "keyframe_thresh": 4.0,
    "frontend_thresh": 16.0, "frontend_window": 25, "frontend_radius": 2, "frontend_nms": 1,
    "backend_thresh": 22.0, "backend_radius": 2, "backend_nms": 3, "upsample": False, "motion_damping": 0.5,
    "stereo": False, "disable_vis": True,
}


def droid_image_size(height: int, width: int, pixels: int = DROID_PIXELS) -> tuple[int, int]:
    """(resized H, W) before the crop: the aspect ratio kept, about `pixels` pixels."""
    factor = math.sqrt(pixels / (height * width))
    return int(height * factor), int(width * factor)


def to_droid_inputs(rgb: np.ndarray, depth: np.ndarray | None, camera: Pinhole,
                    pixels: int = DROID_PIXELS) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """One frame as DROID wants it: (BGR uint8 3×h×w, z-depth h×w float32 metres or None, intrinsics (4,)
    float32 of the resized and cropped image). h, w: `droid_image_size` cropped down to multiples of 8
    (the crop keeps the top-left, so cx, cy are unchanged by it)."""
    if rgb.shape[:2] != (camera.height, camera.width):
        raise SlamPriorError(f"DROID bridge: image is {rgb.shape[1]}×{rgb.shape[0]} but the camera is "
                             f"{camera.width}×{camera.height}")
    h1, w1 = droid_image_size(camera.height, camera.width, pixels)
    sx, sy = w1 / camera.width, h1 / camera.height
    h8, w8 = h1 - h1 % 8, w1 - w1 % 8
    bgr = cv2.resize(rgb[..., ::-1], (w1, h1), interpolation=cv2.INTER_AREA)[:h8, :w8]
    intrinsics = np.array([camera.fx * sx, camera.fy * sy, camera.cx * sx, camera.cy * sy], np.float32)
    resized_depth = None
    if depth is not None:  # nearest: no depth invented across object boundaries
        resized_depth = cv2.resize(depth.astype(np.float32), (w1, h1), interpolation=cv2.INTER_NEAREST)[:h8, :w8]
    return np.ascontiguousarray(bgr.transpose(2, 0, 1)), resized_depth, intrinsics


def trajectory_from_droid(poses: np.ndarray, timestamps: np.ndarray) -> Trajectory:
    """DROID's N×7 [t, q_xyzw] camera-to-world rows → our Trajectory (T_wc 4×4), relative to the first."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 7 or len(poses) != len(timestamps):
        raise SlamPriorError(f"DROID bridge: expected {len(timestamps)}×7 poses, got {poses.shape}")
    matrices = np.tile(np.eye(4), (len(poses), 1, 1))
    matrices[:, :3, :3] = quat_xyzw_to_matrix(poses[:, 3:])
    matrices[:, :3, 3] = poses[:, :3]
    return Trajectory(np.asarray(timestamps, np.float64), matrices, {"source": "DROID-SLAM"}).relative_to_first()


def _droid_module():
    try:
        import torch
        from droid import Droid
    except ImportError as exc:
        raise SlamPriorError(
            f"DROID-SLAM is not importable ({exc}): build https://github.com/princeton-vl/DROID-SLAM "
            "(python setup.py install) and put its droid_slam folder on PYTHONPATH; or use `slam-prior run`, "
            "our own CPU tracker"
        ) from None
    if not torch.cuda.is_available():
        raise SlamPriorError("DROID-SLAM needs a CUDA GPU and none is available; use `slam-prior run` on the CPU")
    return torch, Droid


def require() -> None:
    """Raise SlamPriorError unless DROID-SLAM imports and a CUDA GPU is present."""
    _droid_module()


def run_droid_rgbd(frames: Sequence[Frame], predict: Callable[[Frame], DepthPrediction | None], weights: str,
                   options: dict | None = None) -> Trajectory:
    """Track `frames` with DROID-SLAM in RGB-D mode, the depth of each frame from `predict` (our metric
    prior; None or an empty map: that frame has no depth). Returns the camera-to-world trajectory."""
    torch, Droid = _droid_module()
    droid = None
    timestamps = []

    def stream():  # DROID's trajectory filler re-reads the images (without depth)
        for t in range(len(frames)):
            image, _, intrinsics = to_droid_inputs(frames[t].rgb, None, frames[t].intrinsics)
            yield t, torch.from_numpy(image)[None], torch.from_numpy(intrinsics).cuda()

    for t in range(len(frames)):
        frame = frames[t]
        prediction = predict(frame)
        depth = None if prediction is None else prediction.depth
        image, depth, intrinsics = to_droid_inputs(frame.rgb, depth, frame.intrinsics)
        if droid is None:  # DROID's buffers are sized by the first image
            droid = Droid(Namespace(weights=weights, image_size=list(image.shape[1:]),
                                    **{**DROID_OPTIONS, **(options or {})}))
        droid.track(t, torch.from_numpy(image)[None],
                    None if depth is None else torch.from_numpy(depth).cuda(),
                    intrinsics=torch.from_numpy(intrinsics).cuda())
        timestamps.append(frame.timestamp)
    return trajectory_from_droid(droid.terminate(stream()), np.asarray(timestamps))
