"""`slam-prior info`: what a recording or sequence holds, before running on it."""

from __future__ import annotations

import argparse
from pathlib import Path

from slam_prior.commands.dataset_args import add_dataset_arguments, ground_truth_line, open_dataset_from_args
from slam_prior.datasets import resolve_kind
from slam_prior.datasets.ros_messages import IMAGE_TYPES, camera_from_info
from slam_prior.datasets.rosbag import (
    camera_info_topic,
    first_message,
    is_rectified,
    open_recording,
    topics_by_type,
)
from slam_prior.errors import SlamPriorError

HELP = ("list a ROS recording's topics (types, counts, rates, the camera of each image topic), or describe a "
        "sequence (or a recording's --topic): frames, intrinsics, ground truth")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_dataset_arguments(parser)


def _image_line(reader, topic: str, msgtype: str, topics) -> str:
    msg = first_message(reader, topic)
    if msg is None:
        return "no messages"
    what = f"{msg.format}" if msgtype.endswith("CompressedImage") else f"{msg.width}×{msg.height} {msg.encoding}"
    info_topic = camera_info_topic(topic, topics)
    info = first_message(reader, info_topic) if info_topic else None
    if info is None:
        return f"{what}; no camera_info (pass --fx --fy --cx --cy)"
    try:
        camera = camera_from_info(info, rectified=is_rectified(topic))
    except (SlamPriorError, AttributeError, ValueError) as exc:
        return f"{what}; {info_topic}: {exc}"
    lens = f", {info.distortion_model} {' '.join(f'{d:g}' for d in camera.dist)}" if camera.distorted else ""
    return (f"{what}; {info_topic}: {camera.width}×{camera.height} fx={camera.fx:.2f} fy={camera.fy:.2f} "
            f"cx={camera.cx:.2f} cy={camera.cy:.2f}{lens}")


def describe_recording(path: Path) -> list[str]:
    """One line per topic: name, type, message count, mean rate over the recording; for image topics the camera."""
    reader = open_recording(path)
    try:
        topics = topics_by_type(reader)
        seconds = reader.duration * 1e-9
        lines = [f"{path}: {len(topics)} topics, {reader.message_count} messages over {seconds:.1f} s"]
        width = max((len(t) for t in topics), default=0)
        for topic, (msgtype, count) in topics.items():
            rate = f"{(count - 1) / seconds:7.2f} Hz" if count > 1 and seconds > 0 else "      - Hz"
            line = f"  {topic:<{width}}  {msgtype:<34} {count:>7} msgs {rate}"
            if msgtype in IMAGE_TYPES:
                line += f"  {_image_line(reader, topic, msgtype, topics)}"
            lines.append(line)
        return lines
    finally:
        reader.close()


def run(args: argparse.Namespace) -> int:
    if resolve_kind(Path(args.path), args.dataset or "auto") == "rosbag" and args.topic is None:
        print("\n".join(describe_recording(Path(args.path))))
        return 0
    dataset = open_dataset_from_args(args)
    print(dataset.describe())
    print(ground_truth_line(dataset))
    return 0
