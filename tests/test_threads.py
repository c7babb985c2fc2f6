"""torch's thread count around the kinds of work in a run: the tracking on one thread, the depth prior it asks
for and the final BA on the caller's count, and the caller's count back afterwards."""

import pytest
import torch
from slam_scene import CAMERA, Street, drive, frames

from slam_prior.pipeline import run_slam
from slam_prior.priors import ground_truth_prior
from slam_prior.slam import SlamConfig, SlamSystem
from slam_prior.threads import on_threads, torch_threads


@pytest.fixture
def two_threads():
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    yield
    torch.set_num_threads(before)


def test_the_count_is_set_inside_and_restored_after_even_on_an_error(two_threads):
    with torch_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == 2
    with pytest.raises(ValueError), torch_threads(1):
        raise ValueError
    assert torch.get_num_threads() == 2
    assert on_threads(torch.get_num_threads, 1)() == 1 and torch.get_num_threads() == 2


def test_a_run_tracks_on_one_thread_and_predicts_and_finishes_on_the_callers(two_threads, monkeypatch):
    seen = {"track": set(), "prior": set(), "final BA": set()}
    track, terminate = SlamSystem.track, SlamSystem.terminate

    def spy_terminate(self):
        seen["final BA"].add(torch.get_num_threads())
        return terminate(self)

    def spy_track(self, *args, **kwargs):
        seen["track"].add(torch.get_num_threads())
        return track(self, *args, **kwargs)

    def prior(frame):
        seen["prior"].add(torch.get_num_threads())
        return ground_truth_prior(frame)

    monkeypatch.setattr(SlamSystem, "track", spy_track)
    monkeypatch.setattr(SlamSystem, "terminate", spy_terminate)
    seq = frames(Street(1), drive(6), camera=CAMERA.resize(320, 96))
    run_slam(seq, prior, SlamConfig(height=96, keyframe_flow=2.0), progress=False).keyframe_priors.close()
    assert seen == {"track": {1}, "prior": {2}, "final BA": {2}}
    assert torch.get_num_threads() == 2
