"""ROS messages as the loaders need them, from messages deserialised by `rosbags` (ROS 1 and ROS 2 field
names both): images -> RGB uint8, camera_info -> Pinhole, pose messages -> 4×4 poses, header stamps -> seconds.

Image encodings follow `sensor_msgs/image_encodings` and cv_bridge's conversions. 16-bit images (mono16,
bayer_*16) become 8-bit by a right shift fixed per sequence (`sixteen_bit_shift`), so every frame of a
sequence has the same brightness scale, as optical flow needs.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError
from slam_prior.geometry.rotation import quat_xyzw_to_matrix

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped", "nav_msgs/msg/Odometry",
              "geometry_msgs/msg/PoseWithCovarianceStamped")

# encoding -> (channels, bytes per channel); cv_bridge reads 8UC1/8UC3 as mono8/bgr8
_LAYOUTS = {"mono8": (1, 1), "8UC1": (1, 1), "mono16": (1, 2), "16UC1": (1, 2), "rgb8": (3, 1), "bgr8": (3, 1),
            "8UC3": (3, 1), "rgba8": (4, 1), "bgra8": (4, 1), "8UC4": (4, 1)}
_TO_RGB = {"mono8": cv2.COLOR_GRAY2RGB, "8UC1": cv2.COLOR_GRAY2RGB, "mono16": cv2.COLOR_GRAY2RGB,
           "16UC1": cv2.COLOR_GRAY2RGB, "rgb8": None, "bgr8": cv2.COLOR_BGR2RGB, "8UC3": cv2.COLOR_BGR2RGB,
           "rgba8": cv2.COLOR_RGBA2RGB, "bgra8": cv2.COLOR_BGRA2RGB, "8UC4": cv2.COLOR_BGRA2RGB}
# ROS names the colour filter by its top-left 2×2 block, OpenCV by the block one pixel down and right
_BAYER_TO_RGB = {"rggb": cv2.COLOR_BayerBG2RGB, "bggr": cv2.COLOR_BayerRG2RGB, "gbrg": cv2.COLOR_BayerGR2RGB,
                 "grbg": cv2.COLOR_BayerGB2RGB}
ENCODINGS = sorted([*_LAYOUTS, *(f"bayer_{p}{b}" for p in _BAYER_TO_RGB for b in (8, 16))])


def field(msg, *names):
    """The first of `names` that `msg` has (ROS 1 and ROS 2 spell some fields differently: K / k)."""
    for name in names:
        if hasattr(msg, name):
            return getattr(msg, name)
    raise AttributeError(f"message {type(msg).__name__} has none of {names}")


def stamp_seconds(msg) -> float:
    """Header stamp in seconds (sec + nanosec)."""
    stamp = msg.header.stamp
    return stamp.sec + stamp.nanosec * 1e-9


def _layout(encoding: str) -> tuple[int, int]:
    if encoding.startswith("bayer_") and encoding[6:10] in _BAYER_TO_RGB and encoding[10:] in ("8", "16"):
        return 1, 2 if encoding.endswith("16") else 1
    if encoding not in _LAYOUTS:
        raise SlamPriorError(f"image encoding {encoding!r} is not supported; use one of {', '.join(ENCODINGS)}")
    return _LAYOUTS[encoding]


def raw_pixels(msg) -> np.ndarray:
    """A sensor_msgs/Image's pixels as H×W (×C) uint8 or uint16 (native byte order), row padding removed."""
    channels, size = _layout(msg.encoding)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    row = width * channels * size
    if step < row or data.size < step * height:
        raise SlamPriorError(f"image of {width}×{height} {msg.encoding}: {data.size} bytes with step {step}, "
                             f"expected at least {height} rows of {row} bytes (a truncated or mislabelled image)")
    rows = data[: step * height].reshape(height, step)[:, :row]
    if size == 2:
        rows = np.ascontiguousarray(rows).view(">u2" if msg.is_bigendian else "<u2").astype(np.uint16)
    return rows.reshape(height, width, channels) if channels > 1 else rows.reshape(height, width)


def sixteen_bit_shift(pixels: np.ndarray) -> int:
    """Right shift that maps a 16-bit image's significant bits onto 8 (0 for 8-bit images): a 12-bit camera's
    values 0–4095 shift by 4. Taken once from a sequence's first frame."""
    if pixels.dtype != np.uint16:
        return 0
    bits = max(8, math.ceil(math.log2(int(pixels.max()) + 1)))
    return bits - 8


def to_rgb(pixels: np.ndarray, encoding: str, shift: int = 0) -> np.ndarray:
    """H×W×3 uint8 RGB from raw pixels of an encoding (16-bit ones shifted right by `shift`, then clipped)."""
    if pixels.dtype == np.uint16:
        pixels = np.minimum(pixels >> shift, 255).astype(np.uint8)
    if encoding.startswith("bayer_"):
        return cv2.cvtColor(pixels, _BAYER_TO_RGB[encoding[6:10]])
    code = _TO_RGB[encoding]
    return np.ascontiguousarray(pixels) if code is None else cv2.cvtColor(pixels, code)


def decode_compressed(msg) -> np.ndarray:
    """A sensor_msgs/CompressedImage (jpeg, png) as decoded by OpenCV: H×W (×3 BGR), uint8 or uint16."""
    fmt = msg.format.lower()
    if "compresseddepth" in fmt:
        raise SlamPriorError(f"compressed image format {msg.format!r} is a depth image, not a camera image")
    data = np.asarray(msg.data, dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise SlamPriorError(f"compressed image ({msg.format!r}, {data.size} bytes) cannot be decoded as JPEG or "
                             "PNG (corrupt data or another codec)")
    return image


def compressed_encoding(image: np.ndarray, fmt: str = "") -> str:
    """The raw encoding of a decoded compressed image (OpenCV decodes colour as BGR). A Bayer image is
    compressed as it is (format 'bayer_rggb8; png compressed'): the pattern before the ';' is kept, so that
    it is demosaiced."""
    original = fmt.split(";")[0].strip().lower()
    if image.ndim == 2:
        if original.startswith("bayer_") and original[6:10] in _BAYER_TO_RGB:
            return f"{original[:10]}{16 if image.dtype == np.uint16 else 8}"
        return "mono16" if image.dtype == np.uint16 else "mono8"
    return {3: "bgr8", 4: "bgra8"}[image.shape[2]]


def camera_from_info(msg, rectified: bool = False) -> Pinhole:
    """Intrinsics and distortion of a sensor_msgs/CameraInfo (K; D by distortion_model); for a rectified
    image topic (image_rect…) the projection P's left 3×3 and no distortion, as image_proc publishes them."""
    K = np.asarray(field(msg, "k", "K"), dtype=np.float64).reshape(3, 3)
    dist = tuple(float(d) for d in field(msg, "d", "D"))
    if rectified:
        K = np.asarray(field(msg, "p", "P"), dtype=np.float64).reshape(3, 4)[:, :3]
        dist = ()
    model = msg.distortion_model
    width, height = int(msg.width), int(msg.height)
    if K[0, 0] <= 0:
        raise SlamPriorError("camera_info has no intrinsics (K is zero: an uncalibrated camera); pass --fx --fy "
                             "--cx --cy")
    roi = getattr(msg, "roi", None)
    cropped = roi is not None and (int(roi.width) not in (0, width) or int(roi.height) not in (0, height)
                                   or int(roi.x_offset) or int(roi.y_offset))
    if int(getattr(msg, "binning_x", 0)) > 1 or int(getattr(msg, "binning_y", 0)) > 1 or cropped:
        raise SlamPriorError("camera_info with binning or a region of interest is not supported; pass --fx --fy "
                             "--cx --cy of the published images")
    if not any(dist):
        dist = ()
    elif model == "plumb_bob":
        dist = dist[:5]
    elif model == "rational_polynomial":
        dist = (dist + (0.0,) * 8)[:8]
    elif model != "equidistant":
        raise SlamPriorError(f"camera_info distortion model {model!r} is not supported; use plumb_bob, "
                             "rational_polynomial or equidistant, or pass --fx --fy --cx --cy --dist")
    skew = K[0, 1]
    if abs(skew) > 1e-9:
        raise SlamPriorError(f"camera_info K has skew {skew}; skewed cameras are not supported")
    return Pinhole(K[0, 0], K[1, 1], K[0, 2], K[1, 2], width, height, dist=dist, fisheye=model == "equidistant")


def _matrix(translation, rotation) -> np.ndarray:
    """4×4 from a translation (x, y, z fields) and a quaternion (x, y, z, w fields)."""
    q = np.array([rotation.x, rotation.y, rotation.z, rotation.w], dtype=np.float64)
    if not np.linalg.norm(q) > 0:
        raise SlamPriorError("a ground-truth pose has a zero quaternion")
    pose = np.eye(4)
    pose[:3, :3] = quat_xyzw_to_matrix(q)
    pose[:3, 3] = [translation.x, translation.y, translation.z]
    return pose


def pose_matrix(msg, msgtype: str) -> np.ndarray:
    """The 4×4 pose (T_world_body) of a PoseStamped, PoseWithCovarianceStamped, TransformStamped or Odometry."""
    if msgtype == "geometry_msgs/msg/TransformStamped":
        return _matrix(msg.transform.translation, msg.transform.rotation)
    pose = msg.pose.pose if msgtype in ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseWithCovarianceStamped") \
        else msg.pose
    return _matrix(pose.position, pose.orientation)
