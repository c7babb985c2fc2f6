"""The whole recipe on a synthetic sequence read back through the KITTI loader: SLAM with a metric
prior, trajectory files, TSDF map, metrics against the ground truth, the live-view recording and an
interrupted run that keeps what it tracked."""

import dataclasses
import json

import numpy as np
import open3d as o3d
import pytest
import yaml

from slam_prior.datasets import open_dataset
from slam_prior.evaluation.reconstruction import reconstruction_metrics
from slam_prior.io.trajectory import read_kitti
from slam_prior.map_size import FULL
from slam_prior.pipeline import PipelineOptions, run_pipeline
from slam_prior.slam import SlamConfig
from slam_prior.synthetic import make_sequence, write_kitti_layout

N_FRAMES = 10


@pytest.fixture(scope="module")
def sequence_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    return write_kitti_layout(make_sequence("driving", frames=N_FRAMES, seed=3),
                              root, progress=False)


def options(**kw):
    return PipelineOptions(prior="gt", slam=SlamConfig(), progress=False, **kw)


def test_pipeline_writes_trajectory_map_metrics_and_recording(sequence_dir, tmp_path):
    frames = open_dataset(sequence_dir, kind="kitti")
    assert frames.gt_mesh_path is not None
    out = tmp_path / "run"
    result = run_pipeline(frames, options(viewer=f"rerun:{tmp_path / 'view.rrd'}"), out)
    est = read_kitti(out / "trajectory_kitti.txt")
    gt = read_kitti(sequence_dir.parent.parent / "poses" / "00.txt")
    assert len(est) == N_FRAMES
    travelled = gt.path_length()
    assert np.linalg.norm(est.positions - gt.positions, axis=1).max() < 0.03 * travelled + 0.05
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["trajectory"]["align"] == "none" and metrics["trajectory"]["scale"] == 1.0
    assert metrics["trajectory"]["ate_rmse"] == pytest.approx(result.metrics["trajectory"]["ate_rmse"])
    # a drive: its keyframes' translation moves pixels by far more than the 0.5 BA px a monocular run needs
    assert metrics["keyframe_parallax_px"] == result.summary.result.stats["keyframe_parallax"] > 0.5
    # the map (the gt prior at the working resolution, corrected to the BA depth) lies near the true surface:
    # measured accuracy 0.091 m, precision 0.90 and recall 0.52 of the seen surface within 2 voxels (0.25 m);
    # the BA depth alone gave 0.37 m, 0.63 and 0.33
    recon = metrics["reconstruction"]
    assert recon["accuracy"] < 0.15 and recon["precision"] > 0.8 and recon["recall"] > 0.4
    mesh = o3d.io.read_triangle_mesh(str(out / "map_mesh.ply"))
    assert len(mesh.triangles) > 1000
    truth = o3d.io.read_triangle_mesh(str(frames.gt_mesh_path))
    assert reconstruction_metrics(mesh, truth, threshold=0.5, n_samples=20_000).precision > 0.9
    assert len(o3d.io.read_point_cloud(str(out / "map_points.ply")).points) > 1000
    assert (out / "plots" / "top_view.png").stat().st_size > 0
    assert (tmp_path / "view.rrd").stat().st_size > 10_000
    config = yaml.safe_load((out / "config.yaml").read_text())
    assert config["prior"] == "gt" and config["map"] is True and config["interrupted"] is False


class InterruptAfter:
    """The frames of a sequence, with Ctrl-C pressed when frame `n` is read."""

    def __init__(self, frames, n):
        self.frames, self.n = frames, n

    def __len__(self):
        return len(self.frames)

    def __getitem__(self, i):
        if i == self.n:
            raise KeyboardInterrupt
        return self.frames[i]


def test_interrupted_run_keeps_what_it_tracked(sequence_dir, tmp_path):
    frames = InterruptAfter(open_dataset(sequence_dir, kind="kitti"), 6)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        run_pipeline(frames, options(map=False), out)
    assert len(read_kitti(out / "trajectory_kitti.txt")) == 6
    assert yaml.safe_load((out / "config.yaml").read_text())["interrupted"] is True
    assert json.loads((out / "metrics.json").read_text())["trajectory"]["n_poses"] == 6


@pytest.mark.parametrize("failure", ["open3d", "empty"])
def test_a_failing_or_empty_map_stage_still_writes_trajectory_and_metrics(sequence_dir, tmp_path, monkeypatch,
                                                                           failure):
    import slam_prior.pipeline as pipeline
    from slam_prior.mapping.tsdf import TSDFMap

    def broken(*args, **kwargs):
        if failure == "open3d":
            raise RuntimeError("[Open3D Error] No block is touched in TSDF volume")
        return TSDFMap(voxel_size=0.1)  # nothing fused

    monkeypatch.setattr(pipeline, "keyframe_map", broken)
    out = tmp_path / "run"
    result = run_pipeline(open_dataset(sequence_dir, kind="kitti"), options(), out)
    assert result.mesh is None and not (out / "map_mesh.ply").exists()
    assert len(read_kitti(out / "trajectory_kitti.txt")) == N_FRAMES
    metrics = json.loads((out / "metrics.json").read_text())
    assert "reconstruction" not in metrics and metrics["speed"]["frames"] == N_FRAMES


class GroundTruthAt:
    """The frames of a sequence with the ground-truth pose kept only at `keep` (as a loader that pairs
    ground truth with frames by timestamp leaves it)."""

    def __init__(self, frames, keep):
        self.frames, self.keep = frames, set(keep)

    def __len__(self):
        return len(self.frames)

    def __getitem__(self, i):
        frame = self.frames[i]
        if i not in self.keep:
            frame.gt_pose = None
        return frame


def test_ground_truth_at_some_frames_is_evaluated_at_those(sequence_dir, tmp_path):
    keep = [1, 2, 4, 5, 7, 9]  # not the first frame: the evaluation is relative to frame 1
    out = tmp_path / "run"
    run_pipeline(GroundTruthAt(open_dataset(sequence_dir, kind="kitti"), keep), options(map=False), out)
    metrics = json.loads((out / "metrics.json").read_text())["trajectory"]
    assert metrics["n_poses"] == len(keep) and metrics["align"] == "none"
    est = read_kitti(out / "trajectory_kitti.txt").poses[keep]
    gt = read_kitti(sequence_dir.parent.parent / "poses" / "00.txt").poses[keep]
    est_rel = np.linalg.inv(est[0]) @ est
    gt_rel = np.linalg.inv(gt[0]) @ gt
    ate = np.sqrt(np.mean(np.sum((est_rel[:, :3, 3] - gt_rel[:, :3, 3]) ** 2, axis=1)))
    assert metrics["ate_rmse"] == pytest.approx(ate, rel=1e-6)


def test_room_map_from_the_corrected_prior_beats_the_ba_depth(tmp_path):
    root = write_kitti_layout(make_sequence("indoor", frames=20, seed=5), tmp_path / "room", progress=False)
    fscore = {}
    for source, triangles in (("prior", FULL), ("ba", 3000)):
        result = run_pipeline(open_dataset(root, kind="kitti"), options(map_depth=source, map_size=triangles),
                              tmp_path / source)
        fscore[source] = result.metrics["reconstruction"]["fscore"]  # of the full mesh
    assert len(o3d.io.read_triangle_mesh(str(tmp_path / "ba" / "map_mesh.ply")).triangles) <= 3000
    # measured F-score at 2 voxels (5 cm) over the seen surface: 0.994 from the prior, 0.928 from the BA depth
    assert fscore["prior"] > 0.98 and fscore["prior"] > fscore["ba"] + 0.05


def test_room_map_from_a_noisy_prior_refined_by_the_multiview_sweep(tmp_path):
    root = write_kitti_layout(make_sequence("indoor", frames=20, seed=5), tmp_path / "room", progress=False)
    fscore = {}
    for source in ("prior", "multiview"):
        result = run_pipeline(open_dataset(root, kind="kitti"),
                              dataclasses.replace(options(map_depth=source), prior="noisy-gt"), tmp_path / source)
        fscore[source] = result.metrics["reconstruction"]["fscore"]
    # measured: 0.734 (every keyframe's prior too noisy: the BA depth), 0.914 refined
    assert fscore["multiview"] > 0.88 and fscore["multiview"] > fscore["prior"] + 0.1


def test_the_live_view_grows_by_each_keyframe_prior_depth(sequence_dir):
    from slam_prior.pipeline import run_slam
    from slam_prior.viz import NullVisualizer

    class KeyframeSpy(NullVisualizer):
        def __init__(self):
            self.keyframes = []

        def log_keyframe_depth(self, index, depth, rgb, intrinsics, T_wc):
            assert depth.shape == rgb.shape[:2] == (intrinsics.height, intrinsics.width)
            self.keyframes.append(index)

    spy = KeyframeSpy()
    summary = run_slam(open_dataset(sequence_dir, kind="kitti"), "gt", SlamConfig(), progress=False, visualizer=spy)
    assert set(summary.result.keyframe_indices) <= set(spy.keyframes)
    assert spy.keyframes == sorted(set(spy.keyframes)) and spy.keyframes[0] == 0


def test_a_rolling_shutter_camera_is_tracked_again_on_frames_corrected_by_the_first_pass(sequence_dir, tmp_path,
                                                                                        monkeypatch):
    import slam_prior.pipeline as pipeline
    from slam_prior.geometry.rolling_shutter import UnrolledFrames

    calls = []
    real_run_slam = pipeline.run_slam

    def spy(frames, *args, **kwargs):
        summary = real_run_slam(frames, *args, **kwargs)
        calls.append((frames, summary))
        return summary

    monkeypatch.setattr(pipeline, "run_slam", spy)
    out = tmp_path / "run"
    result = run_pipeline(open_dataset(sequence_dir, kind="kitti"), options(map=False, rolling_shutter=0.004), out)
    assert len(calls) == 2
    (first_frames, first), (second_frames, second) = calls
    assert isinstance(second_frames, UnrolledFrames) and second_frames.frames is first_frames
    assert second_frames.omegas.shape == (N_FRAMES, 3) and np.abs(second_frames.omegas).max() > 0
    assert result.summary is second
    config = yaml.safe_load((out / "config.yaml").read_text())
    assert config["rolling_shutter"] == 0.004 and config["rolling_shutter_corrected"] is True
    assert result.metrics["trajectory"]["n_poses"] == N_FRAMES


def test_an_interrupted_first_rolling_shutter_pass_keeps_what_it_tracked(sequence_dir, tmp_path):
    frames = InterruptAfter(open_dataset(sequence_dir, kind="kitti"), 6)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        run_pipeline(frames, options(map=False, rolling_shutter=0.004), out)
    assert len(read_kitti(out / "trajectory_kitti.txt")) == 6
    config = yaml.safe_load((out / "config.yaml").read_text())
    assert config["interrupted"] is True and config["rolling_shutter"] == 0.004  # replayed with the correction
    assert config["rolling_shutter_corrected"] is False  # this trajectory is the first pass's
