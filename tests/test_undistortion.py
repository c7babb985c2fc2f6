"""Lens undistortion on load: a distorted grid comes back straight; loaders undistort once and hand on a
pinhole camera; distortion options are checked."""

import argparse

import cv2
import numpy as np
import pytest
import yaml

from slam_prior.camera import Pinhole
from slam_prior.commands.dataset_args import distortion
from slam_prior.datasets import open_dataset
from slam_prior.datasets.tum_rgbd import TUM_DISTORTION
from slam_prior.datasets.undistort import Undistortion
from slam_prior.errors import SlamPriorError

CAMERA = Pinhole(500.0, 500.0, 319.5, 239.5, 640, 480, dist=TUM_DISTORTION["fr1"])
RATIONAL = Pinhole(500.0, 500.0, 319.5, 239.5, 640, 480, dist=(0.5, -0.2, 0.001, -0.002, 0.05, 0.3, -0.1, 0.02))
FISHEYE = Pinhole(400.0, 400.0, 319.5, 239.5, 640, 480, dist=(-0.01, 0.02, -0.01, 0.002), fisheye=True)
LINES = (120, 220, 320, 420, 520)  # columns of the vertical lines of the ideal grid
ROWS = (80, 240, 400)  # rows of its horizontal lines


def _ideal_grid() -> np.ndarray:
    img = np.full((480, 640, 3), 255, np.uint8)
    for u in LINES:
        img[:, u - 1 : u + 2] = 0
    for v in ROWS:
        img[v - 1 : v + 2, :] = 0
    return img


def _distorted(ideal: np.ndarray, camera: Pinhole = CAMERA) -> np.ndarray:
    """What the lens shows: each raw pixel samples the ideal image where cv2.undistortPoints (the iterative
    inverse, another path than the remap tables) puts it."""
    u, v = np.meshgrid(np.arange(640, dtype=np.float32), np.arange(480, dtype=np.float32))
    raw = np.stack([u, v], -1).reshape(-1, 1, 2)
    undistort_points = cv2.fisheye.undistortPoints if camera.fisheye else cv2.undistortPoints
    ideal_xy = undistort_points(raw, camera.K, np.array(camera.dist), P=camera.K).reshape(480, 640, 2)
    return cv2.remap(ideal, ideal_xy[..., 0], ideal_xy[..., 1], cv2.INTER_LINEAR, borderValue=(255, 255, 255))


def _line_columns(img: np.ndarray, near: int, rows: range) -> np.ndarray:
    grey = img[..., 0].astype(np.float64)
    window = grey[list(rows), near - 25 : near + 26]
    return near - 25 + np.argmin(window, axis=1)


@pytest.mark.parametrize("camera", [CAMERA, RATIONAL, FISHEYE], ids=["plumb-bob", "rational-polynomial", "fisheye"])
def test_a_distorted_grid_comes_back_straight(camera):
    raw = _distorted(_ideal_grid(), camera)
    rows = [r for r in range(40, 440, 10) if min(abs(r - v) for v in ROWS) > 8]  # away from horizontal lines
    assert np.abs(_line_columns(raw, 520, rows) - 520).max() > 3  # the lens moves the outer line
    straight = Undistortion(camera).image(raw)
    for u in LINES:
        assert np.abs(_line_columns(straight, u, rows) - u).max() <= 1


def test_an_image_folder_with_distortion_is_undistorted_on_load(tmp_path):
    raw = _distorted(_ideal_grid())
    for i in range(2):
        cv2.imwrite(str(tmp_path / f"{i:06d}.png"), raw)
    k = CAMERA
    (tmp_path / "intrinsics.yaml").write_text(yaml.safe_dump(
        {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "dist": list(k.dist)}))
    frames = open_dataset(tmp_path)
    assert frames.intrinsics.dist == pytest.approx(k.dist) and "undistorted" in frames.describe()
    frame = frames[1]
    assert frame.intrinsics == k.undistorted() and not frame.intrinsics.distorted
    assert np.array_equal(frame.rgb, Undistortion(k).image(raw))
    view = open_dataset(tmp_path, start=1)  # a view undistorts once, not twice
    assert np.array_equal(view[0].rgb, frame.rgb)


def test_tum_cameras_carry_their_published_distortion(tmp_path):
    (tmp_path / "rgb").mkdir()
    cv2.imwrite(str(tmp_path / "rgb" / "1.0.png"), np.full((480, 640, 3), 128, np.uint8))
    (tmp_path / "rgb.txt").write_text("# timestamp filename\n1.0 rgb/1.0.png\n")
    frames = open_dataset(tmp_path, kind="tum", camera="fr1")
    assert frames.intrinsics.dist == TUM_DISTORTION["fr1"]
    assert frames[0].intrinsics.dist == ()
    assert open_dataset(tmp_path, kind="tum", camera="fr3")[0].intrinsics == frames.intrinsics.__class__(
        535.4, 539.2, 320.1, 247.6, 640, 480)


def test_distortion_values_are_checked():
    assert distortion("0.1,-0.2,0,0") == (0.1, -0.2, 0.0, 0.0)
    for bad in ("0.1,0.2", "a,b,c,d"):
        with pytest.raises(argparse.ArgumentTypeError):
            distortion(bad)
    with pytest.raises(SlamPriorError, match="4, 5 or 8"):
        Pinhole(1, 1, 0, 0, 4, 4, dist=(0.1, 0.2, 0.3))
    assert Pinhole(1, 1, 0, 0, 4, 4, dist=(0, 0, 0, 0)).dist == ()  # all zero: no distortion
    assert CAMERA.resize(320, 240).dist == CAMERA.dist  # normalised coefficients survive a resize
    assert FISHEYE.crop(10, 10, 100, 100).fisheye and not FISHEYE.undistorted().fisheye
    with pytest.raises(SlamPriorError, match="fisheye distortion is 4 numbers"):
        Pinhole(1, 1, 0, 0, 4, 4, dist=(0.1, 0.2, 0.3, 0.0, 0.1), fisheye=True)
