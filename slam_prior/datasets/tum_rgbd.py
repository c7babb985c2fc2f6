"""TUM RGB-D sequence: `rgb.txt`, `depth.txt`, `groundtruth.txt` (t tx ty tz qx qy qz qw, T_wc).

Depth and ground-truth poses are associated to each RGB timestamp by nearest timestamp within
`max_dt` seconds (as the benchmark's associate tool does); depth metres = value / 5000.
Intrinsics: `fx, fy, cx, cy` (and `dist`) options, or `camera="fr1"|"fr2"|"fr3"` (the published
intrinsics and distortion), or detected from 'freiburg1|2|3' in the folder name. Frames of a distorted
camera are undistorted on load (depth by nearest neighbour, as it is registered to the raw RGB image).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from slam_prior.camera import Pinhole
from slam_prior.datasets.base import FrameSequence
from slam_prior.datasets.intrinsics import intrinsics_from_options
from slam_prior.errors import SlamPriorError
from slam_prior.io.images import TUM_DEPTH_SCALE, read_depth_png, read_rgb
from slam_prior.io.trajectory import read_tum
from slam_prior.types import Frame

# Published intrinsics of the TUM RGB-D cameras (640×480), pixels, and their lens distortion (OpenCV
# k1 k2 p1 p2 k3; the fr3 images were undistorted before publication). The images of fr1 and fr2 are raw,
# so their frames are undistorted on load.
TUM_CAMERAS = {
    "fr1": (517.3, 516.5, 318.6, 255.3),
    "fr2": (520.9, 521.0, 325.1, 249.7),
    "fr3": (535.4, 539.2, 320.1, 247.6),
}
TUM_DISTORTION = {
    "fr1": (0.2624, -0.9531, -0.0054, 0.0026, 1.1633),
    "fr2": (0.2312, -0.7849, -0.0033, -0.0001, 0.9172),
    "fr3": (),
}

# Row readout time (s, first row to last) of the rolling-shutter RGB cameras: fr1 calibrated on its rpy
# head (eval/results/rolling_shutter.md: RGB-D ATE 5.4 → 1.5 cm, monocular 1.9 → 0.6 cm at 0.025 s; 0.02
# and 0.03 s nearly as good, 0.04 s worse); the others are not measured here and default to a global
# shutter (`--rolling-shutter` sets any camera's).
TUM_ROLLING_SHUTTER = {"fr1": 0.025}


def read_file_list(path: Path) -> tuple[np.ndarray, list[str]]:
    """A TUM list file (`timestamp filename` rows, '#' comments) -> (timestamps, relative paths)."""
    if not path.is_file():
        raise SlamPriorError(f"{path}: file not found; a TUM RGB-D sequence has rgb.txt and depth.txt")
    stamps, names = [], []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        try:
            stamps.append(float(fields[0]))
        except ValueError:
            raise SlamPriorError(f"{path}:{number}: timestamp {fields[0]!r} is not a number") from None
        if len(fields) < 2:
            raise SlamPriorError(f"{path}:{number}: expected 'timestamp filename'")
        names.append(fields[1])
    if not names:
        raise SlamPriorError(f"{path}: no entries")
    return np.array(stamps), names


def associate(query: np.ndarray, reference: np.ndarray, max_dt: float) -> np.ndarray:
    """Index into sorted `reference` of the nearest timestamp for each query, or -1 beyond `max_dt`."""
    order = np.argsort(reference)
    ref = reference[order]
    pos = np.clip(np.searchsorted(ref, query), 1, max(len(ref) - 1, 1))
    left, right = ref[pos - 1], ref[np.minimum(pos, len(ref) - 1)]
    nearest = np.where(np.abs(query - left) <= np.abs(right - query), pos - 1, np.minimum(pos, len(ref) - 1))
    result = order[nearest]
    result[np.abs(reference[result] - query) > max_dt] = -1
    return result


class TumRgbd(FrameSequence):
    """A TUM RGB-D sequence folder."""

    def __init__(self, path: str | Path, camera: str | None = None, fx=None, fy=None, cx=None, cy=None,
                 dist=None, max_dt: float = 0.02):
        path = Path(path)
        if not path.is_dir():
            raise SlamPriorError(f"{path}: TUM RGB-D sequence folder not found; check the path")
        self.root = path
        self.name = f"tum_rgbd {path.name}"
        self.timestamps, names = read_file_list(path / "rgb.txt")
        self.images = [path / n for n in names]
        self.depths: list[Path | None] = [None] * len(self.images)
        if (path / "depth.txt").is_file():
            depth_stamps, depth_names = read_file_list(path / "depth.txt")
            for i, j in enumerate(associate(self.timestamps, depth_stamps, max_dt)):
                self.depths[i] = path / depth_names[j] if j >= 0 else None
        self.gt_trajectory = None
        self.gt_index = np.full(len(self.images), -1)
        if (path / "groundtruth.txt").is_file():
            self.gt_trajectory = read_tum(path / "groundtruth.txt")
            self.gt_index = associate(self.timestamps, self.gt_trajectory.timestamps, max_dt)
        first = read_rgb(self.images[0])
        height, width = first.shape[:2]
        options = {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "dist": dist}
        self.intrinsics = intrinsics_from_options(options, width, height) or self._camera(camera, width, height)

    def _camera(self, camera: str | None, width: int, height: int) -> Pinhole:
        if camera is None:
            match = re.search(r"freiburg([123])", self.root.name)
            camera = f"fr{match.group(1)}" if match else None
        if camera not in TUM_CAMERAS:
            raise SlamPriorError(
                f"{self.root}: unknown TUM camera {camera!r}; pass camera fr1|fr2|fr3 or --fx --fy --cx --cy"
            )
        self.rolling_shutter_readout = TUM_ROLLING_SHUTTER.get(camera, 0.0)
        return Pinhole(*TUM_CAMERAS[camera], width=width, height=height, dist=TUM_DISTORTION[camera])

    def __len__(self) -> int:
        return len(self.images)

    def _load(self, index: int) -> Frame:
        depth_path = self.depths[index]
        gt = self.gt_index[index]
        return Frame(
            index=index,
            timestamp=float(self.timestamps[index]),
            rgb=self._read_checked_rgb(self.images[index]),
            intrinsics=self.intrinsics,
            gt_depth=read_depth_png(depth_path, TUM_DEPTH_SCALE) if depth_path is not None else None,
            gt_pose=self.gt_trajectory.poses[gt].copy() if gt >= 0 else None,
            source=str(self.images[index]),
        )
