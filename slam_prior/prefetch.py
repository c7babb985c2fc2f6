"""Frames and their depth predictions made ahead, in a background thread.

While the tracker works on frame n, a worker thread loads the next frames and runs the depth prior on them
(image decoding, OpenCV and torch release the GIL, so both proceed). A prior with a batched form
(`predict_many`, e.g. a network: one forward pass for several images costs less than as many single
ones) is given `batch` frames at a time, with or without prefetching, so that both give the same
predictions. One worker: predictions are made in frame order, so a seeded prior gives the same results
as without prefetching.

`on_demand=True` predicts nothing ahead: each frame comes with a `PendingPrediction` that runs the prior
when the tracker first asks for it (a keyframe; the tracker decides before it needs the depth), so that the
prior runs only on the frames that use it; the worker then only loads frames.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor

from slam_prior.types import DepthPrediction, Frame

Predict = Callable[[Frame], DepthPrediction | None]


class PendingPrediction:
    """A frame's depth prediction, made on the first call and kept; `seconds` is the time it took."""

    def __init__(self, predict: Predict, frame: Frame):
        self._predict, self._frame = predict, frame
        self._value: DepthPrediction | None = None
        self.made = False
        self.seconds = 0.0

    def __call__(self) -> DepthPrediction | None:
        if not self.made:
            start = time.perf_counter()
            self._value = self._predict(self._frame)
            self.seconds = time.perf_counter() - start
            self.made = True
        return self._value


def _load_and_predict(frames: Sequence[Frame], indices: range, predict: Predict | None, batch: int):
    """[(frame, prediction)] for the frames at `indices`, predicted in one batch where the prior can."""
    loaded = [frames[n] for n in indices]
    if predict is None:
        return [(frame, None) for frame in loaded]
    if batch > 1 and hasattr(predict, "predict_many"):
        return list(zip(loaded, predict.predict_many(loaded), strict=True))
    return [(frame, predict(frame)) for frame in loaded]


def frames_with_predictions(frames: Sequence[Frame], predict: Predict | None, prefetch: bool = True,
                            batch: int = 1, on_demand: bool = False,
                            ) -> Iterator[tuple[Frame, DepthPrediction | PendingPrediction | None, float]]:
    """Yield (frame, prediction, seconds the caller waited for them) for every frame in order; with
    `on_demand` the prediction is a PendingPrediction (None without a prior) and the wait only the loading.

    batch: frames loaded and predicted together (by `predict.predict_many` when the prior has it); the
    worker works one batch ahead. prefetch=False loads and predicts in the caller's thread (the wait is
    then the whole time). Closing the generator early (an interrupt, an error) waits for the batch in
    flight and stops the worker.
    """
    if on_demand:
        for frame, _, waited in frames_with_predictions(frames, None, prefetch, batch):
            yield frame, None if predict is None else PendingPrediction(predict, frame), waited
        return
    batch = max(int(batch), 1)
    chunks = [range(start, min(start + batch, len(frames))) for start in range(0, len(frames), batch)]
    if not prefetch:
        for indices in chunks:
            start = time.perf_counter()
            pairs = _load_and_predict(frames, indices, predict, batch)
            waited = time.perf_counter() - start
            for k, (frame, prediction) in enumerate(pairs):
                yield frame, prediction, waited if k == 0 else 0.0
        return
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="prior") as pool:
        pending: Future | None = pool.submit(_load_and_predict, frames, chunks[0], predict, batch) if chunks else None
        for c in range(len(chunks)):
            start = time.perf_counter()
            pairs = pending.result()
            waited = time.perf_counter() - start
            if c + 1 < len(chunks):
                pending = pool.submit(_load_and_predict, frames, chunks[c + 1], predict, batch)
            for k, (frame, prediction) in enumerate(pairs):
                yield frame, prediction, waited if k == 0 else 0.0
