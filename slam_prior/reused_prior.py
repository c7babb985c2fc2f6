"""The depth prior's predictions of a first tracking pass, reused by the second (rolling-shutter) pass.

A rolling-shutter run tracks twice (`pipeline.run_pipeline`): the second pass runs on frames corrected for the
first pass's rotation rates, and most of its keyframes were keyframes of the first pass too. Their predictions
are moved onto the corrected image (`geometry.rolling_shutter.unroll_prediction`: the same warp as the image,
depth in the middle row's frame, normals rotated) instead of being made again, so the prior runs at most once
on a frame; a frame first a keyframe in the second pass is predicted on its corrected image.
"""

from __future__ import annotations

import numpy as np

from slam_prior.geometry.rolling_shutter import unroll_prediction, unrolling
from slam_prior.io.npz_folder import NpzFolder
from slam_prior.prefetch import Predict
from slam_prior.types import DepthPrediction, Frame


class PredictionStore:
    """Predictions by frame index on disk (`NpzFolder`): depth float32 and confidence float16, what the tracking and
    the map read; normals float16 only with `normals` (the live view shows them); kappa, which a run does not
    read, is not kept."""

    def __init__(self, normals: bool = False) -> None:
        self.fields = ("depth", "confidence") + (("normal",) if normals else ())
        self._store = NpzFolder("slam_prior_predictions_")

    def put(self, frame_index: int, prediction: DepthPrediction) -> None:
        arrays = {name: np.asarray(getattr(prediction, name), np.float32 if name == "depth" else np.float16)
                  for name in self.fields if getattr(prediction, name) is not None}
        self._store.save(frame_index, **arrays)

    def get(self, frame_index: int) -> DepthPrediction | None:
        if int(frame_index) not in self._store.indices:
            return None
        return DepthPrediction(**{name: values.astype(np.float32)
                                  for name, values in self._store.load(frame_index).items()})

    def close(self) -> None:
        self._store.close()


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
