"""Write frames as a ROS recording with `rosbags`' writers: a ROS 1 `.bag`, or a ROS 2 bag folder with SQLite or
MCAP storage. Images go raw (`sensor_msgs/Image`, rgb8 or mono8) or compressed (`sensor_msgs/CompressedImage`,
JPEG or PNG), with a `sensor_msgs/CameraInfo` (plumb_bob, rational_polynomial or equidistant) and, given poses,
a `geometry_msgs/PoseStamped` topic. For tests and benchmarks that need recordings like a robot's.

Layout: `<namespace>/image_raw` (or `<namespace>/image_raw/compressed`), `<namespace>/camera_info`,
`pose_topic`; every message is received `receive_delay` seconds after its header stamp (a recorder's latency).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError
from slam_prior.geometry.rotation import matrix_to_quat_xyzw

FORMATS = ("ros1", "sqlite3", "mcap")


@dataclass
class RecordedFrame:
    """One frame to record: header stamp (s), RGB (H×W×3) or grey (H×W) uint8 pixels, optional pose T_wc."""

    timestamp: float
    image: np.ndarray
    pose: np.ndarray | None = None


def _nanoseconds(seconds: float) -> int:
    """Whole nanoseconds of a time in seconds (split first: seconds · 1e9 itself rounds to 256 ns at 1.7e18)."""
    whole = int(seconds // 1)
    return whole * 10**9 + round((seconds - whole) * 1e9)


def _time(typestore, seconds: float):
    nanoseconds = _nanoseconds(seconds)
    return typestore.types["builtin_interfaces/msg/Time"](sec=nanoseconds // 10**9, nanosec=nanoseconds % 10**9)


def _header(typestore, ros1: bool, seconds: float, frame_id: str, seq: int):
    Header = typestore.types["std_msgs/msg/Header"]
    stamp = _time(typestore, seconds)
    return Header(seq=seq, stamp=stamp, frame_id=frame_id) if ros1 else Header(stamp=stamp, frame_id=frame_id)


def _image_message(typestore, header, image: np.ndarray, compression: str | None, quality: int):
    if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
        raise SlamPriorError(f"frames to record must be H×W or H×W×3 uint8, got {image.dtype} {image.shape}")
    grey = image.ndim == 2
    if compression is not None:
        bgr = image if grey else cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
        params = [cv2.IMWRITE_JPEG_QUALITY, quality] if compression == "jpeg" else []
        ok, data = cv2.imencode(f".{'jpg' if compression == 'jpeg' else 'png'}", bgr, params)
        if not ok:
            raise SlamPriorError(f"cannot encode a frame as {compression}")
        return typestore.types["sensor_msgs/msg/CompressedImage"](header=header, format=compression,
                                                                 data=data.reshape(-1))
    height, width = image.shape[:2]
    channels = 1 if grey else 3
    return typestore.types["sensor_msgs/msg/Image"](
        header=header, height=height, width=width, encoding="mono8" if grey else "rgb8", is_bigendian=0,
        step=width * channels, data=np.ascontiguousarray(image).reshape(-1))


def _camera_info(typestore, ros1: bool, header, camera: Pinhole):
    model = "equidistant" if camera.fisheye else ("rational_polynomial" if len(camera.dist) == 8 else "plumb_bob")
    dist = np.array(camera.dist if model != "plumb_bob" else (tuple(camera.dist) + (0.0,) * 5)[:5], np.float64)
    K = camera.K.reshape(-1)
    P = np.hstack([camera.K, np.zeros((3, 1))]).reshape(-1)
    names = ("D", "K", "R", "P") if ros1 else ("d", "k", "r", "p")
    RegionOfInterest = typestore.types["sensor_msgs/msg/RegionOfInterest"]
    matrices = dict(zip(names, (dist, K, np.eye(3).reshape(-1), P), strict=True))
    return typestore.types["sensor_msgs/msg/CameraInfo"](
        header=header, height=camera.height, width=camera.width, distortion_model=model, binning_x=0, binning_y=0,
        roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False), **matrices)


def _pose_message(typestore, header, pose: np.ndarray):
    types = typestore.types
    qx, qy, qz, qw = matrix_to_quat_xyzw(pose[:3, :3])
    x, y, z = pose[:3, 3]
    return types["geometry_msgs/msg/PoseStamped"](
        header=header, pose=types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=x, y=y, z=z),
            orientation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)))


def write_recording(path: str | Path, frames: Iterable[RecordedFrame], camera: Pinhole, storage: str = "ros1",
                    compression: str | None = None, quality: int = 95, namespace: str = "/camera",
                    pose_topic: str = "/ground_truth/pose", receive_delay: float = 0.0) -> Path:
    """Record `frames` seen by `camera` at `path` (a new `.bag` file for ros1, a new folder otherwise)."""
    from rosbags.typesys import Stores, get_typestore

    if storage not in FORMATS:
        raise SlamPriorError(f"storage {storage!r}: use one of {', '.join(FORMATS)}")
    if compression not in (None, "jpeg", "png"):
        raise SlamPriorError(f"compression {compression!r}: use jpeg, png or none")
    path = Path(path)
    ros1 = storage == "ros1"
    typestore = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    serialize = typestore.serialize_ros1 if ros1 else typestore.serialize_cdr
    image_type = "sensor_msgs/msg/CompressedImage" if compression else "sensor_msgs/msg/Image"
    image_topic = f"{namespace}/image_raw" + ("/compressed" if compression else "")
    with _writer(path, storage) as writer:
        images = writer.add_connection(image_topic, image_type, typestore=typestore)
        infos = writer.add_connection(f"{namespace}/camera_info", "sensor_msgs/msg/CameraInfo", typestore=typestore)
        poses = None
        for seq, frame in enumerate(frames):
            header = _header(typestore, ros1, frame.timestamp, namespace.strip("/") or "camera", seq)
            t_ns = _nanoseconds(frame.timestamp + receive_delay)
            message = _image_message(typestore, header, frame.image, compression, quality)
            writer.write(images, t_ns, serialize(message, image_type))
            info = _camera_info(typestore, ros1, header, camera)
            writer.write(infos, t_ns, serialize(info, "sensor_msgs/msg/CameraInfo"))
            if frame.pose is not None:
                if poses is None:
                    poses = writer.add_connection(pose_topic, "geometry_msgs/msg/PoseStamped", typestore=typestore)
                pose = _pose_message(typestore, _header(typestore, ros1, frame.timestamp, "world", seq), frame.pose)
                writer.write(poses, t_ns, serialize(pose, "geometry_msgs/msg/PoseStamped"))
    return path


def _writer(path: Path, storage: str):
    if storage == "ros1":
        from rosbags.rosbag1 import Writer

        return Writer(path)
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    return Writer(path, version=9, storage_plugin=plugin)
