import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from slam_prior import SlamPriorError
from slam_prior.datasets import detect_kind, open_dataset
from slam_prior.datasets.undistort import Undistortion
from slam_prior.io.images import KITTI_DEPTH_SCALE, read_depth_png, write_depth_png, write_rgb
from slam_prior.io.trajectory import read_tum

KITTI_K = (707.0493, 707.0493, 604.0814, 180.5066)
NYU_K = (518.8579, 519.46961, 325.58245, 253.73617)
KITTI_NAMES = ["0000000005", "0000000050", "0000000100"]


def write_calib(path: Path, fx, fy, cx, cy):
    rows = []
    for cam in range(4):
        P = np.array([[fx, 0, cx, -386.1448 * (cam % 2)], [0, fy, cy, 0], [0, 0, 1, 0]])
        rows.append(f"P{cam}: " + " ".join(f"{v:.12e}" for v in P.ravel()))
    path.write_text("\n".join(rows) + "\nTr: " + " ".join(["0"] * 12) + "\n")


@pytest.fixture
def kitti_root(shared_dir, tmp_path):
    """A KITTI odometry layout built from the real demo frames: ROOT/sequences/00, ROOT/poses/00.txt."""
    real = shared_dir / "data/real/kitti_demo"
    seq = tmp_path / "kitti" / "sequences" / "00"
    (seq / "image_2").mkdir(parents=True)
    (seq / "depth_2").mkdir()
    for i, name in enumerate(KITTI_NAMES):
        shutil.copy(real / "rgb" / f"{name}.png", seq / "image_2" / f"{i:06d}.png")
        shutil.copy(real / "depth" / f"{name}.png", seq / "depth_2" / f"{i:06d}.png")
    write_calib(seq / "calib.txt", *KITTI_K)
    (seq / "times.txt").write_text("0.000000e+00\n1.036e-01\n2.072e-01\n")
    poses = tmp_path / "kitti" / "poses"
    poses.mkdir()
    (poses / "00.txt").write_text("".join(f"1 0 0 0 0 1 0 0 0 0 1 {0.8 * i}\n" for i in range(3)))
    return tmp_path / "kitti"


def test_kitti_odometry_on_real_frames(kitti_root, shared_dir):
    ds = open_dataset(kitti_root / "sequences" / "00", kind="kitti")
    assert len(ds) == 3
    assert ds.intrinsics.as_tuple() == pytest.approx(KITTI_K)
    assert ds.intrinsics.size == (1242, 375)
    frame = ds[1]
    assert frame.rgb.shape == (375, 1242, 3) and frame.rgb.dtype == np.uint8
    # RGB order: the file read through OpenCV (BGR) flipped
    bgr = cv2.imread(str(shared_dir / "data/real/kitti_demo/rgb/0000000050.png"))
    np.testing.assert_array_equal(frame.rgb, bgr[..., ::-1])
    assert frame.timestamp == pytest.approx(0.1036)
    np.testing.assert_allclose(frame.gt_pose[:3, 3], [0, 0, 0.8])
    raw = cv2.imread(str(shared_dir / "data/real/kitti_demo/depth/0000000050.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_allclose(frame.gt_depth, raw / 256.0)
    valid = frame.gt_depth[frame.gt_depth > 0]
    assert 0.15 < valid.size / frame.gt_depth.size < 0.25 and 5.0 < valid.min() and valid.max() < 85.0
    assert frame.gt_normal is None and frame.gt_semantic is None
    assert ds.gt_mesh_path is None


def test_kitti_root_plus_sequence_id_and_detection(kitti_root):
    ds = open_dataset(kitti_root, kind="kitti_odometry", sequence="0")
    assert len(ds) == 3
    assert detect_kind(kitti_root / "sequences" / "00") == "kitti_odometry"
    with pytest.raises(SlamPriorError, match="KITTI root with sequences 00"):
        open_dataset(kitti_root, kind="kitti")


def test_kitti_stride_start_end_keep_original_index(kitti_root):
    ds = open_dataset(kitti_root / "sequences" / "00", start=1, stride=1, end=3)
    assert len(ds) == 2 and ds[0].index == 1 and ds[-1].index == 2
    ds = open_dataset(kitti_root / "sequences" / "00", stride=2)
    assert [f.index for f in ds] == [0, 2]
    assert ds.gt_trajectory is not None  # loader attributes stay reachable through the view
    with pytest.raises(SlamPriorError, match="no frames"):
        open_dataset(kitti_root / "sequences" / "00", start=5)


def test_kitti_missing_calibration(kitti_root):
    seq = kitti_root / "sequences" / "00"
    (seq / "calib.txt").unlink()
    with pytest.raises(SlamPriorError, match="calib.txt.*not found"):
        open_dataset(seq, kind="kitti")


def test_kitti_bad_intrinsics_and_pose_count(kitti_root):
    seq = kitti_root / "sequences" / "00"
    write_calib(seq / "calib.txt", -707.0, 707.0, 604.0, 180.0)
    with pytest.raises(SlamPriorError, match="calib.txt: P2: .*positive"):
        open_dataset(seq, kind="kitti")
    write_calib(seq / "calib.txt", *KITTI_K)
    (kitti_root / "poses" / "00.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(SlamPriorError, match="00.txt: 1 poses but 3 timestamps"):
        open_dataset(seq, kind="kitti")


def test_kitti_corrupt_and_odd_sized_images(kitti_root):
    seq = kitti_root / "sequences" / "00"
    (seq / "image_2" / "000001.png").write_bytes(b"not a png")
    ds = open_dataset(seq)
    with pytest.raises(SlamPriorError, match="000001.png: cannot decode"):
        ds[1]
    write_rgb(seq / "image_2" / "000002.png", np.zeros((100, 200, 3), np.uint8))
    with pytest.raises(SlamPriorError, match="000002.png: image is 200×100 but .* 1242×375"):
        ds[2]


@pytest.fixture
def tum_dir(shared_dir, tmp_path):
    """A TUM RGB-D layout from the real NYU frames; depth re-encoded at the TUM scale (×5000)."""
    real = shared_dir / "data/real/nyu_demo"
    root = tmp_path / "rgbd_dataset_freiburg1_desk"
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    rgb_rows, depth_rows = ["# color images"], ["# depth maps"]
    for i, (rgb, depth) in enumerate([("rgb_00000.jpg", "sync_depth_00000.png"),
                                      ("rgb_00050.jpg", "sync_depth_00050.png"),
                                      ("rgb_00100.jpg", "sync_depth_00100.png")]):
        t = 1305031102.175304 + i * 0.5
        shutil.copy(real / "rgb" / rgb, root / "rgb" / f"{t:.6f}.jpg")
        write_depth_png(root / "depth" / f"{t + 0.01:.6f}.png", read_depth_png(real / "depth" / depth, 1000.0), 5000.0)
        rgb_rows.append(f"{t:.6f} rgb/{t:.6f}.jpg")
        depth_rows.append(f"{t + 0.01:.6f} depth/{t + 0.01:.6f}.png")
    (root / "rgb.txt").write_text("\n".join(rgb_rows) + "\n")
    (root / "depth.txt").write_text("\n".join(depth_rows) + "\n")
    gt = ["# timestamp tx ty tz qx qy qz qw"]
    for k in range(0, 70):  # 100 Hz ground truth covering the first two images only
        t = 1305031102.175304 - 0.1 + k * 0.01
        gt.append(f"{t:.6f} {k * 0.01:.4f} 0 0 0 0 0 1")
    (root / "groundtruth.txt").write_text("\n".join(gt) + "\n")
    return root


def test_tum_rgbd_association_and_depth_scale(tum_dir, shared_dir):
    ds = open_dataset(tum_dir)
    assert len(ds) == 3 and ds.name.startswith("tum_rgbd")
    assert ds.intrinsics.as_tuple() == (517.3, 516.5, 318.6, 255.3)  # fr1 from the folder name
    frame = ds[0]
    nyu = read_depth_png(shared_dir / "data/real/nyu_demo/depth/sync_depth_00000.png", 1000.0)
    assert ds.intrinsics.distorted and not frame.intrinsics.distorted  # fr1 frames are undistorted on load
    np.testing.assert_allclose(frame.gt_depth, Undistortion(ds.intrinsics).labels(nyu), atol=1e-4)
    np.testing.assert_allclose(frame.gt_pose[:3, 3], [0.10, 0, 0], atol=1e-6)
    assert ds[1].gt_pose is not None and ds[2].gt_pose is None  # beyond the ground truth by > 0.02 s
    gt = read_tum(tum_dir / "groundtruth.txt")
    assert len(gt) == 70


def test_tum_intrinsics_from_flags_or_camera(tum_dir):
    assert open_dataset(tum_dir, camera="fr3").intrinsics.fx == 535.4
    assert open_dataset(tum_dir, fx=500.0).intrinsics.as_tuple() == (500.0, 500.0, 319.5, 239.5)
    plain = tum_dir.rename(tum_dir.parent / "my_rgbd")
    with pytest.raises(SlamPriorError, match="fr1\\|fr2\\|fr3"):
        open_dataset(plain, kind="tum")


def test_image_folder_with_intrinsics_file(shared_dir, tmp_path):
    folder = tmp_path / "imgs"
    shutil.copytree(shared_dir / "data/real/nyu_demo/rgb", folder)
    with pytest.raises(SlamPriorError, match="no intrinsics; pass --fx"):
        open_dataset(folder)
    (folder / "intrinsics.yaml").write_text("fx: 518.8579\nfy: 519.46961\ncx: 325.58245\ncy: 253.73617\n")
    ds = open_dataset(folder, kind="folder")
    assert ds.intrinsics.as_tuple() == NYU_K and len(ds) == 3
    assert [Path(f.source).name for f in ds] == ["rgb_00000.jpg", "rgb_00050.jpg", "rgb_00100.jpg"]
    assert ds[2].timestamp == pytest.approx(0.2)
    (folder / "intrinsics.yaml").write_text("fx: 518.8\nfy: 519.4\ncx: 325.5\ncy: 253.7\nwidth: 1280\n")
    with pytest.raises(SlamPriorError, match="width 1280"):
        open_dataset(folder)


def test_image_folder_sorts_naturally(tmp_path):
    for i in (10, 2, 1):
        write_rgb(tmp_path / f"img{i}.png", np.full((8, 8, 3), i, np.uint8))
    ds = open_dataset(tmp_path, fx=10.0)
    assert [int(f.rgb[0, 0, 0]) for f in ds] == [1, 2, 10]


def test_video_loader(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (64, 48))
    for i in range(6):
        image = np.zeros((48, 64, 3), np.uint8)
        image[:, i * 10 : i * 10 + 10] = 255
        writer.write(image)
    writer.release()
    (tmp_path / "intrinsics.json").write_text(json.dumps({"fx": 60, "fy": 60, "cx": 31.5, "cy": 23.5}))
    ds = open_dataset(path)
    assert len(ds) == 6 and ds.intrinsics.size == (64, 48)
    assert ds[3].timestamp == pytest.approx(3 / 25.0)
    for i in (0, 1, 4, 2):  # in order and with seeks
        bright = ds[i].rgb.mean(axis=(0, 2)) > 128
        assert bright[i * 10 + 5] and not bright[(i * 10 + 35) % 64]


def _folder_of(tmp_path, n=4):
    folder = tmp_path / "drive"
    folder.mkdir()
    for i in range(n):
        write_rgb(folder / f"{i:04d}.png", np.full((8, 8, 3), 10 * i, np.uint8))
    return folder


def test_image_folder_takes_kitti_poses_beside_the_images_or_by_option(tmp_path):
    folder = _folder_of(tmp_path)
    assert open_dataset(folder, fx=5.0)[0].gt_pose is None
    (folder / "poses.txt").write_text("".join(f"1 0 0 {0.1 * i} 0 1 0 0 0 0 1 {1.5 * i}\n" for i in range(4)))
    ds = open_dataset(folder, fx=5.0, stride=2)
    assert ds[1].index == 2 and ds[1].gt_pose[:3, 3] == pytest.approx([0.2, 0.0, 3.0])
    other = tmp_path / "raw_oxts_poses.txt"
    other.write_text("".join(f"1 0 0 0 0 1 0 0 0 0 1 {2.0 * i}\n" for i in range(4)))
    assert open_dataset(folder, fx=5.0, ground_truth=other)[3].gt_pose[2, 3] == pytest.approx(6.0)
    other.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(SlamPriorError, match="1 KITTI poses for 4 frames"):
        open_dataset(folder, fx=5.0, ground_truth=other)


def test_a_found_file_that_is_not_ground_truth_is_left_out_with_a_warning(tmp_path, caplog):
    folder = _folder_of(tmp_path)
    (folder / "poses.txt").write_text("1 2 3\n")  # someone else's file
    ds = open_dataset(folder, fx=5.0)
    assert ds[0].gt_pose is None and "read without ground truth" in caplog.text
    with pytest.raises(SlamPriorError, match="rows of 3 numbers"):
        open_dataset(folder, fx=5.0, ground_truth=folder / "poses.txt")  # asked for: an error


def test_image_folder_pairs_a_tum_trajectory_by_timestamp(tmp_path):
    folder = _folder_of(tmp_path)
    (folder / "times.txt").write_text("10.00\n10.10\n10.20\n10.30\n")
    # poses at 10.005 (5 ms off frame 0), 10.19 (10 ms off frame 2) and 10.35 (50 ms from frame 3: too far)
    (folder / "groundtruth.txt").write_text("# t x y z qx qy qz qw\n10.005 1 0 0 0 0 0 1\n10.19 2 0 0 0 0 0 1\n"
                                            "10.35 3 0 0 0 0 0 1\n")
    ds = open_dataset(folder, fx=5.0)
    assert [None if f.gt_pose is None else f.gt_pose[0, 3] for f in ds] == [1.0, None, 2.0, None]
    (folder / "groundtruth.txt").write_text("50.0 1 0 0 0 0 0 1\n")
    with pytest.raises(SlamPriorError, match="no pose within 0.02 s"):
        open_dataset(folder, fx=5.0, ground_truth=folder / "groundtruth.txt")


@pytest.mark.parametrize(
    "make, kind, match",
    [
        (lambda d: d / "missing", "auto", "no such file or folder"),
        (lambda d: d, "folder", "no images found"),
        (lambda d: d, "auto", "cannot tell the dataset kind"),
        (lambda d: (d / "x.txt").write_text("hi") and d / "x.txt", "auto",
         "not a folder, a video .* or a ROS recording"),
        (lambda d: d, "colmap", "unknown dataset kind"),
    ],
)
def test_bad_dataset_paths(tmp_path, make, kind, match):
    with pytest.raises(SlamPriorError, match=match):
        open_dataset(make(tmp_path), kind=kind)


def test_non_finite_intrinsics_and_unknown_options(tmp_path):
    write_rgb(tmp_path / "a.png", np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(SlamPriorError, match="options --fx.*fx=nan"):
        open_dataset(tmp_path, fx=float("nan"))
    with pytest.raises(SlamPriorError, match="does not take option"):
        open_dataset(tmp_path, fx=5.0, sequence="00")


def test_kitti_depth_scale_constant():
    assert KITTI_DEPTH_SCALE == 256.0


def test_written_files_get_ordinary_permissions(tmp_path):
    import os

    from slam_prior.io.atomic import atomic_write_text

    path = atomic_write_text(tmp_path / "a.txt", "x")
    mask = os.umask(0)
    os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]
