"""Dataset loaders, one per file, and the one explicit registry.

`open_dataset(path, kind="auto", stride=1, start=0, end=None, **opts)` returns a sized, indexable
sequence of `Frame`s read lazily.
"""

from __future__ import annotations

import inspect
from pathlib import Path

from slam_prior.datasets.base import IMAGE_SUFFIXES, FrameSequence, SequenceView
from slam_prior.datasets.euroc import Euroc, mav_folder
from slam_prior.datasets.image_folder import ImageFolder
from slam_prior.datasets.kitti_odometry import KittiOdometry
from slam_prior.datasets.rosbag import BAG_SUFFIXES, RosBag, is_recording
from slam_prior.datasets.tum_rgbd import TumRgbd
from slam_prior.datasets.video import VIDEO_SUFFIXES, Video
from slam_prior.errors import SlamPriorError

LOADERS: dict[str, type[FrameSequence]] = {
    "kitti_odometry": KittiOdometry,
    "tum_rgbd": TumRgbd,
    "image_folder": ImageFolder,
    "video": Video,
    "rosbag": RosBag,
    "euroc": Euroc,
}
ALIASES = {"kitti": "kitti_odometry", "tum": "tum_rgbd", "folder": "image_folder", "bag": "rosbag", "asl": "euroc"}
KINDS = sorted(LOADERS) + sorted(ALIASES)


def detect_kind(path: Path) -> str:
    """Guess the loader from what is in `path`."""
    if path.is_file():
        if path.suffix.lower() in VIDEO_SUFFIXES:
            return "video"
        if is_recording(path):
            return "rosbag"
        raise SlamPriorError(f"{path}: not a folder, a video ({', '.join(VIDEO_SUFFIXES)}) or a ROS recording "
                             f"({', '.join(BAG_SUFFIXES)}); pass --dataset")
    if not path.is_dir():
        raise SlamPriorError(f"{path}: no such file or folder")
    if is_recording(path):
        return "rosbag"
    if mav_folder(path) is not None:
        return "euroc"
    if (path / "calib.txt").is_file() or any(path.glob("image_[0-3]")) or (path / "sequences").is_dir():
        return "kitti_odometry"
    if (path / "rgb.txt").is_file():
        return "tum_rgbd"
    if any(p.suffix.lower() in IMAGE_SUFFIXES for p in path.iterdir()):
        return "image_folder"
    raise SlamPriorError(
        f"{path}: cannot tell the dataset kind (no calib.txt, rgb.txt, metadata.yaml, mav0/ or images); pass "
        f"--dataset {'|'.join(KINDS)}"
    )


def resolve_kind(path: Path, kind: str = "auto") -> str:
    """The loader name (a key of LOADERS) for `path` and a `kind` that may be "auto" or an alias."""
    if not path.exists():
        raise SlamPriorError(f"{path}: no such file or folder; check the path")
    name = detect_kind(path) if kind == "auto" else ALIASES.get(kind, kind)
    if name not in LOADERS:
        raise SlamPriorError(f"unknown dataset kind {kind!r}; choose one of auto, {', '.join(KINDS)}")
    return name


def open_dataset(path: str | Path, kind: str = "auto", stride: int = 1, start: int = 0, end: int | None = None,
                 **opts) -> FrameSequence:
    """Open the sequence at `path` with loader `kind` (or auto-detect) and keep frames start:end:stride.

    `opts` go to the loader (e.g. sequence="00" for a KITTI root, fx/fy/cx/cy for image folders and
    videos, camera="fr1" for TUM, topic= for a ROS recording); options given as None are dropped.
    """
    path = Path(path)
    name = resolve_kind(path, kind)
    loader = LOADERS[name]
    options = {k: v for k, v in opts.items() if v is not None}
    accepted = inspect.signature(loader.__init__).parameters
    if not any(p.kind is p.VAR_KEYWORD for p in accepted.values()):
        unknown = sorted(set(options) - set(accepted))
        if unknown:
            raise SlamPriorError(f"dataset kind {name} does not take option(s) {', '.join(unknown)}")
    dataset = loader(path, **options)
    if stride == 1 and start == 0 and end is None:
        return dataset
    return SequenceView(dataset, start=start, end=end, stride=stride)


__all__ = ["open_dataset", "detect_kind", "resolve_kind", "LOADERS", "ALIASES", "KINDS", "FrameSequence"]
