"""The map's keyframe depth from the prior, corrected to the BA depth, and its on-disk store."""

from __future__ import annotations

import os

import numpy as np
import pytest

from slam_prior.geometry.resample import masked_area_resize
from slam_prior.mapping.prior_depth import CorrectedPriorDepths, KeyframePriors, corrected_prior_depth
from slam_prior.types import DepthPrediction

H, W, STRIDE = 48, 64, 8


def slanted_wall() -> np.ndarray:
    """z-depth (H×W m) of a plane seen at an angle: 2 m on the left to 3.5 m on the right."""
    return np.tile(np.linspace(2.0, 3.5, W, dtype=np.float32), (H, 1))


def ba_disparity(depth: np.ndarray) -> np.ndarray:
    inverse, _ = masked_area_resize(1.0 / depth, depth > 0, (W // STRIDE, H // STRIDE))
    return inverse


def test_a_scaled_and_tilted_prior_is_brought_to_the_ba_depth():
    truth = slanted_wall()
    v, u = np.mgrid[0:H, 0:W]
    prior = truth * 1.12 * np.exp(0.04 * (u / W - 0.5))  # a 12 % scale error and a smooth 4 % tilt
    corrected = corrected_prior_depth(prior, None, ba_disparity(truth), None)
    assert np.abs(prior / truth - 1).min() > 0.09
    assert (corrected > 0).all()
    np.testing.assert_allclose(corrected, truth, rtol=0.01)


def test_cells_that_disagree_with_the_ba_and_low_confidence_pixels_are_left_out():
    truth = slanted_wall()
    prior = truth.copy()
    prior[8:16, 16:24] *= 3.0  # a gross error filling one BA cell
    confidence = np.ones((H, W), np.float32)
    confidence[40:, :8] = 0.2  # below half the median
    corrected = corrected_prior_depth(prior, confidence, ba_disparity(truth), None)
    assert (corrected[8:16, 16:24] == 0).all()
    assert (corrected[40:, :8] == 0).all()
    keep = corrected > 0
    assert keep.mean() > 0.9
    np.testing.assert_allclose(corrected[keep], truth[keep], rtol=0.01)


def test_without_overlap_nothing_is_fused():
    truth = slanted_wall()
    none_supported = np.zeros((H // STRIDE, W // STRIDE), bool)
    assert not corrected_prior_depth(truth, None, ba_disparity(truth), none_supported).any()


def test_stored_priors_come_back_at_the_working_resolution():
    truth = slanted_wall()
    full = np.kron(truth, np.ones((2, 2), np.float32))  # the prior at an input twice the working size
    full[:4, :4] = 0.0  # a hole
    store = KeyframePriors((W, H))
    store.put(7, DepthPrediction(depth=full, confidence=np.full(full.shape, 0.8, np.float32)))
    depth, confidence = store.get(7)
    assert depth.shape == (H, W) and confidence.shape == (H, W)
    assert (depth[:2, :2] == 0).all()
    np.testing.assert_allclose(depth[2:, 2:], truth[2:, 2:], rtol=2e-3)  # float16
    assert store.covers([7]) and not store.covers([7, 8]) and not store.covers([])
    ba = type("BaDepths", (), {"disps": ba_disparity(truth)[None], "supported": None})()
    maps = CorrectedPriorDepths(store, [7], ba)
    assert len(maps) == 1
    np.testing.assert_allclose(maps[0][2:, 2:], truth[2:, 2:], rtol=0.01)
    with pytest.raises(TypeError):
        maps[0:1]
    folder = store._store.path
    store.close()
    assert not os.path.exists(folder)


def test_a_prior_whose_detail_disagrees_with_the_ba_gives_way_to_the_ba_depth():
    truth = slanted_wall()
    noise = np.random.default_rng(0).normal(0.0, 0.05, (H // STRIDE, W // STRIDE))  # 5 % per BA cell
    prior = truth * np.exp(np.kron(noise, np.ones((STRIDE, STRIDE))))
    assert corrected_prior_depth(prior, None, ba_disparity(truth), None) is None

    class BaDepths:  # what CorrectedPriorDepths reads of slam.KeyframeDepths
        disps = ba_disparity(truth)[None]
        supported = None

        def __getitem__(self, k):
            return np.full((H, W), 9.0, np.float32)

    store = KeyframePriors((W, H))
    store.put(3, DepthPrediction(depth=prior.astype(np.float32)))
    maps = CorrectedPriorDepths(store, [3], BaDepths())
    assert (maps[0] == 9.0).all() and maps.from_ba == {0}
    store.close()


def test_one_view_suffices_only_when_every_map_is_the_corrected_prior():
    from slam_prior.pipeline import min_observations

    truth = slanted_wall()
    noise = np.random.default_rng(0).normal(0.0, 0.05, (H // STRIDE, W // STRIDE))
    noisy = truth * np.exp(np.kron(noise, np.ones((STRIDE, STRIDE))))
    ba = type("BaDepths", (), {"disps": np.stack([ba_disparity(truth)] * 2), "supported": None})()
    store = KeyframePriors((W, H))
    store.put(1, DepthPrediction(depth=truth * 1.05))
    store.put(2, DepthPrediction(depth=noisy.astype(np.float32)))
    store.put(3, DepthPrediction(depth=truth * 0.97))
    clean = CorrectedPriorDepths(store, [1, 3], ba)
    mixed = CorrectedPriorDepths(store, [1, 2], ba)
    assert clean.from_ba == set() and mixed.from_ba == {1}  # decided before any map is made
    assert min_observations(clean) == 1 and min_observations(mixed) == 2
    assert min_observations(np.stack([truth, truth])) == 2  # the BA depth itself
    store.close()
