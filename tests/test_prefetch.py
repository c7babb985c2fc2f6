"""Prefetching the depth prior one frame ahead: same results in the same order, overlap, clean stops."""

from __future__ import annotations

import threading

import pytest

from slam_prior.errors import SlamPriorError
from slam_prior.prefetch import frames_with_predictions


class Recorder:
    """A stand-in prior: records the frames it was asked for; an Event per frame says its call started."""

    def __init__(self, n: int, fail_at: int | None = None) -> None:
        self.calls: list[int] = []
        self.started = [threading.Event() for _ in range(n)]
        self.fail_at = fail_at

    def __call__(self, frame: int) -> str:
        self.calls.append(frame)
        self.started[frame].set()
        if frame == self.fail_at:
            raise SlamPriorError(f"frame {frame}: no depth")
        return f"depth of {frame}"


@pytest.mark.parametrize("prefetch", [True, False])
def test_every_frame_once_in_order_with_its_own_prediction(prefetch):
    prior = Recorder(6)
    out = [(frame, prediction) for frame, prediction, _ in frames_with_predictions(list(range(6)), prior, prefetch)]
    assert out == [(n, f"depth of {n}") for n in range(6)]
    assert prior.calls == list(range(6))


def test_the_next_prediction_runs_while_the_caller_works_on_the_current_frame():
    prior = Recorder(4)
    for frame, _, waited in frames_with_predictions(list(range(4)), prior):
        assert waited >= 0.0
        if frame + 1 < 4:
            assert prior.started[frame + 1].wait(timeout=10.0)  # started without the caller asking
        if frame + 2 < 4:
            assert not prior.started[frame + 2].is_set()  # one ahead, no more


def test_without_a_prior_frames_come_with_none():
    assert [p for _, p, _ in frames_with_predictions(list(range(3)), None)] == [None, None, None]
    assert list(frames_with_predictions([], Recorder(0))) == []


def test_a_prior_error_surfaces_at_its_frame():
    prior = Recorder(5, fail_at=2)
    seen = []
    with pytest.raises(SlamPriorError, match="frame 2"):
        for frame, _, _ in frames_with_predictions(list(range(5)), prior):
            seen.append(frame)
    assert seen == [0, 1]


def test_closing_early_stops_the_worker():
    prior = Recorder(10)
    stream = frames_with_predictions(list(range(10)), prior)
    next(stream)
    next(stream)
    stream.close()
    assert prior.calls == [0, 1, 2]  # the one in flight finished, nothing after it


class BatchRecorder(Recorder):
    """A stand-in network prior: a batched form that records the batches it was given."""

    def __init__(self, n: int) -> None:
        super().__init__(n)
        self.batches: list[list[int]] = []

    def predict_many(self, frames: list[int]) -> list[str]:
        self.batches.append(list(frames))
        for frame in frames:
            self.started[frame].set()
        return [f"batched depth of {frame}" for frame in frames]


@pytest.mark.parametrize("prefetch", [True, False])
def test_a_batched_prior_gets_the_frames_in_batches_and_waits_count_once_a_batch(prefetch):
    prior = BatchRecorder(10)
    out = list(frames_with_predictions(list(range(10)), prior, prefetch, batch=4))
    assert [(frame, prediction) for frame, prediction, _ in out] == [(n, f"batched depth of {n}") for n in range(10)]
    assert prior.batches == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9]] and prior.calls == []
    assert all(waited == 0.0 for frame, _, waited in out if frame % 4)  # the wait is the batch's first frame's


def test_a_prior_without_a_batched_form_is_called_frame_by_frame_and_batch_one_never_batches():
    prior = Recorder(5)
    assert [p for _, p, _ in frames_with_predictions(list(range(5)), prior, batch=4)] == [
        f"depth of {n}" for n in range(5)]
    assert prior.calls == list(range(5))
    batched = BatchRecorder(3)
    list(frames_with_predictions(list(range(3)), batched, batch=1))
    assert batched.batches == [] and batched.calls == [0, 1, 2]


def test_the_worker_works_one_batch_ahead():
    prior = BatchRecorder(12)
    for frame, _, _ in frames_with_predictions(list(range(12)), prior, batch=4):
        if frame == 0:
            assert prior.started[4].wait(timeout=10.0)  # the next batch started without the caller asking
            assert not prior.started[8].is_set()  # one batch ahead, no more


@pytest.mark.parametrize("prefetch", [True, False])
def test_on_demand_predicts_only_the_frames_asked_for_once_each(prefetch):
    prior = Recorder(6)
    asked = {1, 4}
    got = {}
    for frame, pending, _ in frames_with_predictions(list(range(6)), prior, prefetch, batch=4, on_demand=True):
        if frame in asked:
            got[frame] = (pending(), pending())  # the second call returns the kept result
        assert pending.made == (frame in asked)
    assert got == {1: ("depth of 1", "depth of 1"), 4: ("depth of 4", "depth of 4")}
    assert prior.calls == [1, 4]


def test_on_demand_without_a_prior_gives_none():
    assert [p for _, p, _ in frames_with_predictions(list(range(3)), None, on_demand=True)] == [None, None, None]
