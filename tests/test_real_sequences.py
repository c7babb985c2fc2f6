"""End to end on the real sequences of ../shared/data/real (skipped without them): KITTI odometry 06 and 01
heads (monocular, grayscale camera 0) and the TUM RGB-D fr1/rpy head (RGB-D with the sensor depth, and
monocular), each with its loader's rolling-shutter readout as `slam-prior run` uses it (TUM fr1: 0.025 s).
Each bound sits above the largest ATE that eval/results/robustness.md measured for the case under changes that
no user would call different (1 or 2 threads, σ = 1 grey-level noise, JPEG 95, the AVX2 kernels), so that it
holds on either kind of CPU; a regression beyond that spread shows. Issue-level targets are tracked in the
benchmarks, not here."""

from __future__ import annotations

import pytest

from slam_prior.datasets import open_dataset
from slam_prior.pipeline import PipelineOptions, run_pipeline

CASES = [  # folder under data/real, loader options, prior, alignment, measured ATE range m, bound m
    ("kitti_odometry_slices/sequences/06", {"kind": "kitti", "camera": 0}, "none", "sim3", "0.093-0.125", 0.2),
    # 3 % of its 51.8 m path is 1.55 m
    ("kitti_odometry_slices/sequences/01", {"kind": "kitti", "camera": 0}, "none", "sim3", "0.69-1.25", 1.6),
    ("tum_fr1_rpy_head", {"kind": "tum", "camera": "fr1"}, "gt", "none", "0.014-0.015", 0.025),
    # two modes, ~0.006 and ~0.021 m: which one a run lands in is decided by rounding (robustness.md)
    ("tum_fr1_rpy_head", {"kind": "tum", "camera": "fr1"}, "none", "sim3", "0.005-0.022", 0.03),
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
