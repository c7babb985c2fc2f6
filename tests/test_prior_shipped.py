"""The shipped `tiny-synth` prior: it loads by name, and on synthetic scenes it never saw (seed, camera)
it predicts finite metric depth of the measured accuracy, normals facing the camera, and (on the driving
frame) a confidence that ranks its own errors."""

from __future__ import annotations

import numpy as np
import pytest
from prior_support import one_torch_thread  # noqa: F401

from slam_prior.evaluation.depth import depth_metrics
from slam_prior.prior import DepthPrior
from slam_prior.prior.depth_prior import ASSETS, PRETRAINED
from slam_prior.synthetic import make_sequence


@pytest.fixture(scope="module")
def prior() -> DepthPrior:
    return DepthPrior.from_pretrained("tiny-synth")


@pytest.fixture(scope="module")
def frames():
    driving = make_sequence("driving", frames=1, seed=9101, width=640, height=192, fx=600.0)
    indoor = make_sequence("indoor", frames=1, seed=9102, width=512, height=384, fx=420.0)
    return [driving[0], indoor[0]]


def test_the_shipped_file_is_small_and_named():
    path = ASSETS / PRETRAINED["tiny-synth"]
    assert path.is_file() and path.stat().st_size < 30 * 2**20


# measured on these two frames with the shipped weights (stage 3, 1 refinement iteration, step 2000), bf16
# (fp32): AbsRel 0.275 (0.275) / 0.251 (0.247), δ1 0.616 (0.619) / 0.248 (0.278), median predicted / true depth
# 1.04 / 0.73 — a stand-in model (see slam_prior/assets/models/tiny_synth.md); the bounds sit just outside those
# values so that a worse model fails
EXPECTED = [  # (AbsRel below, δ1 above, median ratio range)
    (0.30, 0.58, (0.95, 1.13)),
    (0.28, 0.22, (0.67, 0.80)),
]


def test_metric_depth_on_unseen_synthetic_scenes(prior, frames):
    for frame, (abs_rel, delta1, (low, high)) in zip(frames, EXPECTED, strict=True):
        pred = prior.infer(frame.rgb, frame.intrinsics)
        assert pred.depth.shape == frame.gt_depth.shape and np.isfinite(pred.depth).all()
        valid = frame.gt_depth > 0
        metrics = depth_metrics(pred.depth, frame.gt_depth, mask=valid)
        assert metrics.abs_rel < abs_rel and metrics.delta1 > delta1, metrics
        median_ratio = np.median(pred.depth[valid]) / np.median(frame.gt_depth[valid])
        assert low < median_ratio < high
        rays = frame.intrinsics.rays()
        assert (np.einsum("hwc,hwc->hw", pred.normal, rays) <= 1e-6).all()


def test_confidence_is_higher_where_the_depth_is_better(prior, frames):
    pred = prior.infer(frames[0].rgb, frames[0].intrinsics)
    gt = frames[0].gt_depth
    valid = gt > 0
    error = np.abs(pred.depth - gt)[valid] / gt[valid]
    confidence = pred.confidence[valid]
    confident = confidence >= np.median(confidence)
    assert np.median(error[confident]) < np.median(error[~confident])
