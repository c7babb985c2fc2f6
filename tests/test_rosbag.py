"""ROS recordings: bags written with rosbags' writers (ROS 1, ROS 2 SQLite and MCAP; raw and compressed images;
camera_info with distortion; a pose topic) read back through the loader with the pixels, intrinsics, distortion,
timestamps and poses that were written; image encodings decoded as cv_bridge does; bad recordings refused."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from slam_prior.camera import Pinhole
from slam_prior.cli import main
from slam_prior.datasets import detect_kind, open_dataset
from slam_prior.datasets.ros_messages import camera_from_info, pose_matrix, raw_pixels, sixteen_bit_shift, to_rgb
from slam_prior.datasets.rosbag import RosBag
from slam_prior.errors import SlamPriorError
from slam_prior.geometry.rotation import matrix_to_quat_xyzw
from slam_prior.io.rosbag_writer import RecordedFrame, write_recording

CAMERA = Pinhole(300.0, 310.0, 80.5, 60.25, 160, 120, dist=(0.1, -0.05, 0.001, 0.002, 0.01))
STAMPS = 1_700_000_000.0 + np.array([0.0, 0.05, 0.1, 0.2, 0.25, 0.3])  # float64 resolves 0.24 µs here


def _images(grey: bool = False) -> list[np.ndarray]:
    """Smooth images (a JPEG keeps them within a few grey levels) that differ from frame to frame."""
    u, v = np.meshgrid(np.arange(160), np.arange(120))
    frames = []
    for i in range(len(STAMPS)):
        r = 128 + 100 * np.sin(u / 17.0 + i) * np.cos(v / 23.0)
        g = 128 + 90 * np.cos(u / 29.0 - v / 31.0 + i)
        b = 128 + 80 * np.sin((u + v) / 41.0 - i)
        rgb = np.clip(np.stack([r, g, b], -1), 0, 255).astype(np.uint8)
        frames.append(rgb[..., 1].copy() if grey else rgb)
    return frames


def _poses() -> list[np.ndarray]:
    poses = []
    for i in range(len(STAMPS)):
        c, s = np.cos(0.1 * i), np.sin(0.1 * i)
        pose = np.eye(4)
        pose[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
        pose[:3, 3] = [0.5 * i, -0.1 * i, 2.0 + i]
        poses.append(pose)
    return poses


def _record(path, storage="ros1", compression=None, grey=False, camera=CAMERA, **options):
    frames = [RecordedFrame(t, image, pose) for t, image, pose in zip(STAMPS, _images(grey), _poses(), strict=True)]
    return write_recording(path, frames, camera, storage, compression, **options)


@pytest.mark.parametrize("storage", ["ros1", "sqlite3", "mcap"])
@pytest.mark.parametrize("compression", [None, "png", "jpeg"])
def test_a_recording_reads_back_as_written(tmp_path, storage, compression):
    path = _record(tmp_path / ("rec.bag" if storage == "ros1" else "rec"), storage, compression)
    assert detect_kind(path) == "rosbag"
    bag = RosBag(path, gt_topic="/ground_truth/pose")
    assert len(bag) == len(STAMPS)
    assert bag.intrinsics == CAMERA  # the raw camera as written; frames come undistorted
    for i, (image, pose) in enumerate(zip(_images(), _poses(), strict=True)):
        frame = bag[i]
        assert frame.timestamp == pytest.approx(STAMPS[i], abs=1e-6)
        np.testing.assert_allclose(frame.gt_pose, pose, atol=1e-12)
        pixels, encoding = bag._pixels(i)  # before undistortion
        rgb = to_rgb(pixels, encoding)
        error = np.abs(rgb.astype(int) - image).max()
        assert error <= (6 if compression == "jpeg" else 0)
    assert bag[0].intrinsics == CAMERA.undistorted()
    assert bag._undistortion.raw == CAMERA


def test_a_bare_mcap_file_and_grey_images(tmp_path):
    folder = _record(tmp_path / "rec", "mcap", grey=True)
    bare = next(folder.glob("*.mcap"))
    bag = open_dataset(bare)
    assert np.array_equal(bag._pixels(2)[0], _images(grey=True)[2])
    assert bag[2].rgb.shape == (120, 160, 3)


def test_frames_are_stamped_by_header_not_receive_time_and_read_in_any_order(tmp_path):
    path = _record(tmp_path / "late.bag", receive_delay=0.7)
    bag = RosBag(path)
    np.testing.assert_allclose(bag.timestamps, STAMPS, atol=1e-6)
    in_order = [bag._pixels(i)[0] for i in range(len(bag))]
    for i in (4, 1, 5, 0, 3):  # seeks backwards and forwards give the same frames
        assert np.array_equal(bag._pixels(i)[0], in_order[i])
    view = open_dataset(path, start=1, stride=2)
    assert [f.index for f in view] == [1, 3, 5]
    assert [f.timestamp for f in view] == pytest.approx(STAMPS[1::2].tolist(), abs=1e-6)


def test_options_override_camera_info(tmp_path):
    path = _record(tmp_path / "r.bag")
    bag = open_dataset(path, fx=200.0)
    assert (bag.intrinsics.fx, bag.intrinsics.fy, bag.intrinsics.cx) == (200.0, 200.0, 79.5)
    assert not bag.intrinsics.distorted


@pytest.mark.parametrize(("camera", "model"), [
    (Pinhole(300, 300, 80, 60, 160, 120, dist=(0.1, -0.2, 0.001, 0.0, 0.05, 0.2, -0.1, 0.01)), "rational_polynomial"),
    (Pinhole(300, 300, 80, 60, 160, 120, dist=(0.01, -0.02, 0.003, -0.001), fisheye=True), "equidistant"),
])
def test_distortion_models_of_camera_info(tmp_path, camera, model):
    path = _record(tmp_path / "r.bag", camera=camera)
    bag = RosBag(path)
    bag[0]
    assert bag._undistortion.raw == camera


def test_ground_truth_from_a_tum_file(tmp_path):
    path = _record(tmp_path / "r.bag")
    rows = [f"{t:.9f} {p[0, 3]} {p[1, 3]} {p[2, 3]} 0 0 0 1" for t, p in zip(STAMPS, _poses(), strict=True)]
    (tmp_path / "gt.txt").write_text("\n".join(rows[::2]) + "\n")  # every other frame has a pose
    bag = open_dataset(path, ground_truth=tmp_path / "gt.txt")
    assert [f.gt_pose is not None for f in bag] == [True, False, True, False, True, False]
    assert bag[2].gt_pose[2, 3] == pytest.approx(4.0)


def _message(encoding, pixels, bigendian=False, pad=0):
    h, w = pixels.shape[:2]
    data = pixels.astype(pixels.dtype.newbyteorder(">" if bigendian else "<")).tobytes()
    row = len(data) // h
    padded = b"".join(data[r * row:(r + 1) * row] + b"\0" * pad for r in range(h))
    return SimpleNamespace(encoding=encoding, height=h, width=w, step=row + pad, is_bigendian=int(bigendian),
                           data=np.frombuffer(padded, np.uint8))


def test_image_encodings():
    rgb = _images()[0]
    bgr = np.ascontiguousarray(rgb[..., ::-1])
    for encoding, pixels in (("rgb8", rgb), ("bgr8", bgr), ("8UC3", bgr),
                             ("rgba8", np.dstack([rgb, np.full(rgb.shape[:2], 7, np.uint8)])),
                             ("bgra8", np.dstack([bgr, np.full(rgb.shape[:2], 7, np.uint8)]))):
        msg = _message(encoding, pixels, pad=3)
        assert np.array_equal(to_rgb(raw_pixels(msg), encoding), rgb), encoding
    grey12 = (_images(grey=True)[0].astype(np.uint16) << 4) | 9  # a 12-bit camera
    for bigendian in (False, True):
        pixels = raw_pixels(_message("mono16", grey12, bigendian=bigendian, pad=2))
        assert np.array_equal(pixels, grey12)
        shift = sixteen_bit_shift(pixels)
        assert shift == 4
        assert np.array_equal(to_rgb(pixels, "mono16", shift)[..., 0], _images(grey=True)[0])
    with pytest.raises(SlamPriorError, match="yuv422.*not supported"):
        raw_pixels(_message("yuv422", rgb))


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_images_are_demosaiced_with_their_pattern(pattern):
    rgb = cv2.GaussianBlur(_images()[1], (9, 9), 3)
    channel = {"r": 0, "g": 1, "b": 2}
    mosaic = np.empty(rgb.shape[:2], np.uint8)
    for k, colour in enumerate(pattern):  # the 2×2 block, row by row, as the encoding's name spells it
        dy, dx = divmod(k, 2)
        mosaic[dy::2, dx::2] = rgb[dy::2, dx::2, channel[colour]]
    out = to_rgb(raw_pixels(_message(f"bayer_{pattern}8", mosaic)), f"bayer_{pattern}8").astype(int)
    inner = (slice(4, -4), slice(4, -4))
    assert np.abs(out[inner] - rgb[inner]).mean() < 3  # a wrong pattern swaps red and blue: tens of levels off


def test_camera_info_checks():
    info = SimpleNamespace(k=np.zeros(9), d=[], distortion_model="plumb_bob", width=160, height=120)
    with pytest.raises(SlamPriorError, match="uncalibrated"):
        camera_from_info(info)
    info.k = CAMERA.K.reshape(-1)
    info.d, info.distortion_model = [0.1, 0.0, 0.0, 0.0, 0.0], "kannala_brandt"
    with pytest.raises(SlamPriorError, match="kannala_brandt"):
        camera_from_info(info)


def _two_camera_bag(path):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS1_NOETIC)
    with Writer(path) as writer:
        for topic in ("/left/image_raw", "/right/image_raw"):
            writer.add_connection(topic, "sensor_msgs/msg/Image", typestore=typestore)
    return path


def test_several_image_topics_need_topic_and_other_topics_are_refused(tmp_path, capsys):
    path = _two_camera_bag(tmp_path / "stereo.bag")
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "/left/image_raw, /right/image_raw" in err[0] and "--topic" in err[0]
    single = _record(tmp_path / "r.bag")
    with pytest.raises(SlamPriorError, match="CameraInfo, not an image"):
        RosBag(single, topic="/camera/camera_info")
    with pytest.raises(SlamPriorError, match="no topic '/nope'"):
        RosBag(single, topic="/nope")
    with pytest.raises(SlamPriorError, match="ground-truth topic /camera/camera_info is of type"):
        RosBag(single, gt_topic="/camera/camera_info")


def test_a_camera_info_of_another_size_is_refused(tmp_path):
    path = _record(tmp_path / "r.bag", camera=CAMERA.resize(320, 240))
    with pytest.raises(SlamPriorError, match="320×240 images but /camera/image_raw has 160×120"):
        RosBag(path)


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_a_damaged_recording_is_refused_in_one_line(tmp_path, capsys, damage):
    good = _record(tmp_path / "good.bag").read_bytes()
    bad = tmp_path / "bad.bag"
    bad.write_bytes(good[: len(good) // 2] if damage == "truncated" else b"#ROSBAG V2.0\n" + bytes(500))
    out = tmp_path / "out"
    assert main(["run", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0]
    assert not out.exists()


def test_info_lists_topics_and_cameras(tmp_path, capsys):
    path = _record(tmp_path / "r.bag", compression="jpeg")
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "3 topics, 18 messages" in out
    line = next(x for x in out.splitlines() if "/camera/image_raw/compressed" in x)
    assert "sensor_msgs/msg/CompressedImage" in line and "6 msgs" in line
    assert "fx=300.00 fy=310.00 cx=80.50 cy=60.25, plumb_bob 0.1 -0.05 0.001 0.002 0.01" in line
    assert "16.67 Hz" in line  # 5 intervals over the recording's 0.3 s


def test_pose_messages_of_each_type_give_the_same_pose():
    pose = _poses()[3]
    qx, qy, qz, qw = matrix_to_quat_xyzw(pose[:3, :3])
    point = SimpleNamespace(x=pose[0, 3], y=pose[1, 3], z=pose[2, 3])
    rotation = SimpleNamespace(x=-qx, y=-qy, z=-qz, w=-qw)  # q and -q: the same rotation
    geometry = SimpleNamespace(position=point, orientation=rotation)
    messages = {
        "geometry_msgs/msg/PoseStamped": SimpleNamespace(pose=geometry),
        "geometry_msgs/msg/PoseWithCovarianceStamped": SimpleNamespace(pose=SimpleNamespace(pose=geometry)),
        "nav_msgs/msg/Odometry": SimpleNamespace(pose=SimpleNamespace(pose=geometry)),
        "geometry_msgs/msg/TransformStamped": SimpleNamespace(
            transform=SimpleNamespace(translation=point, rotation=rotation)),
    }
    for msgtype, msg in messages.items():
        np.testing.assert_allclose(pose_matrix(msg, msgtype), pose, atol=1e-12, err_msg=msgtype)


def test_compressed_bayer_keeps_its_pattern_and_rectified_topics_take_the_projection():
    from slam_prior.datasets.ros_messages import compressed_encoding
    from slam_prior.datasets.rosbag import is_rectified

    mosaic = np.zeros((4, 6), np.uint8)
    assert compressed_encoding(mosaic, "bayer_rggb8; png compressed ") == "bayer_rggb8"
    assert compressed_encoding(mosaic.astype(np.uint16), "bayer_gbrg16; png compressed") == "bayer_gbrg16"
    assert compressed_encoding(mosaic, "jpeg") == "mono8"
    assert is_rectified("/cam/image_rect_color/compressed") and not is_rectified("/cam/image_raw")
    P = np.array([[250.0, 0, 81, 0], [0, 251, 61, 0], [0, 0, 1, 0]])
    info = SimpleNamespace(k=CAMERA.K.reshape(-1), d=list(CAMERA.dist), p=P.reshape(-1), distortion_model="plumb_bob",
                           width=160, height=120)
    rectified = camera_from_info(info, rectified=True)
    assert (rectified.fx, rectified.fy, rectified.cx, rectified.cy, rectified.dist) == (250, 251, 81, 61, ())
