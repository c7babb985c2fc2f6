"""End to end on the project's synthetic driving world with the ground-truth prior."""

import numpy as np

from slam_prior.pipeline import run_slam
from slam_prior.slam import SlamConfig
from slam_prior.synthetic import make_sequence


def test_gt_prior_on_a_short_synthetic_drive():
    """16 frames (15 m at 10 Hz): every position within 1.5 % of the distance driven (+ 2 cm) and headings
    within 0.15° of the truth, without any alignment (measured: 1.05 %, 0.05°)."""
    sequence = make_sequence("driving", frames=16, seed=0, width=640, height=192, threads=1)
    frames = [sequence[i] for i in range(len(sequence))]
    summary = run_slam(frames, "gt", SlamConfig(), progress=False)
    P = np.stack([f.gt_pose for f in frames])
    gt = np.linalg.inv(P[0])[None] @ P
    est = summary.trajectory.poses
    travelled = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1))])
    err = np.linalg.norm(est[:, :3, 3] - gt[:, :3, 3], axis=1)
    assert len(est) == 16 and travelled[-1] > 10
    assert np.all(err[1:] <= 0.015 * travelled[1:] + 0.02), (err / np.maximum(travelled, 1e-9)).max()
    R = np.swapaxes(est[:, :3, :3], 1, 2) @ gt[:, :3, :3]
    angle = np.degrees(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    assert angle.max() < 0.15
    assert summary.result.stats["tracking_lost"] == 0
