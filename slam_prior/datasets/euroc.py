"""EuRoC MAV / ASL dataset folders: `mav0/cam0/data.csv` (`timestamp [ns],filename`), `mav0/cam0/data/*.png` and
`mav0/cam0/sensor.yaml` (intrinsics [fu, fv, cu, cv], resolution, distortion_model radial-tangential or
equidistant, distortion_coefficients, T_BS: the camera's pose in the body frame).

Ground truth (optional): `state_groundtruth_estimate0/data.csv`, else `vicon0` or `mocap0` (timestamp, position,
quaternion w x y z of the sensor S in the world R), turned into camera poses T_RC = T_RS · T_BS(S)⁻¹ · T_BS(cam)
with the sensors' `sensor.yaml`; paired with the frames by nearest timestamp within `max_dt` seconds.
(`leica0` has positions only, no orientation, so it cannot give camera poses and is not read.)
`camera` picks cam0 (default) or cam1. `path` is the sequence folder (holding `mav0/`) or `mav0/` itself.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from slam_prior.camera import Pinhole
from slam_prior.datasets.base import FrameSequence
from slam_prior.datasets.intrinsics import intrinsics_from_options
from slam_prior.datasets.tum_rgbd import associate
from slam_prior.errors import SlamPriorError
from slam_prior.geometry.rotation import quat_xyzw_to_matrix
from slam_prior.types import Frame

GROUND_TRUTH_SENSORS = ("state_groundtruth_estimate0", "vicon0", "mocap0")  # looked for in this order (mocap0:
# TUM VI, the same columns)
DISTORTION_MODELS = ("radial-tangential", "equidistant")


def mav_folder(path: Path) -> Path | None:
    """The `mav0` folder of an EuRoC sequence at `path` (the sequence folder or `mav0` itself), or None."""
    for folder in (path / "mav0", path):
        if (folder / "cam0" / "data.csv").is_file():
            return folder
    return None


def read_csv(path: Path, columns: int) -> np.ndarray:
    """Rows of an ASL csv file ('#' header, comma-separated numbers) with at least `columns` fields, as float64
    (the first, a timestamp in ns since 1970, rounds to 256 ns: far below the pairing tolerance)."""
    if not path.is_file():
        raise SlamPriorError(f"{path}: file not found")
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = [f.strip() for f in line.split(",")]
        try:
            rows.append([float(f) for f in fields[:columns]])
        except ValueError:
            raise SlamPriorError(f"{path}:{number}: expected {columns} comma-separated numbers") from None
        if len(fields) < columns:
            raise SlamPriorError(f"{path}:{number}: {len(fields)} fields, expected at least {columns}")
    if not rows:
        raise SlamPriorError(f"{path}: no rows")
    return np.array(rows)


def read_sensor_yaml(path: Path) -> dict:
    if not path.is_file():
        raise SlamPriorError(f"{path}: sensor.yaml not found (an ASL sensor folder has one)")
    text = "\n".join(line for line in path.read_text().splitlines() if not line.startswith("%YAML"))
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise SlamPriorError(f"{path}: cannot parse ({exc})") from None
    if not isinstance(data, dict):
        raise SlamPriorError(f"{path}: expected a mapping of sensor settings")
    return data


def body_from_sensor(data: dict, path: Path) -> np.ndarray:
    """T_BS (4×4) of a sensor.yaml (identity where it has none)."""
    if "T_BS" not in data:
        return np.eye(4)
    try:
        return np.asarray(data["T_BS"]["data"], dtype=np.float64).reshape(4, 4)
    except (KeyError, TypeError, ValueError):
        raise SlamPriorError(f"{path}: T_BS must have 16 numbers in 'data' (a 4×4 row-major matrix)") from None


def camera_from_sensor(data: dict, path: Path) -> Pinhole:
    """Intrinsics and distortion of an ASL camera sensor.yaml."""
    try:
        fu, fv, cu, cv = (float(v) for v in data["intrinsics"])
        width, height = (int(v) for v in data["resolution"])
    except (KeyError, TypeError, ValueError):
        raise SlamPriorError(f"{path}: needs intrinsics [fu, fv, cu, cv] and resolution [width, height]") from None
    model = data.get("distortion_model", "radial-tangential")
    if model not in DISTORTION_MODELS:
        raise SlamPriorError(f"{path}: distortion_model {model!r} is not supported; use "
                             f"{' or '.join(DISTORTION_MODELS)}")
    dist = tuple(float(d) for d in data.get("distortion_coefficients") or ())
    try:
        return Pinhole(fu, fv, cu, cv, width, height, dist=dist, fisheye=model == "equidistant")
    except SlamPriorError as exc:
        raise SlamPriorError(f"{path}: {exc}") from None


class Euroc(FrameSequence):
    """A camera of an EuRoC / ASL sequence."""

    def __init__(self, path: str | Path, camera: str | None = None, fx=None, fy=None, cx=None, cy=None,
                 dist=None, max_dt: float = 0.02):
        path = Path(path)
        mav = mav_folder(path)
        if mav is None:
            raise SlamPriorError(f"{path}: not an EuRoC / ASL folder (no mav0/cam0/data.csv)")
        camera = camera or "cam0"
        folder = mav / camera
        if not (folder / "data.csv").is_file():
            cameras = sorted(p.name for p in mav.glob("cam*") if (p / "data.csv").is_file())
            raise SlamPriorError(f"{mav}: no camera {camera!r}; cameras: {', '.join(cameras)}")
        self.root = path
        self.name = f"euroc {path.name} {camera}"
        rows = _read_image_list(folder / "data.csv")
        self.timestamps = np.array([t for t, _ in rows]) * 1e-9
        self.images = [folder / "data" / name for _, name in rows]
        sensor = read_sensor_yaml(folder / "sensor.yaml")
        from_file = camera_from_sensor(sensor, folder / "sensor.yaml")
        options = {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "dist": dist}
        self.intrinsics = intrinsics_from_options(options, from_file.width, from_file.height) or from_file
        self.gt_poses = _ground_truth(mav, body_from_sensor(sensor, folder / "sensor.yaml"), self.timestamps, max_dt)

    def __len__(self) -> int:
        return len(self.images)

    def _load(self, index: int) -> Frame:
        return Frame(index=index, timestamp=float(self.timestamps[index]),
                     rgb=self._read_checked_rgb(self.images[index]), intrinsics=self.intrinsics,
                     gt_pose=self.gt_poses[index], source=str(self.images[index]))


def _read_image_list(path: Path) -> list[tuple[int, str]]:
    """(timestamp ns, file name) rows of a camera's data.csv, in time order."""
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = [f.strip() for f in line.split(",")]
        if len(fields) < 2 or not fields[0].isdigit():
            raise SlamPriorError(f"{path}:{number}: expected 'timestamp [ns],filename'")
        rows.append((int(fields[0]), fields[1]))
    if not rows:
        raise SlamPriorError(f"{path}: no images listed")
    return sorted(rows)


def _ground_truth(mav: Path, body_camera: np.ndarray, timestamps: np.ndarray,
                  max_dt: float) -> list[np.ndarray | None]:
    """Camera poses T_RC per frame from the first ground-truth sensor found (None where none is near)."""
    sensor = next((mav / name for name in GROUND_TRUTH_SENSORS if (mav / name / "data.csv").is_file()), None)
    if sensor is None:
        return [None] * len(timestamps)
    data = read_csv(sensor / "data.csv", 8)
    body_sensor = body_from_sensor(read_sensor_yaml(sensor / "sensor.yaml"), sensor / "sensor.yaml") \
        if (sensor / "sensor.yaml").is_file() else np.eye(4)
    bad = np.flatnonzero(~(np.linalg.norm(data[:, 4:8], axis=1) > 0))
    if len(bad):
        raise SlamPriorError(f"{sensor / 'data.csv'}: row {bad[0] + 1} of the poses has a zero quaternion")
    world_sensor = np.tile(np.eye(4), (len(data), 1, 1))
    world_sensor[:, :3, :3] = quat_xyzw_to_matrix(data[:, [5, 6, 7, 4]])  # columns q_w q_x q_y q_z
    world_sensor[:, :3, 3] = data[:, 1:4]
    world_camera = world_sensor @ np.linalg.inv(body_sensor) @ body_camera
    nearest = associate(timestamps, data[:, 0] * 1e-9, max_dt)
    if not (nearest >= 0).any():
        raise SlamPriorError(f"{sensor / 'data.csv'}: no pose within {max_dt} s of any camera frame; are both on "
                             "the same clock?")
    return [world_camera[j].copy() if j >= 0 else None for j in nearest]
