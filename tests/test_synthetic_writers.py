"""Synthetic writers: KITTI layout round trip through the loader, resuming, training shards, CLI."""

import json

import numpy as np
import open3d as o3d
import pytest

from slam_prior.cli import main
from slam_prior.datasets import open_dataset
from slam_prior.errors import SlamPriorError
from slam_prior.io.images import KITTI_DEPTH_SCALE
from slam_prior.synthetic import kitti_writer, make_sequence, write_kitti_layout, write_training_shards
from slam_prior.synthetic.shards import FOCAL_RANGE, IMAGE_SIZES


@pytest.fixture(scope="module")
def sequence():
    return make_sequence("driving", frames=4, seed=2, width=96, height=40)


def test_kitti_layout_round_trips_through_the_loader(sequence, tmp_path):
    folder = write_kitti_layout(sequence, tmp_path, progress=False)
    assert folder == tmp_path / "sequences" / "00"
    data = open_dataset(folder, kind="kitti_odometry")
    assert len(data) == len(sequence)
    assert data.intrinsics == sequence.intrinsics
    first_inv = np.linalg.inv(sequence.trajectory.poses[0])
    for i in range(len(sequence)):
        ours, back = sequence[i], data[i]
        np.testing.assert_array_equal(back.rgb, ours.rgb)
        np.testing.assert_allclose(back.gt_depth, ours.gt_depth, atol=0.5 / KITTI_DEPTH_SCALE + 1e-6)
        assert np.array_equal(back.gt_depth == 0, ours.gt_depth == 0)
        np.testing.assert_allclose(back.gt_normal, ours.gt_normal, atol=1e-4)
        np.testing.assert_array_equal(back.gt_semantic, ours.gt_semantic)
        np.testing.assert_allclose(back.gt_pose, first_inv @ ours.gt_pose, atol=1e-9)
        assert back.timestamp == pytest.approx(ours.timestamp, abs=1e-9)


def test_calib_has_four_projection_rows_with_p2_equal_to_k(sequence, tmp_path):
    folder = write_kitti_layout(sequence, tmp_path, progress=False)
    rows = {}
    for line in (folder / "calib.txt").read_text().splitlines():
        key, values = line.split(":")
        rows[key] = np.array(values.split(), dtype=float)
    assert {"P0", "P1", "P2", "P3"} <= set(rows) and all(len(v) == 12 for v in rows.values())
    expected = np.hstack([sequence.intrinsics.K, np.zeros((3, 1))])
    np.testing.assert_allclose(rows["P2"].reshape(3, 4), expected)


def test_mesh_file_is_in_the_first_camera_frame(sequence, tmp_path):
    folder = write_kitti_layout(sequence, tmp_path, progress=False)
    mesh = o3d.io.read_triangle_mesh(str(folder / "mesh.ply"))
    world = np.asarray(sequence.mesh.vertices)
    expected = world @ np.linalg.inv(sequence.trajectory.poses[0])[:3, :3].T + np.linalg.inv(
        sequence.trajectory.poses[0])[:3, 3]
    np.testing.assert_allclose(np.asarray(mesh.vertices), expected, atol=1e-5)
    assert len(mesh.triangles) == len(sequence.mesh.triangles)


def test_depth_beyond_the_png_range_is_stored_as_invalid(tmp_path, monkeypatch):
    seq = make_sequence("driving", frames=1, seed=2, width=48, height=24)
    monkeypatch.setattr(kitti_writer, "MAX_PNG_DEPTH", 20.0)
    folder = write_kitti_layout(seq, tmp_path, progress=False)
    back = open_dataset(folder, kind="kitti_odometry")[0].gt_depth
    depth = seq[0].gt_depth
    assert np.all(back[depth >= 20.0] == 0) and np.any(depth >= 20.0)
    assert np.all(back[(depth > 0) & (depth < 20.0)] > 0)


def test_interrupted_write_keeps_finished_frames_and_resumes(sequence, tmp_path, monkeypatch):
    original = kitti_writer.write_rgb
    calls = []

    def failing(path, rgb):
        calls.append(path.name)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return original(path, rgb)

    monkeypatch.setattr(kitti_writer, "write_rgb", failing)
    with pytest.raises(KeyboardInterrupt):
        write_kitti_layout(sequence, tmp_path, progress=False)
    images = tmp_path / "sequences" / "00" / "image_2"
    assert sorted(p.name for p in images.iterdir()) == ["000000.png", "000001.png"]  # no partial files
    first = (images / "000000.png").stat().st_mtime_ns

    monkeypatch.setattr(kitti_writer, "write_rgb", original)
    rendered = []
    render = type(sequence).__getitem__
    monkeypatch.setattr(type(sequence), "__getitem__", lambda self, i: rendered.append(i) or render(self, i))
    write_kitti_layout(sequence, tmp_path, progress=False)
    assert rendered == [2, 3]
    assert (images / "000000.png").stat().st_mtime_ns == first
    assert len(open_dataset(images.parent, kind="kitti_odometry")) == 4


def test_a_different_sequence_is_not_written_over_another(sequence, tmp_path):
    write_kitti_layout(sequence, tmp_path, progress=False)
    other = make_sequence("driving", frames=4, seed=3, width=96, height=40)
    with pytest.raises(SlamPriorError, match="different synthetic sequence"):
        write_kitti_layout(other, tmp_path, progress=False)


def test_training_shards_hold_varied_cameras_with_consistent_arrays(tmp_path):
    index_path = write_training_shards(tmp_path, n_clips=2, frames_per_clip=2, seed=4, progress=False)
    index = json.loads(index_path.read_text())
    assert index["frames_per_clip"] == 2 and len(index["clips"]) == 2
    for k, entry in enumerate(index["clips"]):
        with np.load(tmp_path / entry["file"]) as clip:
            h, w = entry["height"], entry["width"]
            assert (w, h) in IMAGE_SIZES
            assert FOCAL_RANGE[0] <= entry["fx"] <= FOCAL_RANGE[1]
            assert clip["rgb"].shape == (2, h, w, 3) and clip["rgb"].dtype == np.uint8
            assert clip["depth"].shape == (2, h, w) and clip["depth"].dtype == np.float32
            assert clip["normal"].shape == (2, h, w, 3) and clip["semantic"].shape == (2, h, w)
            np.testing.assert_allclose(clip["K"], [[entry["fx"], 0, entry["cx"]], [0, entry["fy"], entry["cy"]],
                                                   [0, 0, 1]])
            assert clip["pose"].shape == (2, 4, 4)
            np.testing.assert_allclose(np.diff(clip["timestamp"]), entry["stride"] / (
                10.0 if entry["scene"] == "driving" else 30.0))
            if k > 0:
                continue
            reference = make_sequence(entry["scene"], frames=entry["start"] + 1, seed=entry["seed"], width=w,
                                      height=h, fx=entry["fx"], shadows=entry["scene"] == "driving")[entry["start"]]
            np.testing.assert_array_equal(clip["rgb"][0], reference.rgb)
    mtimes = [(tmp_path / e["file"]).stat().st_mtime_ns for e in index["clips"]]
    write_training_shards(tmp_path, n_clips=2, frames_per_clip=2, seed=4, progress=False)  # resumes: nothing to do
    assert [(tmp_path / e["file"]).stat().st_mtime_ns for e in index["clips"]] == mtimes


def test_synth_command_writes_a_kitti_sequence(tmp_path, capsys):
    code = main(["-q", "synth", "--scene", "indoor", "--frames", "2", "--width", "48", "--height", "32",
                 "--fx", "40", "--out", str(tmp_path)])
    assert code == 0
    folder = tmp_path / "sequences" / "00"
    assert sorted(p.name for p in (folder / "image_2").iterdir()) == ["000000.png", "000001.png"]
    assert json.loads((folder / "synthetic.json").read_text())["fx"] == 40.0
    assert main(["synth", "--frames", "0", "--out", str(tmp_path / "x")]) == 2
    assert "at least one frame" in capsys.readouterr().err


def test_synthetic_json_records_the_drive_s_camera_height_and_accepts_folders_written_before(tmp_path):
    from slam_prior.synthetic.driving import CAMERA_HEIGHT

    sequence = make_sequence("driving", frames=1, seed=2, width=64, height=32)
    folder = write_kitti_layout(sequence, tmp_path, progress=False)
    written = json.loads((folder / "synthetic.json").read_text())
    height = written["truth"]["camera_height"]
    assert CAMERA_HEIGHT[0] <= height <= CAMERA_HEIGHT[1]
    assert height == pytest.approx(sequence.trajectory.poses[0, 2, 3], abs=1e-6)  # the road is z = 0, z up
    assert {k: v for k, v in written.items() if k != "truth"} == sequence.config
    assert kitti_writer.synthetic_camera_height(folder) == height
    older = dict(sequence.config)  # a folder written before the truth was recorded: taken, and completed
    (folder / "synthetic.json").write_text(json.dumps(older))
    with pytest.raises(SlamPriorError, match="no camera height recorded"):
        kitti_writer.synthetic_camera_height(folder)
    write_kitti_layout(sequence, tmp_path, progress=False)
    assert json.loads((folder / "synthetic.json").read_text()) == written
    other = make_sequence("driving", frames=1, seed=3, width=64, height=32)
    with pytest.raises(SlamPriorError, match="different synthetic sequence"):
        write_kitti_layout(other, tmp_path, progress=False)
