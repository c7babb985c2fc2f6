"""Ground-truth poses for image folders and videos, from a trajectory file the user has: a KITTI pose file
(12 numbers a row, one row per frame) or a TUM file (`t x y z qx qy qz qw`, paired with the frames by nearest
timestamp within `max_dt` seconds, as the TUM tools do). Either holds *camera* poses T_wc: the OXTS poses of
a KITTI raw drive are of the IMU and become the camera's as T_w_imu · T_imu_cam (the drive's calibration).
A folder's `poses.txt` or `groundtruth.txt` is picked up by itself.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slam_prior.datasets.tum_rgbd import associate
from slam_prior.errors import SlamPriorError
from slam_prior.io.trajectory import read_kitti, read_tum

FOLDER_FILES = ("poses.txt", "groundtruth.txt")  # looked for beside the images, in this order


def _columns(path: Path) -> int:
    """Number of fields of the first data row (comments with '#' skipped)."""
    for line in path.read_text().splitlines():
        fields = line.split()
        if fields and not fields[0].startswith("#"):
            return len(fields)
    raise SlamPriorError(f"{path}: no pose rows")


def find_in_folder(folder: Path) -> Path | None:
    """The first of FOLDER_FILES in `folder`, or None."""
    return next((folder / name for name in FOLDER_FILES if (folder / name).is_file()), None)


def frame_poses(path: str | Path, timestamps: np.ndarray, max_dt: float = 0.02) -> list[np.ndarray | None]:
    """One T_wc (4×4) or None per frame with the given timestamps (seconds), from the file at `path`."""
    path = Path(path)
    if not path.is_file():
        raise SlamPriorError(f"{path}: ground-truth file not found; give a KITTI pose file or a TUM trajectory")
    n = _columns(path)
    if n == 12:
        trajectory = read_kitti(path)
        if len(trajectory) != len(timestamps):
            raise SlamPriorError(f"{path}: {len(trajectory)} KITTI poses for {len(timestamps)} frames; a KITTI pose "
                                 "file has one row per frame (a TUM file with timestamps may cover fewer)")
        return [pose.copy() for pose in trajectory.poses]
    if n == 8:
        trajectory = read_tum(path)
        index = associate(np.asarray(timestamps, np.float64), trajectory.timestamps, max_dt)
        if not (index >= 0).any():
            raise SlamPriorError(f"{path}: no pose within {max_dt} s of any frame time; are the frame times on "
                                 "the same clock (an image folder's times.txt; a video's frames are at index / fps "
                                 "from 0)?")
        return [trajectory.poses[i].copy() if i >= 0 else None for i in index]
    raise SlamPriorError(f"{path}: rows of {n} numbers; expected 12 (KITTI pose file) or 8 (TUM: t x y z qx qy qz qw)")
