"""The eval/ drivers: KITTI table from per-sequence runs (the run command replaced), depth benchmark plumbing."""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from planar_drive import planar_drive as drive

from slam_prior.camera import Pinhole
from slam_prior.evaluation.kitti import kitti_metric, kitti_metric_pooled
from slam_prior.io.trajectory import write_kitti
from slam_prior.types import DepthPrediction, Frame

EVAL = Path(__file__).resolve().parents[1] / "eval"


def load_script(name: str):
    spec = importlib.util.spec_from_file_location(name, EVAL / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while the script runs
    spec.loader.exec_module(module)
    return module


def test_kitti_driver_runs_each_sequence_and_writes_the_table(tmp_path, monkeypatch):
    driver = load_script("kitti_odometry")
    root, out = tmp_path / "kitti", tmp_path / "runs"
    truth = {"00": drive(600, 1.0, 0.002), "01": drive(900, 1.2, -0.001)}
    estimates = {"00": drive(600, 1.03, 0.0021), "01": drive(900, 1.17, -0.001)}
    for sequence, gt in truth.items():
        write_kitti(root / "poses" / f"{sequence}.txt", gt)
    calls = []

    def fake_pipeline(root_, sequence, prior, run_dir):  # stands in for `slam-prior run`: writes its estimate
        calls.append(driver.pipeline_command(root_, sequence, prior, run_dir))
        write_kitti(run_dir / "trajectory_kitti.txt", estimates[sequence])

    monkeypatch.setattr(driver, "run_pipeline", fake_pipeline)
    table = tmp_path / "table.md"
    argv = [str(root), "--prior", "tiny", "--out", str(out), "--sequences", "00", "01", "--table", str(table)]
    assert driver.main(argv) == 0
    assert [c[c.index("run") :][:2] for c in calls] == [["run", str(root / "sequences" / s)] for s in ("00", "01")]
    assert all(c[-6:-2] == ["--dataset", "kitti", "--prior", "tiny"] for c in calls)
    text = table.read_text()
    for sequence in truth:
        r = kitti_metric(truth[sequence], estimates[sequence])
        assert f"| {sequence} | {r.t_rel:.2f} | {r.r_rel:.2f} | {r.n_segments} |" in text
    pooled = kitti_metric_pooled([(truth[s], estimates[s]) for s in truth])
    assert f"| mean | {pooled.t_rel:.2f} | {pooled.r_rel:.2f} | {pooled.n_segments} |" in text
    assert "eval/kitti_odometry.py" in text and "Machine:" in text
    calls.clear()
    assert driver.main([*argv, "--reuse"]) == 0 and calls == []  # existing trajectories are not rerun


def test_kitti_driver_without_ground_truth_fails_cleanly(tmp_path, capsys):
    driver = load_script("kitti_odometry")
    write_kitti(tmp_path / "runs" / "11" / "trajectory_kitti.txt", drive(10, 1.0, 0.0))
    argv = [str(tmp_path), "--prior", "p", "--out", str(tmp_path / "runs"), "--sequences", "11", "--reuse"]
    assert driver.main([*argv, "--table", str(tmp_path / "t.md")]) == 2
    assert "no ground truth for sequence 11" in capsys.readouterr().err


class ScaledDepthPrior:
    """A test prior that reads the depth coded in the image (red channel / 10 m) and returns it 10 % too far,
    with normals tilted by 10° from the camera-facing ground truth."""

    def infer(self, rgb, intrinsics):
        depth = rgb[..., 0].astype(np.float32) / 10 * 1.1
        tilt = np.radians(10.0)
        normal = np.broadcast_to(np.array([0.0, np.sin(tilt), -np.cos(tilt)], np.float32), rgb.shape).copy()
        return DepthPrediction(depth=depth, normal=normal)


def coded_frame(index: int, rng) -> Frame:
    red = rng.integers(10, 250, size=(24, 32), dtype=np.uint8)
    rgb = np.stack([red, red, red], axis=-1)
    normal = np.zeros((24, 32, 3), np.float32)
    normal[..., 2] = -1.0
    return Frame(
        index,
        float(index),
        rgb,
        Pinhole(30.0, 30.0, 16.0, 12.0, 32, 24),
        gt_depth=red.astype(np.float32) / 10,
        gt_normal=normal,
    )


def test_depth_benchmark_plumbing():
    driver = load_script("depth_benchmark")
    rng = np.random.default_rng(0)
    results = driver.benchmark(ScaledDepthPrior(), [coded_frame(i, rng) for i in range(3)], crop=None, max_depth=None)
    assert results["n_images"] == 3
    assert results["metric"]["abs_rel"] == pytest.approx(0.1, rel=1e-5)
    assert results["metric"]["delta1"] == 1.0
    assert results["affine_invariant"]["abs_rel"] == pytest.approx(0.0, abs=1e-5)
    assert results["normal"]["mean"] == pytest.approx(10.0, rel=1e-4) and results["normal"]["a1"] == 100.0
    text = driver.markdown_tables(results)
    assert "| metric | 0.1000 |" in text and "| prior | 10.00 |" in text


def test_real_frames_are_read_with_their_annotations(shared_dir):
    driver = load_script("depth_benchmark")
    root = shared_dir / "data" / "real"
    if not (root / "kitti_demo" / "test_annotations.json").is_file():
        pytest.skip(f"real demo frames not found in {root}")
    kitti = driver.real_frames(root, "kitti")
    nyu = driver.real_frames(root, "nyu")
    assert len(kitti) == len(nyu) == 3
    assert kitti[0].intrinsics.fx == pytest.approx(707.0493) and kitti[0].size == (1242, 375)
    assert nyu[0].intrinsics.cy == pytest.approx(253.73617) and nyu[0].size == (640, 480)
    for frame in kitti:  # README: 18–21 % valid, 5.1–84.9 m
        valid = frame.gt_depth > 0
        assert 0.17 < valid.mean() < 0.22 and 5.0 < frame.gt_depth[valid].min() and frame.gt_depth.max() < 85.0
    for frame in nyu:  # README: 67–75 % valid, 0.71–8.27 m
        valid = frame.gt_depth > 0
        assert 0.66 < valid.mean() < 0.76 and 0.7 < frame.gt_depth[valid].min() and frame.gt_depth.max() < 8.3


def test_depth_benchmark_command_on_real_frames(shared_dir, tmp_path, monkeypatch):
    driver = load_script("depth_benchmark")
    if not (shared_dir / "data" / "real" / "nyu_demo" / "test_annotations.json").is_file():
        pytest.skip("real demo frames not found")
    monkeypatch.setattr(driver, "load_prior", lambda pretrained, checkpoint: ScaledDepthPrior())
    out, js = tmp_path / "depth.md", tmp_path / "depth.json"
    argv = ["--pretrained", "test", "--real", "nyu", "--real-root", str(shared_dir / "data" / "real"), "--limit", "2"]
    assert driver.main([*argv, "--out", str(out), "--json", str(js)]) == 0
    results = json.loads(js.read_text())
    assert results["n_images"] == 2 and results["crop"] == "eigen" and results["max_depth"] == 10.0
    assert results["normal"] is None  # the real frames have no ground-truth normals
    assert "| affine_invariant |" in out.read_text() and "--real nyu" in out.read_text()


def test_structure_probe_scores_the_truth_based_references_as_their_definitions_say(tmp_path):
    from test_train_data import write_fake_shards

    probe = load_script("structure_probe")
    shards = tmp_path / "shards"
    shards.mkdir()
    write_fake_shards(shards, frames=2, clips=3)
    out = tmp_path / "structure.md"
    assert probe.main(["--shards", str(shards), "--val-clips", "1", "--images", "2", "--out", str(out)]) == 0
    rows = {line.split(" | ")[0].strip("| "): [float(v) for v in line.strip(" |").split(" | ")[1:]]
            for line in out.read_text().splitlines() if line.startswith("| ") and "---" not in line
            and not line.startswith("| prediction")}
    assert set(rows) >= {"tiny-synth", "truth", "truth × 2", "constant (median)"}
    silog_train, rpnl_train, vnl_train, _, silog_val, rpnl_val, vnl_val, _ = rows["truth"]
    assert max(silog_train, rpnl_train, vnl_train, silog_val, rpnl_val, vnl_val) < 1e-3
    # ×2: SILog = ln 2 · sqrt(1 − λ) with the variance focus λ = 0.15; RPNL and VNL are scale-invariant
    assert rows["truth × 2"][0] == pytest.approx(np.log(2) * np.sqrt(0.85), abs=2e-3)
    assert rows["truth × 2"][1] < 1e-3 and rows["truth × 2"][2] < 1e-3
    assert rows["constant (median)"][1] == pytest.approx(1.0, abs=1e-3)  # no structure in any box


class _Frames(list):
    rolling_shutter_readout = 0.025  # a loader attribute the wrapper must pass through


def test_robustness_perturbations_are_small_deterministic_and_keep_the_sequence():
    robustness = load_script("bench_robustness")
    import cv2

    rng = np.random.default_rng(0)
    camera = Pinhole(100.0, 100.0, 31.5, 23.5, 64, 48)
    smooth = [cv2.resize(rng.uniform(20, 235, (6, 8, 3)).astype(np.float32), (64, 48), interpolation=cv2.INTER_CUBIC)
              for _ in range(2)]  # a texture like a photograph's, not per-pixel noise (which JPEG cannot keep)
    base = _Frames(Frame(index=i, timestamp=0.1 * i, rgb=np.clip(smooth[i], 0, 255).astype(np.uint8),
                         intrinsics=camera) for i in range(2))
    noisy = robustness.PerturbedFrames(base, "noise", seed=3)
    jpeg = robustness.PerturbedFrames(base, "jpeg")
    assert len(noisy) == 2 and noisy.rolling_shutter_readout == 0.025
    change = noisy[1].rgb.astype(int) - base[1].rgb
    assert np.abs(change).max() <= 6 and 0.8 < change.std() < 1.2  # σ = 1 grey level, rounded and clipped
    np.testing.assert_array_equal(noisy[1].rgb, robustness.PerturbedFrames(base, "noise", seed=3)[1].rgb)
    assert not np.array_equal(noisy[1].rgb, robustness.PerturbedFrames(base, "noise", seed=4)[1].rgb)
    assert jpeg[0].rgb.shape == base[0].rgb.shape and jpeg[0].index == 0 and jpeg[0].intrinsics == camera
    assert 0 < np.abs(jpeg[0].rgb.astype(int) - base[0].rgb).mean() < 3  # quality 95: a grey level or so


def test_robustness_settings_change_nested_options_and_refuse_unknown_names():
    robustness = load_script("bench_robustness")
    from slam_prior.slam import SlamConfig

    config = robustness.with_settings(SlamConfig(), ["global_ba.iterations=(8, 8)", "flow_preset='fast'",
                                                     "keyframe_flow=2.0"])
    assert config.global_ba.iterations == (8, 8) and config.flow_preset == "fast" and config.keyframe_flow == 2.0
    assert config.frontend == SlamConfig().frontend and SlamConfig().global_ba.iterations == (3, 3)
    with pytest.raises(SystemExit, match="BackendOptions has no setting 'iteration'"):
        robustness.with_settings(SlamConfig(), ["global_ba.iteration=(8, 8)"])


def test_the_kitti_camera_height_from_lidar_is_the_one_kitti_states(shared_dir, tmp_path):
    lidar = load_script("kitti_camera_height")
    from slam_prior.datasets.kitti_odometry import KITTI_CAMERA_HEIGHT

    results = tmp_path / "heights.md"
    assert lidar.main(["--real-root", str(shared_dir / "data" / "real"), "--results", str(results)]) == 0
    rows = [line.split("|") for line in results.read_text().splitlines() if line.startswith("| 0000000")]
    heights = [float(row[4]) for row in rows]
    assert len(heights) == 3 and all(abs(h / KITTI_CAMERA_HEIGHT - 1) < 0.02 for h in heights)


def test_a_plane_fit_recovers_a_tilted_plane_and_refuses_a_wall():
    lidar = load_script("kitti_camera_height")
    rng = np.random.default_rng(1)
    x, z = rng.uniform(-5, 5, 2000), rng.uniform(3, 20, 2000)
    tilt = np.radians(2.0)  # the road rises ahead: n = (0, cos, sin), n·X = 1.6
    road = np.stack([x, (1.6 - z * np.sin(tilt)) / np.cos(tilt), z], 1) + rng.normal(0, 0.01, (2000, 3))
    clutter = np.stack([rng.uniform(-5, 5, 500), rng.uniform(-2, 1.4, 500), rng.uniform(3, 20, 500)], 1)
    points = np.concatenate([road, clutter])
    inliers = lidar.road_plane(points, 0.05)
    assert inliers[:2000].mean() > 0.95 and inliers[2000:].mean() < 0.1
    normal, height = lidar.least_squares_plane(points[inliers])
    assert abs(height - 1.6) < 0.01 and abs(np.degrees(np.arcsin(normal[2])) - 2.0) < 0.1
    wall = np.stack([np.full(1000, 2.0), rng.uniform(-2, 1.5, 1000), rng.uniform(3, 20, 1000)], 1)
    assert lidar.road_plane(wall, 0.05) is None
