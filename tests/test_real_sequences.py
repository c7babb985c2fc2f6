"""End to end on the real sequences of ../shared/data/real (skipped without them): KITTI odometry 06 and 01
heads (monocular, grayscale camera 0) and the TUM RGB-D fr1/rpy head (RGB-D with the sensor depth, and
monocular), each with its loader's rolling-shutter readout as `slam-prior run` uses it (TUM fr1: 0.025 s).
Bounds sit just above what the pipeline measures today (eval/results/slam_real.md), so that a regression
shows; issue-level targets are tracked in the benchmark, not here."""

from __future__ import annotations

import pytest

from slam_prior.datasets import open_dataset
from slam_prior.pipeline import PipelineOptions, run_pipeline

CASES = [  # folder under data/real, loader options, prior, alignment, measured ATE m, bound m
    ("kitti_odometry_slices/sequences/06", {"kind": "kitti", "camera": 0}, "none", "sim3", 0.126, 0.2),
    # 2 % of its 51.8 m path is 1.04 m (eval/results/slam_real.md)
    ("kitti_odometry_slices/sequences/01", {"kind": "kitti", "camera": 0}, "none", "sim3", 0.899, 1.25),
    # the rolling-shutter correction took these from 0.054 and 0.019 m (eval/results/rolling_shutter.md)
    ("tum_fr1_rpy_head", {"kind": "tum", "camera": "fr1"}, "gt", "none", 0.015, 0.025),
    ("tum_fr1_rpy_head", {"kind": "tum", "camera": "fr1"}, "none", "sim3", 0.006, 0.012),
]


@pytest.mark.parametrize(("folder", "options", "prior", "alignment", "measured", "bound"), CASES,
                         ids=[f"{c[0].split('/')[-1]}-{c[2]}" for c in CASES])
def test_real_sequence_end_to_end(shared_dir, tmp_path, folder, options, prior, alignment, measured, bound):
    path = shared_dir / "data" / "real" / folder
    if not path.exists():
        pytest.skip(f"{path} not found")
    frames = open_dataset(path, **options)
    options = PipelineOptions(prior=prior, map=False, progress=False, rolling_shutter=frames.rolling_shutter_readout)
    result = run_pipeline(frames, options, tmp_path / "run")
    trajectory = result.metrics["trajectory"]
    assert trajectory["align"] == alignment
    assert result.summary.result.stats["tracking_lost"] == 0
    assert trajectory["ate_rmse"] < bound, f"ATE {trajectory['ate_rmse']:.3f} m (measured {measured} m)"
    assert (tmp_path / "run" / "metrics.json").is_file()
