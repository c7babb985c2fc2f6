"""Pipeline and `slam-prior run`: the run folder, one trajectory row per input frame, errors."""

import numpy as np
import yaml
from slam_scene import CAMERA, WEAKENING, Street, drive, frames, speeding_up

from slam_prior.cli import main
from slam_prior.io.images import write_rgb
from slam_prior.io.trajectory import read_kitti, read_tum
from slam_prior.pipeline import run_slam
from slam_prior.slam import SlamConfig

SMALL = CAMERA.resize(320, 96)


def test_run_slam_writes_the_run_folder(tmp_path):
    seq = frames(Street(1), drive(8), camera=SMALL)
    summary = run_slam(seq, "gt", SlamConfig(height=96, keyframe_flow=2.0), tmp_path / "run", progress=False)
    kitti = read_kitti(tmp_path / "run" / "trajectory_kitti.txt")
    tum = read_tum(tmp_path / "run" / "trajectory_tum.txt")
    assert len(kitti) == len(tum) == 8
    np.testing.assert_allclose(kitti.poses[0], np.eye(4), atol=1e-9)
    np.testing.assert_allclose(kitti.poses, summary.trajectory.poses, atol=1e-9)
    np.testing.assert_allclose(tum.timestamps, [f.timestamp for f in seq], atol=1e-9)
    np.testing.assert_allclose(tum.poses, summary.trajectory.poses, atol=1e-9)
    config = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    assert config["prior"] == "gt" and config["slam"]["keyframe_flow"] == 2.0
    gt = np.linalg.inv(seq[0].gt_pose) @ seq[-1].gt_pose
    assert np.linalg.norm(kitti.poses[-1][:3, 3] - gt[:3, 3]) < 0.3


def _image_folder(path, n=6):
    path.mkdir()
    for f in frames(Street(2), drive(n), camera=SMALL):
        write_rgb(path / f"{f.index:06d}.png", f.rgb)
    return path


def test_run_command_writes_one_pose_per_frame(tmp_path, capsys):
    folder = _image_folder(tmp_path / "images")
    out = tmp_path / "out"
    code = main(["run", str(folder), "--fx", "185", "--prior", "none", "--out", str(out), "--no-global-ba"])
    assert code == 0
    assert len(read_kitti(out / "trajectory_kitti.txt")) == 6
    assert "frames/s" in capsys.readouterr().out


def test_run_command_gt_prior_without_ground_truth_is_an_input_error(tmp_path, capsys):
    folder = _image_folder(tmp_path / "images", n=2)
    code = main(["run", str(folder), "--fx", "185", "--prior", "gt", "--out", str(tmp_path / "out")])
    assert code == 2
    assert "ground-truth depth" in capsys.readouterr().err
    assert not (tmp_path / "out" / "trajectory_kitti.txt").exists()


def test_run_config_replays_a_run(tmp_path, capsys):
    folder = _image_folder(tmp_path / "images")
    first = tmp_path / "first"
    assert main(["run", str(folder), "--fx", "185", "--stride", "2", "--keyframe-flow", "3", "--no-global-ba",
                 "--no-map", "--no-prefetch", "--precision", "fp32", "--prior-frames", "all", "--prior-size", "112x336",
                 "--out", str(first)]) == 0
    saved = yaml.safe_load((first / "config.yaml").read_text())
    assert saved["dataset"]["fx"] == 185 and saved["dataset"]["stride"] == 2 and saved["prefetch"] is False
    assert saved["precision"] == "fp32" and saved["prior_frames"] == "all" and saved["prior_size"] == [112, 336]
    assert saved["slam"]["keyframe_flow"] == 3 and saved["slam"]["run_global_ba"] is False
    again = tmp_path / "again"
    assert main(["run", "--config", str(first / "config.yaml"), "--out", str(again)]) == 0
    assert yaml.safe_load((again / "config.yaml").read_text()) == saved
    np.testing.assert_array_equal(read_kitti(again / "trajectory_kitti.txt").poses,
                                  read_kitti(first / "trajectory_kitti.txt").poses)
    # options given with --config override the recorded ones, back to their defaults too
    third = tmp_path / "third"
    assert main(["run", "--config", str(first / "config.yaml"), "--keyframe-flow", "5", "--global-ba",
                 "--stride", "1", "--prefetch", "--precision", "auto", "--out", str(third)]) == 0
    changed = yaml.safe_load((third / "config.yaml").read_text())
    assert changed["slam"]["keyframe_flow"] == 5 and changed["slam"]["run_global_ba"] is True
    assert changed["dataset"]["stride"] == 1 and changed["dataset"]["fx"] == 185 and changed["prefetch"] is True
    assert changed["map"] is False and len(read_kitti(third / "trajectory_kitti.txt")) == 6
    assert changed["precision"] == "auto" and changed["prior_frames"] == "all"


def test_the_run_precision_reaches_the_network_prior(tmp_path, monkeypatch):
    import slam_prior.pipeline as pipeline

    asked = {}

    def make_prior(name, **settings):
        asked.update(settings, name=name)
        return None  # monocular: the run goes on without a prior

    monkeypatch.setattr(pipeline, "make_prior", make_prior)
    seq = frames(Street(1), drive(3), camera=SMALL)
    options = pipeline.PipelineOptions(prior="tiny-synth", precision="fp32", prior_size=(308, 532), map=False,
                                       progress=False, slam=SlamConfig(height=96, run_global_ba=False))
    pipeline.run_pipeline(seq, options, tmp_path / "run")
    assert asked["name"] == "tiny-synth" and asked["precision"] == "fp32" and asked["device"] == "cpu"
    assert asked["input_size"] == (308, 532)


def test_run_config_of_an_older_version_replays(tmp_path, capsys):
    folder = _image_folder(tmp_path / "images", n=4)
    old = {"prior": "none", "seed": 0, "frames": 4, "interrupted": False, "map": False,
           "slam": {"keyframe_flow": 3.0, "backend": False, "lie_backend": "pypose"}, "dataset": str(folder)}
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(old))
    out = tmp_path / "replayed"
    assert main(["run", "--config", str(tmp_path / "config.yaml"), "--fx", "185", "--out", str(out)]) == 0
    replayed = yaml.safe_load((out / "config.yaml").read_text())
    assert replayed["slam"]["run_global_ba"] is False and replayed["slam"]["keyframe_flow"] == 3.0
    assert replayed["dataset"]["path"] == str(folder.resolve()) and len(read_kitti(out / "trajectory_kitti.txt")) == 4


def test_run_config_that_is_not_a_run_config_is_an_input_error(tmp_path, capsys):
    bad = tmp_path / "config.yaml"
    bad.write_text("slam: {window_size: 3}\n")
    assert main(["run", "--config", str(bad), "--out", str(tmp_path / "out")]) == 2
    assert "unknown settings ['window_size']" in capsys.readouterr().err
    bad.write_text("prior: gt\n")
    assert main(["run", "--config", str(bad)]) == 2
    assert "not a run config" in capsys.readouterr().err
    bad.write_text("slam: {}\ndataset: [1, 2]\n")
    assert main(["run", "--config", str(bad)]) == 2
    assert "'dataset' section is not a mapping" in capsys.readouterr().err
    assert main(["run", "--fx", "100"]) == 2
    assert "give the sequence PATH" in capsys.readouterr().err


class CountingPrior:
    """The ground-truth depth, counting the frames it is asked for."""

    def __init__(self):
        self.frames = []

    def __call__(self, frame):
        from slam_prior.priors import ground_truth_prior

        self.frames.append(frame.index)
        return ground_truth_prior(frame)


def test_the_prior_runs_only_on_keyframes_and_the_result_is_the_same(tmp_path):
    from slam_prior.threads import TRACKING_THREADS, torch_threads

    seq = frames(Street(1), drive(10), camera=SMALL)
    config = SlamConfig(height=96, keyframe_flow=2.0)
    every, keyframes_only = CountingPrior(), CountingPrior()
    with torch_threads(TRACKING_THREADS):  # "all" tracks on the caller's count: make it the one "keyframes" tracks on
        a = run_slam(seq, every, config, progress=False, prior_frames="all")
        b = run_slam(seq, keyframes_only, config, progress=False, prior_frames="keyframes")
    assert every.frames == list(range(10)) and a.prior_frames == 10
    assert keyframes_only.frames == list(b.result.keyframe_indices) and b.prior_frames == len(keyframes_only.frames)
    assert len(keyframes_only.frames) < 10
    np.testing.assert_array_equal(a.result.keyframe_indices, b.result.keyframe_indices)
    np.testing.assert_array_equal(a.trajectory.poses, b.trajectory.poses)  # a deterministic prior: bit for bit
    assert b.keyframe_priors.indices == set(b.result.keyframe_indices.tolist())  # what the map fuses
    a.keyframe_priors.close()
    b.keyframe_priors.close()


def test_a_frame_made_a_keyframe_after_its_own_step_keeps_its_prior():
    # the speeding-up drive of test_slam_system.py: frames become keyframes when the frame after them fails; the
    # prior asked for on demand then runs for them one step late, and the map still has every keyframe's prior
    # (and the live view shows its depth at its pose, as for any keyframe)
    from slam_prior.viz import NullVisualizer

    class KeyframeSpy(NullVisualizer):
        def __init__(self):
            self.poses = {}

        def log_keyframe_depth(self, index, depth, rgb, intrinsics, T_wc):
            assert index not in self.poses
            self.poses[index] = T_wc

    seq = frames(Street(0), speeding_up(), camera=SMALL)
    config = SlamConfig(**WEAKENING)
    prior, spy = CountingPrior(), KeyframeSpy()
    summary = run_slam(seq, prior, config, progress=False, prior_frames="keyframes", visualizer=spy)
    keyframes = summary.result.keyframe_indices.tolist()
    assert summary.result.stats["promoted"] >= 1
    assert sorted(prior.frames) == keyframes and summary.prior_frames == len(keyframes)
    assert summary.keyframe_priors.indices == set(keyframes)
    summary.keyframe_priors.close()
    assert sorted(spy.poses) == keyframes
    final = summary.result.trajectory.poses  # T_wc of every frame after the global BA
    for index, T_wc in spy.poses.items():
        assert np.linalg.norm(T_wc[:3, 3] - final[index, :3, 3]) < 0.2  # the live pose, not another keyframe's


def test_an_on_demand_prediction_is_not_tracking_time():
    import time

    from slam_prior.priors import ground_truth_prior
    from slam_prior.slam import SlamSystem

    def slow(frame):
        return lambda: (time.sleep(0.3), ground_truth_prior(frame))[1]

    seq = frames(Street(1), drive(2), camera=SMALL)
    system = SlamSystem(SlamConfig(height=96))
    system.track(seq[0], slow(seq[0]))  # the first frame is a keyframe: its prior is made
    assert bool((system.buffer.alpha[0] > 0).any())
    assert system.stats["track_seconds"] < 0.3
