"""A camera topic of a ROS recording: a ROS 1 `.bag`, a ROS 2 bag folder (`metadata.yaml` with SQLite `.db3` or
MCAP storage) or a bare `.mcap` / `.db3` file, read with `rosbags` (no ROS install needed).

Frames are `sensor_msgs/Image` or `sensor_msgs/CompressedImage` messages of one topic (`topic`; optional where
the recording has one image topic), ordered and stamped by their header stamps (not the bag's receive times).
Opening reads the topic once to index it (receive time and header stamp of every message, nothing else kept);
frames are then read on demand, in order without seeking. Intrinsics and distortion come from the
`sensor_msgs/CameraInfo` of the image's namespace (`/cam/image_raw` -> `/cam/camera_info`) unless fx… are
given. Ground truth: a pose topic (`gt_topic`: PoseStamped, PoseWithCovarianceStamped, TransformStamped or
Odometry, taken as the camera's pose T_wc, paired with the frames by nearest stamp within `max_dt` seconds) or
a KITTI / TUM file (`ground_truth`).
"""

from __future__ import annotations

import logging
import threading
from collections import defaultdict
from pathlib import Path

import numpy as np

from slam_prior.camera import Pinhole
from slam_prior.datasets.base import FrameSequence
from slam_prior.datasets.ground_truth import frame_poses
from slam_prior.datasets.intrinsics import intrinsics_from_options
from slam_prior.datasets.ros_messages import (
    CAMERA_INFO_TYPE,
    IMAGE_TYPES,
    POSE_TYPES,
    camera_from_info,
    compressed_encoding,
    decode_compressed,
    pose_matrix,
    raw_pixels,
    sixteen_bit_shift,
    stamp_seconds,
    to_rgb,
)
from slam_prior.datasets.tum_rgbd import associate
from slam_prior.errors import SlamPriorError
from slam_prior.types import Frame

logger = logging.getLogger(__name__)

BAG_SUFFIXES = (".bag", ".mcap", ".db3")
SKIP_AHEAD = 16  # messages the running stream reads past rather than seek (a --stride)


def is_recording(path: Path) -> bool:
    """A ROS 1 bag, a bare MCAP / SQLite bag file, or a ROS 2 bag folder."""
    if path.is_file():
        return path.suffix.lower() in BAG_SUFFIXES
    return (path / "metadata.yaml").is_file()


def open_recording(path: Path):
    """An opened `rosbags` AnyReader; SlamPriorError naming the file when it cannot be read."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    try:  # ROS 2 bags may lack message definitions: those of a current distribution are the default
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # rosbags raises its own errors, struct and OS errors for damaged files
        raise SlamPriorError(f"{path}: cannot read this recording ({type(exc).__name__}: {exc}); is it a complete "
                             "ROS 1 .bag, ROS 2 bag folder or .mcap file?") from None
    return reader


def topics_by_type(reader) -> dict[str, tuple[str, int]]:
    """topic -> (message type, message count) of an opened reader."""
    topics: dict[str, list] = defaultdict(lambda: ["", 0])
    for connection in reader.connections:
        entry = topics[connection.topic]
        entry[0] = connection.msgtype
        entry[1] += connection.msgcount
    return {topic: (msgtype, count) for topic, (msgtype, count) in sorted(topics.items())}


def camera_info_topic(image_topic: str, topics: dict[str, tuple[str, int]]) -> str | None:
    """The CameraInfo topic of an image topic: `<namespace>/camera_info`, or the recording's only one."""
    infos = [t for t, (msgtype, _) in topics.items() if msgtype == CAMERA_INFO_TYPE]
    namespace = image_topic.removesuffix("/compressed").rsplit("/", 1)[0]
    if f"{namespace}/camera_info" in infos:
        return f"{namespace}/camera_info"
    return infos[0] if len(infos) == 1 else None


def is_rectified(topic: str) -> bool:
    """Whether an image topic carries rectified images (image_proc's image_rect, image_rect_color)."""
    return topic.removesuffix("/compressed").rsplit("/", 1)[-1].startswith("image_rect")


def choose_image_topic(path: Path, topics: dict[str, tuple[str, int]], topic: str | None) -> str:
    """`topic` checked to be an image topic of the recording, or its only image topic."""
    images = [t for t, (msgtype, _) in topics.items() if msgtype in IMAGE_TYPES]
    if topic is None:
        if len(images) == 1:
            return images[0]
        if not images:
            raise SlamPriorError(f"{path}: no image topic (sensor_msgs/Image or CompressedImage) in this recording")
        raise SlamPriorError(f"{path}: {len(images)} image topics ({', '.join(images)}); pick one with --topic")
    if topic not in topics:
        raise SlamPriorError(f"{path}: no topic {topic!r}; image topics: {', '.join(images) or 'none'}")
    if topics[topic][0] not in IMAGE_TYPES:
        raise SlamPriorError(f"{path}: topic {topic} is of type {topics[topic][0]}, not an image; image topics: "
                             f"{', '.join(images) or 'none'}")
    return topic


def first_message(reader, topic: str):
    """The first deserialised message of a topic, or None."""
    connections = [c for c in reader.connections if c.topic == topic]
    try:
        for connection, _, raw in reader.messages(connections=connections):
            return reader.deserialize(raw, connection.msgtype)
    except Exception as exc:  # a damaged message or chunk
        raise SlamPriorError(f"cannot read the first message of {topic} ({type(exc).__name__}: {exc})") from None
    return None


def read_pose_topic(path: Path, reader, topic: str) -> tuple[np.ndarray, np.ndarray]:
    """(header stamps in s, T_wc 4×4 poses) of every message of a pose topic."""
    topics = topics_by_type(reader)
    if topic not in topics or topics[topic][0] not in POSE_TYPES:
        found = [t for t, (msgtype, _) in topics.items() if msgtype in POSE_TYPES]
        what = f"is of type {topics[topic][0]}" if topic in topics else "is not in the recording"
        raise SlamPriorError(f"{path}: ground-truth topic {topic} {what}; pose topics (PoseStamped, "
                             f"TransformStamped, Odometry): {', '.join(found) or 'none'}")
    stamps, poses = [], []
    connections = [c for c in reader.connections if c.topic == topic]
    try:
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            stamps.append(stamp_seconds(msg))
            poses.append(pose_matrix(msg, connection.msgtype))
    except SlamPriorError as exc:
        raise SlamPriorError(f"{path}: {topic}: {exc}") from None
    except Exception as exc:
        raise SlamPriorError(f"{path}: cannot read {topic} ({type(exc).__name__}: {exc})") from None
    order = np.argsort(stamps, kind="stable")
    return np.asarray(stamps)[order], np.asarray(poses).reshape(-1, 4, 4)[order]


class RosBag(FrameSequence):
    """One image topic of a ROS 1 / ROS 2 recording."""

    def __init__(self, path: str | Path, topic: str | None = None, gt_topic: str | None = None, fx=None, fy=None,
                 cx=None, cy=None, dist=None, ground_truth: str | Path | None = None, max_dt: float = 0.02):
        path = Path(path)
        if not path.exists():
            raise SlamPriorError(f"{path}: recording not found; check the path")
        self.path = path
        self._reader = open_recording(path)
        self._lock = threading.Lock()
        topics = topics_by_type(self._reader)
        self.topic = choose_image_topic(path, topics, topic)
        self.name = f"rosbag {path.name} {self.topic}"
        self._connections = [c for c in self._reader.connections if c.topic == self.topic]
        self._index()
        self._stream, self._next_position = None, -1
        pixels, encoding = self._pixels(0)
        self._shift = sixteen_bit_shift(pixels)
        height, width = pixels.shape[:2]
        options = {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "dist": dist}
        self.intrinsics = intrinsics_from_options(options, width, height) or self._camera_info(topics, width, height)
        self.gt_poses: list[np.ndarray | None] = [None] * len(self)
        if gt_topic is not None and ground_truth is not None:
            raise SlamPriorError("give the ground truth either as --gt-topic or as a file (--gt), not both")
        if gt_topic is not None:
            gt_stamps, gt_poses = read_pose_topic(path, self._reader, gt_topic)
            if len(gt_stamps) == 0:
                raise SlamPriorError(f"{path}: ground-truth topic {gt_topic} has no messages")
            nearest = associate(self.timestamps, gt_stamps, max_dt)
            if not (nearest >= 0).any():
                raise SlamPriorError(f"{path}: no pose of {gt_topic} within {max_dt} s of any frame of {self.topic}")
            self.gt_poses = [gt_poses[j].copy() if j >= 0 else None for j in nearest]
        elif ground_truth is not None:
            self.gt_poses = frame_poses(ground_truth, self.timestamps, max_dt)
        self._stream, self._next_position = None, -1  # the readers above moved the file position

    def _index(self) -> None:
        """Receive times (ns) and header stamps (s) of the topic's messages; frames sorted by stamp."""
        receive, stamps = [], []
        try:
            for connection, t_ns, raw in self._reader.messages(connections=self._connections):
                receive.append(t_ns)
                stamps.append(stamp_seconds(self._reader.deserialize(raw, connection.msgtype)))
        except Exception as exc:  # a truncated chunk or a damaged message
            raise SlamPriorError(f"{self.path}: cannot read topic {self.topic} to the end ({type(exc).__name__}: "
                                 f"{exc}); the recording is damaged or truncated") from None
        if not receive:
            raise SlamPriorError(f"{self.path}: topic {self.topic} has no messages")
        self._receive = np.asarray(receive, dtype=np.int64)
        stamps = np.asarray(stamps, dtype=np.float64)
        if not stamps.any():
            logger.warning("%s: the header stamps of %s are all zero; frames are timed by the bag's receive times",
                           self.path, self.topic)
            stamps = self._receive * 1e-9
        self._order = np.argsort(stamps, kind="stable")  # frame -> position in the recording
        self.timestamps = stamps[self._order]
        # messages received in the same nanosecond: which of them a position is
        first = np.searchsorted(self._receive, self._receive, side="left")
        self._tie = np.arange(len(receive)) - first

    def _camera_info(self, topics, width: int, height: int) -> Pinhole:
        info_topic = camera_info_topic(self.topic, topics)
        msg = first_message(self._reader, info_topic) if info_topic else None
        if msg is None:
            raise SlamPriorError(f"{self.path}: no camera_info for {self.topic}; pass --fx (and --fy --cx --cy, "
                                 "--dist) in pixels")
        try:
            camera = camera_from_info(msg, rectified=is_rectified(self.topic))
        except SlamPriorError as exc:
            raise SlamPriorError(f"{self.path}: {info_topic}: {exc}") from None
        if camera.size != (width, height):
            raise SlamPriorError(f"{self.path}: {info_topic} is for {camera.width}×{camera.height} images but "
                                 f"{self.topic} has {width}×{height}; pass --fx --fy --cx --cy for these images")
        return camera

    def __len__(self) -> int:
        return len(self._order)

    def _message(self, position: int):
        """The deserialised message at a position of the recording: from the running stream when it is read
        in order or a few messages ahead (a stride), else from a seek to its receive time."""
        with self._lock:
            try:
                ahead = position - self._next_position
                if self._stream is not None and 0 < ahead <= SKIP_AHEAD:
                    for _ in range(ahead):
                        next(self._stream)
                elif self._stream is None or ahead != 0:
                    self._stream, self._next_position = None, -1
                    start = int(self._receive[position])
                    stream = self._reader.messages(connections=self._connections, start=start)
                    for _ in range(self._tie[position]):
                        next(stream)
                    self._stream = stream
                connection, _, raw = next(self._stream)
                message = self._reader.deserialize(raw, connection.msgtype)
            except Exception as exc:  # StopIteration included: the recording ended early
                self._stream, self._next_position = None, -1
                raise SlamPriorError(f"{self.path}: cannot read message {position} of {self.topic} "
                                     f"({type(exc).__name__}: {exc})") from None
            self._next_position = position + 1
            return message, connection.msgtype

    def _pixels(self, index: int) -> tuple[np.ndarray, str]:
        msg, msgtype = self._message(int(self._order[index]))
        where = f"{self.path}: {self.topic} frame {index}"
        try:
            if msgtype.endswith("CompressedImage"):
                pixels = decode_compressed(msg)
                return pixels, compressed_encoding(pixels, msg.format)
            return raw_pixels(msg), msg.encoding
        except SlamPriorError as exc:
            raise SlamPriorError(f"{where}: {exc}") from None

    def _load(self, index: int) -> Frame:
        pixels, encoding = self._pixels(index)
        rgb = to_rgb(pixels, encoding, self._shift)
        h, w = rgb.shape[:2]
        if (w, h) != self.intrinsics.size:
            raise SlamPriorError(f"{self.path}: {self.topic} frame {index} is {w}×{h}, the first is "
                                 f"{self.intrinsics.width}×{self.intrinsics.height}")
        return Frame(index=index, timestamp=float(self.timestamps[index]), rgb=rgb, intrinsics=self.intrinsics,
                     gt_pose=self.gt_poses[index], source=f"{self.path}:{self.topic}#{index}")
