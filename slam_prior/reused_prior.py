"""The depth prior's predictions of a first tracking pass, reused by the second (rolling-shutter) pass.

A rolling-shutter run tracks twice (`pipeline.run_pipeline`): the second pass runs on frames corrected for the
first pass's rotation rates, and most of its keyframes were keyframes of the first pass too. Their predictions
are moved onto the corrected image (`geometry.rolling_shutter.unroll_prediction`: the same warp as the image,
depth in the middle row's frame, normals rotated) instead of being made again, so the prior runs at most once
on a frame; a frame first a keyframe in the second pass is predicted on its corrected image.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from slam_prior.geometry.rolling_shutter import unroll_prediction, unrolling
from slam_prior.prefetch import Predict
from slam_prior.types import DepthPrediction, Frame

FIELDS = ("depth", "normal", "confidence", "kappa")


class PredictionStore:
    """Predictions by frame index in a temporary folder (a long run keeps hundreds: not held in memory); depth
    float32, the other maps float16."""

    def __init__(self) -> None:
        self._folder = tempfile.TemporaryDirectory(prefix="slam_prior_predictions_")
        self.indices: set[int] = set()

    def put(self, frame_index: int, prediction: DepthPrediction) -> None:
        arrays = {name: np.asarray(getattr(prediction, name), np.float32 if name == "depth" else np.float16)
                  for name in FIELDS if getattr(prediction, name) is not None}
        np.savez(self._path(frame_index), **arrays)
        self.indices.add(int(frame_index))

    def get(self, frame_index: int) -> DepthPrediction | None:
        if int(frame_index) not in self.indices:
            return None
        with np.load(self._path(frame_index)) as data:
            return DepthPrediction(**{name: data[name].astype(np.float32) for name in FIELDS if name in data})

    def close(self) -> None:
        self._folder.cleanup()
        self.indices.clear()

    def _path(self, frame_index: int) -> Path:
        return Path(self._folder.name) / f"{int(frame_index)}.npz"


class RecordingPrior:
    """`predict`, keeping every prediction it makes in `store` (the first pass)."""

    def __init__(self, predict: Predict, store: PredictionStore) -> None:
        self.predict, self.store = predict, store

    def __call__(self, frame: Frame) -> DepthPrediction | None:
        prediction = self.predict(frame)
        if prediction is not None:
            self.store.put(frame.index, prediction)
        return prediction


class ReusingPrior:
    """The second pass's prior: a frame in `store` gets its stored prediction unrolled with the frame's rotation
    rate (`omegas`: frame index → camera-frame rad/s) and the row `readout` (s); any other frame is predicted by
    `predict` on the (corrected) frame it is given. `fresh` counts those."""

    def __init__(self, predict: Predict, store: PredictionStore, omegas: dict[int, np.ndarray], readout: float) -> None:
        self.predict, self.store, self.omegas, self.readout = predict, store, omegas, readout
        self.fresh = 0

    def __call__(self, frame: Frame) -> DepthPrediction | None:
        stored = self.store.get(frame.index)
        if stored is None:
            self.fresh += 1
            return self.predict(frame)
        omega = np.asarray(self.omegas[frame.index], dtype=np.float64)
        if not np.any(omega):
            return stored
        return unroll_prediction(stored, unrolling(frame.intrinsics, omega, self.readout))
