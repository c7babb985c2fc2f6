import json

import numpy as np
import open3d as o3d
import pytest
import torch
from PIL import Image

from slam_prior import SlamPriorError
from slam_prior.camera import Pinhole
from slam_prior.cli import main
from slam_prior.io.images import read_depth_png, write_rgb
from slam_prior.metrology import measure_distance, parse_pixel_pair, point_at
from slam_prior.prior import build_model
from slam_prior.prior.checkpoint import save_checkpoint

K = Pinhole(100.0, 100.0, 49.5, 39.5, 100, 80)


def test_distance_on_a_fronto_parallel_plane():
    depth = np.full((80, 100), 5.0, np.float32)
    # 40 px apart at 5 m with f = 100 px: 40 / 100 * 5 = 2 m
    assert measure_distance(depth, K, (20, 30), (60, 30)) == pytest.approx(2.0)
    np.testing.assert_allclose(point_at(depth, K, (49.5, 39.5)), [0, 0, 5.0])


def test_distance_between_planes_at_different_depths_and_holes():
    depth = np.full((80, 100), 4.0, np.float32)
    depth[:, 50:] = 8.0
    depth[30, 20] = 0.0  # a hole under the first pixel: the median of its neighbours fills it
    a = np.array([(20 - 49.5) / 100 * 4, (30 - 39.5) / 100 * 4, 4.0])
    b = np.array([(80 - 49.5) / 100 * 8, (30 - 39.5) / 100 * 8, 8.0])
    assert measure_distance(depth, K, (20, 30), (80, 30)) == pytest.approx(np.linalg.norm(a - b))


def test_metrology_errors():
    depth = np.zeros((80, 100), np.float32)
    with pytest.raises(SlamPriorError, match="no valid depth"):
        point_at(depth, K, (10, 10))
    with pytest.raises(SlamPriorError, match="outside"):
        point_at(depth, K, (100, 10))
    with pytest.raises(SlamPriorError, match="u1,v1:u2,v2"):
        parse_pixel_pair("1,2-3,4")
    assert parse_pixel_pair("1,2:3.5,4") == ((1.0, 2.0), (3.5, 4.0))


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pth"
    metadata = {"training_data": "untrained", "cstm_mode": "label", "canonical_focal": 1000.0, "metrics": {}}
    return save_checkpoint(path, build_model("tiny").eval(), metadata)


def test_depth_command_writes_maps_and_measures(tiny_checkpoint, tmp_path, capsys):
    rng = np.random.default_rng(0)
    image = tmp_path / "img.png"
    write_rgb(image, rng.integers(0, 255, (98, 140, 3), dtype=np.uint8))
    out = tmp_path / "out"
    code = main(["depth", str(image), "--prior", str(tiny_checkpoint), "--fx", "120", "--out", str(out),
                 "--measure", "10,10:120,80"])
    assert code == 0
    depth = np.load(out / "img_depth.npy")
    assert depth.shape == (98, 140) and depth.dtype == np.float32 and (depth > 0).all()
    np.testing.assert_allclose(read_depth_png(out / "img_depth.png", 256.0), depth, atol=1 / 512 + 1e-6)
    for name in ("img_depth_preview.png", "img_normal.png", "img_normal_preview.png"):
        assert (out / name).stat().st_size > 0
    summary = json.loads((out / "depth_summary.json").read_text())
    expected = measure_distance(depth, Pinhole(120, 120, 69.5, 48.5, 140, 98), (10, 10), (120, 80))
    assert summary[0]["measurements"][0]["distance_m"] == pytest.approx(expected, rel=1e-6)
    assert f"{expected:.3f} m" in capsys.readouterr().out
    cloud = o3d.io.read_point_cloud(str(out / "img_points.ply"))  # camera-frame points in metres
    k = Pinhole(120, 120, 69.5, 48.5, 140, 98)
    assert len(cloud.points) == depth.size and cloud.has_colors()
    np.testing.assert_allclose(np.asarray(cloud.points), k.unproject_depth(depth).reshape(-1, 3), rtol=1e-6)


def _jpeg_with_exif(path, tags: dict, size=(160, 120)):
    image = Image.fromarray(np.full((size[1], size[0], 3), 120, np.uint8))
    exif = Image.Exif()
    sub = exif.get_ifd(0x8769)
    sub.update(tags)
    image.save(path, exif=exif)
    return path


def test_focal_length_from_exif(tmp_path):
    from slam_prior.datasets.exif import focal_from_exif

    f35 = _jpeg_with_exif(tmp_path / "a.jpg", {0xA405: 28})
    focal, source = focal_from_exif(f35, 160, 120)
    assert focal == pytest.approx(28 * 200 / np.hypot(36, 24)) and "35mm" in source
    # 4.5 mm lens, 1000 pixels per cm on a 4000-pixel-wide sensor image, this image 160 wide: 450 px × 160/4000
    sensor = _jpeg_with_exif(tmp_path / "b.jpg", {0x920A: 4.5, 0xA20E: 1000.0, 0xA210: 3, 0xA002: 4000})
    assert focal_from_exif(sensor, 160, 120)[0] == pytest.approx(4.5 * 100 * 160 / 4000)
    assert focal_from_exif(_jpeg_with_exif(tmp_path / "c.jpg", {0x920A: 4.5}), 160, 120) is None
    assert focal_from_exif(tmp_path / "missing.jpg", 160, 120) is None


def test_depth_command_takes_the_camera_from_exif(tiny_checkpoint, tmp_path, capsys):
    image = _jpeg_with_exif(tmp_path / "photo.jpg", {0xA405: 35})
    assert main(["depth", str(image), "--prior", str(tiny_checkpoint), "--measure", "10,10:100,80"]) == 0
    out = capsys.readouterr().out
    assert "FocalLengthIn35mmFilm" in out and f"fx {35 * 200 / np.hypot(36, 24):.1f} px" in out


def test_depth_command_bad_input(tiny_checkpoint, tmp_path, capsys):
    image = tmp_path / "img.png"
    write_rgb(image, np.zeros((50, 60, 3), np.uint8))
    assert main(["depth", str(image), "--prior", str(tmp_path / "missing.pth"), "--fx", "50"]) == 2
    assert "checkpoint file not found" in capsys.readouterr().err
    assert main(["depth", str(image), "--prior", "no-such-model", "--fx", "50"]) == 2
    assert "no depth prior named 'no-such-model'" in capsys.readouterr().err
    assert main(["depth", str(image), "--prior", str(tiny_checkpoint)]) == 2
    assert "no intrinsics" in capsys.readouterr().err
