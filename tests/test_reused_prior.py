"""The first rolling-shutter pass's predictions reused by the second: stored and read back, moved onto the
corrected image exactly as predicting on that image would (for a prior that is a function of the scene), and
in a whole run the prior asked at most once a frame with the trajectory unchanged."""

import json

import numpy as np
import pytest

from slam_prior.camera import Pinhole
from slam_prior.datasets import open_dataset
from slam_prior.geometry.rolling_shutter import unroll_frame
from slam_prior.pipeline import PipelineOptions, run_pipeline
from slam_prior.priors import ground_truth_prior
from slam_prior.reused_prior import PredictionStore, RecordingPrior, ReusingPrior
from slam_prior.slam import SlamConfig
from slam_prior.synthetic import make_sequence, write_kitti_layout
from slam_prior.threads import TRACKING_THREADS, torch_threads
from slam_prior.types import DepthPrediction, Frame

CAM = Pinhole(300.0, 300.0, 159.5, 119.5, 320, 240)


def frame(index: int, seed: int) -> Frame:
    rng = np.random.default_rng(seed)
    return Frame(index, 0.1 * index, rng.integers(0, 255, (CAM.height, CAM.width, 3), dtype=np.uint8), CAM,
                 gt_depth=rng.uniform(1.0, 9.0, (CAM.height, CAM.width)).astype(np.float32))


def test_the_store_keeps_depth_exact_and_the_maps_a_run_reads():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 80.0, (8, 10)).astype(np.float32)
    normal = rng.normal(size=(8, 10, 3)).astype(np.float32)
    full = DepthPrediction(depth=depth, normal=normal, confidence=depth / 80, kappa=depth)
    for keeps_normals in (False, True):
        store = PredictionStore(normals=keeps_normals)
        store.put(7, full)
        store.put(9, DepthPrediction(depth=depth))
        back = store.get(7)
        np.testing.assert_array_equal(back.depth, depth)
        np.testing.assert_allclose(back.confidence, depth / 80, rtol=1e-3)  # float16
        assert back.kappa is None and store.get(9).confidence is None and store.get(8) is None
        if keeps_normals:
            np.testing.assert_allclose(back.normal, normal, rtol=1e-3, atol=1e-3)
        else:
            assert back.normal is None
        store.close()
        assert store.get(7) is None


def test_a_reused_prediction_equals_the_prediction_on_the_corrected_frame():
    store = PredictionStore()
    calls = []

    def counted(f):
        calls.append(f.index)
        return ground_truth_prior(f)

    first = RecordingPrior(counted, store)
    captured = [frame(3, 1), frame(4, 2)]
    first(captured[0])
    omegas = {3: np.array([0.5, 2.5, -1.0]), 4: np.array([0.0, 1.0, 0.0])}
    second = ReusingPrior(counted, store, omegas, 0.03)
    corrected = [unroll_frame(f, omegas[f.index], 0.03) for f in captured]
    np.testing.assert_array_equal(second(corrected[0]).depth, ground_truth_prior(corrected[0]).depth)
    assert second(corrected[1]) is not None  # not predicted in the first pass: predicted now, on the corrected frame
    assert calls == [3, 4] and second.fresh == 1
    store.close()


@pytest.fixture(scope="module")
def sequence_dir(tmp_path_factory):
    return write_kitti_layout(make_sequence("driving", frames=10, seed=3), tmp_path_factory.mktemp("synth"),
                              progress=False)


def test_a_rolling_shutter_run_asks_the_prior_once_a_frame_and_tracks_as_before(sequence_dir, tmp_path, monkeypatch):
    import slam_prior.pipeline as pipeline

    asked = []

    def counting_prior(name, **_):
        def predict(f):
            asked.append(f.index)
            return ground_truth_prior(f)
        return predict

    monkeypatch.setattr(pipeline, "make_prior", counting_prior)
    runs = {}
    # "all" tracks on the caller's count: make it the one "keyframes" tracks on
    with torch_threads(TRACKING_THREADS):
        for prior_frames in ("keyframes", "all"):  # "all" predicts every frame in both passes: nothing reused
            asked.clear()
            options = PipelineOptions(prior="gt", slam=SlamConfig(), progress=False, map=False,
                                      rolling_shutter=0.03, prior_frames=prior_frames)
            frames = open_dataset(sequence_dir, kind="kitti", start=2)  # frame indices 2–9 at positions 0–7
            runs[prior_frames] = run_pipeline(frames, options, tmp_path / prior_frames), list(asked)
    (reusing, asked_reusing), (predicting, asked_all) = runs["keyframes"], runs["all"]
    assert len(asked_reusing) == len(set(asked_reusing)) < len(asked_all) == 16
    assert set(asked_reusing) >= set(reusing.summary.result.keyframe_indices.tolist())
    metrics = json.loads((tmp_path / "keyframes" / "metrics.json").read_text())
    assert metrics["speed"]["prior_frames"] == len(asked_reusing)
    # the ground truth moved onto the corrected image is the corrected image's ground truth: the same run
    np.testing.assert_array_equal(reusing.summary.trajectory.poses, predicting.summary.trajectory.poses)
