"""EuRoC / ASL folders: sensor.yaml and data.csv parsed, ground truth turned into camera poses through both
sensors' T_BS; and the real TUM head re-packed as an EuRoC folder and as a ROS 1 bag tracks exactly as its TUM
folder does (same pixels, stamps, intrinsics and ground truth through another loader)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from slam_prior.camera import Pinhole
from slam_prior.datasets import detect_kind, open_dataset
from slam_prior.errors import SlamPriorError
from slam_prior.geometry.rotation import matrix_to_quat_xyzw
from slam_prior.io.rosbag_writer import RecordedFrame, write_recording
from slam_prior.pipeline import PipelineOptions, run_pipeline

T_BS_CAMERA = np.array([[0.0, -1, 0, 0.05], [1, 0, 0, -0.02], [0, 0, 1, 0.01], [0, 0, 0, 1]])  # cam0 in the body


def write_euroc(root, images, stamps, camera: Pinhole, camera_poses, model="radial-tangential"):
    """An ASL folder: cam0 (images linked, not copied) and state_groundtruth_estimate0 holding the body poses
    T_RB = T_RC · T_BS⁻¹ that give back `camera_poses`."""
    cam = root / "mav0" / "cam0"
    (cam / "data").mkdir(parents=True)
    rows = ["#timestamp [ns],filename"]
    for image, t in zip(images, stamps, strict=True):
        name = f"{round(t * 1e9)}.png"
        (cam / "data" / name).symlink_to(image)
        rows.append(f"{round(t * 1e9)},{name}")
    (cam / "data.csv").write_text("\n".join(rows) + "\n")
    sensor = {"sensor_type": "camera", "T_BS": {"cols": 4, "rows": 4, "data": T_BS_CAMERA.reshape(-1).tolist()},
              "rate_hz": 30, "resolution": [camera.width, camera.height], "camera_model": "pinhole",
              "intrinsics": [camera.fx, camera.fy, camera.cx, camera.cy], "distortion_model": model,
              "distortion_coefficients": list(camera.dist)}
    (cam / "sensor.yaml").write_text("%YAML:1.0\n" + yaml.safe_dump(sensor))
    gt = root / "mav0" / "state_groundtruth_estimate0"
    gt.mkdir()
    lines = ["#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []"]
    for t, pose in zip(stamps, camera_poses, strict=True):
        if pose is None:
            continue
        body = pose @ np.linalg.inv(T_BS_CAMERA)
        qx, qy, qz, qw = matrix_to_quat_xyzw(body[:3, :3])
        values = [*body[:3, 3], qw, qx, qy, qz]
        lines.append(f"{round(t * 1e9)}," + ",".join(f"{v:.17g}" for v in values))
    (gt / "data.csv").write_text("\n".join(lines) + "\n")
    return root


def _tiny_sequence(tmp_path, n=4):
    import cv2

    images = []
    for i in range(n):
        path = tmp_path / f"src{i}.png"
        cv2.imwrite(str(path), np.full((48, 64), 40 * i, np.uint8))
        images.append(path)
    poses = [np.eye(4) for _ in range(n)]
    for i, pose in enumerate(poses):
        pose[:3, 3] = [i, 2 * i, 0.5]
    return images, 1403636579.7635555 + 0.05 * np.arange(n), poses


def test_an_asl_folder_reads_back(tmp_path):
    images, stamps, poses = _tiny_sequence(tmp_path)
    camera = Pinhole(45.0, 46.0, 31.5, 23.5, 64, 48, dist=(-0.28, 0.07, 0.0002, 0.00002))
    root = write_euroc(tmp_path / "MH_01", images, stamps, camera, poses)
    assert detect_kind(root) == detect_kind(root / "mav0") == "euroc"
    seq = open_dataset(root)
    assert len(seq) == 4 and seq.intrinsics == camera
    for i, frame in enumerate(seq):
        assert frame.timestamp == pytest.approx(stamps[i], abs=1e-6)
        np.testing.assert_allclose(frame.gt_pose, poses[i], atol=1e-12)
        assert frame.rgb[20, 30, 0] == 40 * i
    fisheye = write_euroc(tmp_path / "tumvi", images, stamps, Pinhole(45, 45, 31.5, 23.5, 64, 48,
                                                                      dist=(0.01, 0.002, -0.001, 0.0003)),
                          poses, model="equidistant")
    assert open_dataset(fisheye).intrinsics.fisheye


def test_bad_asl_folders_are_named(tmp_path):
    images, stamps, poses = _tiny_sequence(tmp_path)
    camera = Pinhole(45.0, 46.0, 31.5, 23.5, 64, 48)
    root = write_euroc(tmp_path / "seq", images, stamps, camera, poses, model="omni")
    with pytest.raises(SlamPriorError, match="distortion_model 'omni' is not supported"):
        open_dataset(root)
    with pytest.raises(SlamPriorError, match="no camera 'cam1'; cameras: cam0"):
        open_dataset(root, kind="euroc", camera="cam1")
    (root / "mav0" / "cam0" / "data.csv").write_text("#timestamp [ns],filename\nabc,x.png\n")
    with pytest.raises(SlamPriorError, match=r"data.csv:2: expected 'timestamp \[ns\],filename'"):
        open_dataset(root)


@pytest.fixture(scope="module")
def tum_head(shared_dir):
    path = shared_dir / "data" / "real" / "tum_fr1_rpy_head"
    if not path.exists():
        pytest.skip(f"{path} not found")
    return open_dataset(path, kind="tum", camera="fr1", end=30)


def _repacked(tum_head, tmp_path):
    """The TUM head as an EuRoC folder and as a ROS 1 bag of raw images with camera_info and a pose topic."""
    base = tum_head.base
    indices = list(tum_head.indices)
    stamps = base.timestamps[indices]
    poses = [base.gt_trajectory.poses[base.gt_index[i]] if base.gt_index[i] >= 0 else None for i in indices]
    euroc = write_euroc(tmp_path / "euroc", [base.images[i] for i in indices], stamps, base.intrinsics, poses)
    bag = write_recording(tmp_path / "tum.bag", (RecordedFrame(t, base._read_checked_rgb(base.images[i]), pose)
                                                 for i, t, pose in zip(indices, stamps, poses, strict=True)),
                          base.intrinsics)
    return open_dataset(euroc), open_dataset(bag, gt_topic="/ground_truth/pose")


def test_the_tum_head_repacked_gives_the_same_frames(tum_head, tmp_path):
    for other in _repacked(tum_head, tmp_path):
        assert len(other) == len(tum_head)
        for a, b in zip(tum_head, other, strict=True):
            assert np.array_equal(a.rgb, b.rgb) and a.intrinsics == b.intrinsics
            assert b.timestamp == pytest.approx(a.timestamp, abs=1e-6)
            assert (a.gt_pose is None) == (b.gt_pose is None)
            if a.gt_pose is not None:
                np.testing.assert_allclose(b.gt_pose, a.gt_pose, atol=1e-9)


def test_the_tum_head_as_euroc_folder_tracks_as_the_tum_folder(tum_head, tmp_path):
    euroc, _ = _repacked(tum_head, tmp_path)
    options = PipelineOptions(prior="none", map=False, progress=False, rolling_shutter=0.0)
    reference = run_pipeline(tum_head, options, tmp_path / "tum").metrics["trajectory"]["ate_rmse"]
    from_euroc = run_pipeline(euroc, options, tmp_path / "euroc_run").metrics["trajectory"]["ate_rmse"]
    assert from_euroc == pytest.approx(reference, rel=0.01)
