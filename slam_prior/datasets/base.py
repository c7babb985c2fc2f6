"""Base class of the dataset loaders: a sized, indexable, lazily read sequence of Frames."""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from pathlib import Path

from slam_prior.camera import Pinhole
from slam_prior.datasets.undistort import Undistortion
from slam_prior.errors import SlamPriorError
from slam_prior.io.images import read_rgb
from slam_prior.types import Frame

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".webp")


def natural_key(path: Path) -> list:
    """Sort key that orders 'img2' before 'img10'."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", path.name)]


def list_images(folder: Path) -> list[Path]:
    """Image files directly in `folder`, naturally sorted; SlamPriorError if there are none."""
    if not folder.is_dir():
        raise SlamPriorError(f"{folder}: image folder not found; check the path")
    images = sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES), key=natural_key)
    if not images:
        raise SlamPriorError(
            f"{folder}: no images found (looked for {', '.join(IMAGE_SUFFIXES)}); point to the folder that holds them"
        )
    return images


class FrameSequence(Sequence):
    """A sequence of frames read on demand. Subclasses set `name` and implement `__len__` and `_load`."""

    name: str = "frames"
    intrinsics: Pinhole
    rolling_shutter_readout: float = 0.0  # s from the first image row to the last; 0 for a global shutter

    def __getitem__(self, index: int) -> Frame:  # type: ignore[override]
        if isinstance(index, slice):
            raise TypeError("use open_dataset(..., start=, end=, stride=) for sub-sequences")
        n = len(self)
        if index < 0:
            index += n
        if not 0 <= index < n:
            raise IndexError(f"frame {index} out of range for a sequence of {n} frames")
        return self._pinhole(self._load(index))

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self[i]

    def _pinhole(self, frame: Frame) -> Frame:
        """The frame undistorted when its camera has lens distortion (see datasets/undistort.py)."""
        if not frame.intrinsics.distorted:
            return frame
        undistortion = getattr(self, "_undistortion", None)
        if undistortion is None or undistortion.raw != frame.intrinsics:
            undistortion = self._undistortion = Undistortion(frame.intrinsics)
        return undistortion.frame(frame)

    def _load(self, index: int) -> Frame:
        raise NotImplementedError

    def _read_checked_rgb(self, path: Path):
        """Read an image and check it has the size of the sequence's intrinsics."""
        rgb = read_rgb(path)
        h, w = rgb.shape[:2]
        if (w, h) != self.intrinsics.size:
            raise SlamPriorError(
                f"{path}: image is {w}×{h} but the sequence's images are "
                f"{self.intrinsics.width}×{self.intrinsics.height}; all images of one sequence must have one size"
            )
        return rgb

    def describe(self) -> str:
        k = self.intrinsics
        lens = f", distortion {' '.join(f'{d:g}' for d in k.dist)} (frames are undistorted)" if k.distorted else ""
        return (
            f"{self.name}: {len(self)} frames of {k.width}×{k.height}, "
            f"fx={k.fx:.2f} fy={k.fy:.2f} cx={k.cx:.2f} cy={k.cy:.2f}{lens}"
        )


class SequenceView(FrameSequence):
    """Frames start, start+stride, … (< end) of another sequence; frames keep their original index."""

    def __init__(self, base: FrameSequence, start: int = 0, end: int | None = None, stride: int = 1):
        if stride < 1:
            raise SlamPriorError(f"stride must be at least 1, got {stride}")
        if start < 0:
            raise SlamPriorError(f"start must be non-negative, got {start}")
        n = len(base)
        stop = n if end is None else min(end, n)
        self.indices = range(start, stop, stride)
        if len(self.indices) == 0:
            raise SlamPriorError(
                f"{base.name}: no frames in start={start}, end={end}, stride={stride} (the sequence has {n})"
            )
        self.base = base
        self.name = base.name
        self.intrinsics = base.intrinsics

    def __len__(self) -> int:
        return len(self.indices)

    def _load(self, index: int) -> Frame:
        return self.base[self.indices[index]]

    @property
    def rolling_shutter_readout(self) -> float:
        return self.base.rolling_shutter_readout

    def __getattr__(self, attr):  # loader-specific attributes (ground truth, paths) of the base
        if attr == "base":
            raise AttributeError(attr)
        return getattr(self.base, attr)
