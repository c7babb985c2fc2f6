"""Frames and their depth predictions made one frame ahead, in a background thread.

While the tracker works on frame n, a worker thread loads frame n+1 and runs the depth prior on it (image
decoding, OpenCV and torch release the GIL, so both proceed). One worker: predictions are made in frame
order, so a seeded prior gives the same results as without prefetching.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor

from slam_prior.types import DepthPrediction, Frame

Predict = Callable[[Frame], DepthPrediction | None]


def _load_and_predict(frames: Sequence[Frame], n: int, predict: Predict | None):
    frame = frames[n]
    return frame, predict(frame) if predict is not None else None


def frames_with_predictions(frames: Sequence[Frame], predict: Predict | None, prefetch: bool = True
                            ) -> Iterator[tuple[Frame, DepthPrediction | None, float]]:
    """Yield (frame, prediction, seconds the caller waited for them) for every frame in order.

    prefetch=False loads and predicts in the caller's thread (the wait is then the whole time). Closing the
    generator early (an interrupt, an error) waits for the one prediction in flight and stops the worker.
    """
    if not prefetch:
        for n in range(len(frames)):
            start = time.perf_counter()
            frame, prediction = _load_and_predict(frames, n, predict)
            yield frame, prediction, time.perf_counter() - start
        return
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="prior") as pool:
        pending: Future | None = pool.submit(_load_and_predict, frames, 0, predict) if len(frames) else None
        for n in range(len(frames)):
            start = time.perf_counter()
            frame, prediction = pending.result()
            waited = time.perf_counter() - start
            pending = pool.submit(_load_and_predict, frames, n + 1, predict) if n + 1 < len(frames) else None
            yield frame, prediction, waited
