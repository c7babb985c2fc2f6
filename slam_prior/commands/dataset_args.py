"""Dataset options shared by the commands that read sequences."""

from __future__ import annotations

import argparse
from pathlib import Path

from slam_prior.camera import DISTORTION_LENGTHS
from slam_prior.datasets import KINDS, FrameSequence, open_dataset, resolve_kind
from slam_prior.errors import SlamPriorError

DATASET_SETTINGS = ("path", "dataset", "sequence", "start", "end", "stride", "fx", "fy", "cx", "cy", "dist", "camera",
                    "gt", "topic", "gt_topic")
DATASET_DEFAULTS = {"dataset": "auto", "start": 0, "stride": 1}  # options left unset (None) take these


def add_dataset_arguments(parser: argparse.ArgumentParser, path_optional: bool = False) -> None:
    parser.add_argument("path", nargs="?" if path_optional else None,
                        help="sequence folder (KITTI, TUM RGB-D, EuRoC / ASL, image folder), video file or ROS "
                             "recording (.bag, ROS 2 bag folder, .mcap)")
    group = parser.add_argument_group("dataset")
    group.add_argument("--dataset", choices=["auto", *KINDS], help="loader (default: auto, detect)")
    group.add_argument("--sequence", help="KITTI sequence id when PATH is a KITTI root (e.g. 00)")
    group.add_argument("--start", type=int, help="first frame to use (default 0)")
    group.add_argument("--end", type=int, default=None, help="stop before this frame")
    group.add_argument("--stride", type=int, help="use every N-th frame (default 1)")
    group.add_argument("--fx", type=float, help="focal length in pixels (image folders, videos, TUM)")
    group.add_argument("--fy", type=float, help="vertical focal length (default: fx)")
    group.add_argument("--cx", type=float, help="principal point x (default: image centre)")
    group.add_argument("--cy", type=float, help="principal point y (default: image centre)")
    group.add_argument("--dist", type=distortion, metavar="K1,K2,P1,P2[,K3[,K4,K5,K6]]",
                       help="lens distortion (OpenCV model) of image folders and videos; frames are undistorted "
                            "on load (also the key 'dist' of intrinsics.yaml)")
    group.add_argument("--camera", help="KITTI camera 2|3 (default 2), TUM camera fr1|fr2|fr3 (default: by name) or "
                                        "EuRoC camera cam0|cam1 (default cam0)")
    group.add_argument("--topic", help="image topic of a ROS recording (sensor_msgs/Image or CompressedImage; "
                                       "optional where it has one)")
    group.add_argument("--gt-topic", metavar="TOPIC",
                       help="ground-truth camera poses of a ROS recording: a PoseStamped, TransformStamped or "
                            "Odometry topic (taken as T_wc, paired by header stamp)")
    group.add_argument("--gt", metavar="POSES",
                       help="ground-truth camera poses of an image folder, video or ROS recording: a KITTI pose "
                            "file (one row per frame) or a TUM file paired by timestamp (a folder's poses.txt or "
                            "groundtruth.txt is found by itself)")


def distortion(text: str) -> tuple[float, ...]:
    """'k1,k2,p1,p2[,k3[,k4,k5,k6]]' -> floats (argparse type)."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give 4, 5 or 8 numbers separated by commas") from None
    if len(values) not in DISTORTION_LENGTHS[1:]:
        raise argparse.ArgumentTypeError(f"{text!r}: give 4, 5 or 8 numbers k1,k2,p1,p2[,k3[,k4,k5,k6]], "
                                         f"not {len(values)}")
    return values


def dataset_settings(args: argparse.Namespace) -> dict:
    """The dataset options as plain values (the `dataset:` section of a run's config.yaml), path absolute."""
    out = {name: getattr(args, name) for name in DATASET_SETTINGS}
    out.update({name: default for name, default in DATASET_DEFAULTS.items() if out[name] is None})
    out["path"] = str(Path(args.path).resolve())
    out["dist"] = None if args.dist is None else list(args.dist)
    out["gt"] = None if args.gt is None else str(Path(args.gt).resolve())
    return out


def open_dataset_from_args(args: argparse.Namespace) -> FrameSequence:
    settings = dataset_settings(args)
    kind = resolve_kind(Path(args.path), settings["dataset"])
    if settings["gt"] is not None and kind in ("kitti_odometry", "tum_rgbd", "euroc"):
        raise SlamPriorError(f"--gt is for image folders, videos and ROS recordings; the {kind} sequence {args.path} "
                             "reads its own ground truth (KITTI poses/XX.txt, TUM groundtruth.txt, EuRoC "
                             "state_groundtruth_estimate0)")
    options = {name: settings[name] for name in ("sequence", "fx", "fy", "cx", "cy", "camera", "topic", "gt_topic")}
    return open_dataset(args.path, kind=kind, stride=settings["stride"], start=settings["start"],
                        end=settings["end"], dist=args.dist, ground_truth=settings["gt"], **options)


def ground_truth_line(dataset: FrameSequence) -> str:
    """'ground truth: …' naming what the first frame carries (depth, normals, pose)."""
    first = dataset[0]
    has = [name for name in ("gt_depth", "gt_normal", "gt_pose") if getattr(first, name) is not None]
    return f"ground truth: {', '.join(has) if has else 'none'}"
