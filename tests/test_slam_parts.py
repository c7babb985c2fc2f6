"""SLAM parts: DIS correspondences, factor graph edges, priors, filler interpolation, chunked BA."""

import numpy as np
import pytest
import torch
from slam_scene import CAMERA, Street, drive, frames, pose

from slam_prior.errors import SlamPriorError
from slam_prior.geometry import lie
from slam_prior.priors import NoisyGroundTruthPrior, ground_truth_prior, make_prior
from slam_prior.slam.ba import BAOptions, dense_ba
from slam_prior.slam.correspondence import DisFlow
from slam_prior.slam.filler import interpolate
from slam_prior.slam.graph import FactorGraph, pair_chunks, proximity_pairs, temporal_pairs
from slam_prior.slam.keyframes import KeyframeBuffer
from slam_prior.slam.system import KeyframeDepths
from slam_prior.types import Frame


def _texture(h=200, w=700, seed=0):
    import cv2

    rng = np.random.default_rng(seed)
    g = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 2)
    g = (g - g.mean()) / g.std()
    return np.repeat(np.clip(128 + 40 * g, 0, 255).astype(np.uint8)[..., None], 3, axis=2)


GRID = np.stack(np.meshgrid(np.arange(80.0), np.arange(24.0)), -1)


def test_dis_recovers_a_translation_and_rejects_the_border():
    img = _texture()
    a, b = img[:192, :640], img[3:195, 16:656]  # content moves by (-16, -3) working px = (-2, -0.375) BA px
    src = DisFlow()
    target, weight = src.match(src.features(a), src.features(b), GRID)
    good = weight.min(-1) > 0.05
    assert good.mean() > 0.5
    np.testing.assert_allclose(np.median((target - GRID)[good], axis=0), [-2.0, -0.375], atol=0.02)
    assert np.all(weight[:, 0] == 0) and np.all(weight[0] == 0)  # sources on the image edge
    assert np.all(weight[:, 1] == 0)  # targets land within a BA pixel of the left edge


def test_the_induced_seed_lets_dis_follow_a_large_motion():
    img = _texture(w=1000)
    a, b = img[:192, :640], img[:192, 240:880]  # 240 px = 30 BA px
    src = DisFlow()
    fa, fb = src.features(a), src.features(b)
    seed = GRID + np.array([-29.0, 0.0])
    target, weight = src.match(fa, fb, seed)
    good = weight.min(-1) > 0.05
    assert good.mean() > 0.2
    np.testing.assert_allclose(np.median((target - GRID)[good], axis=0), [-30.0, 0.0], atol=0.05)
    unseeded, w0 = src.match(fa, fb, GRID)
    ok = w0.min(-1) > 0.05
    assert not ok.any() or abs(np.median((unseeded - GRID)[ok][:, 0]) + 30) > 1.0


def test_both_directions_at_once_match_separate_calls():
    img = _texture()
    a, b = img[:192, :640], img[2:194, 8:648]
    src = DisFlow()
    fa, fb = src.features(a), src.features(b)
    t_ab, w_ab, t_ba, w_ba = src.match_both(fa, fb, GRID, GRID)
    good = (w_ab.min(-1) > 0.05)
    np.testing.assert_allclose(np.median((t_ab - GRID)[good], axis=0), [-1.0, -0.25], atol=0.02)
    good = (w_ba.min(-1) > 0.05)
    np.testing.assert_allclose(np.median((t_ba - GRID)[good], axis=0), [1.0, 0.25], atol=0.02)


def test_flat_images_have_no_texture_and_no_weight():
    src = DisFlow()
    flat = src.features(np.full((192, 640, 3), 128, np.uint8))
    assert src.texture(flat) == 0.0
    _, weight = src.match(flat, flat, GRID)
    assert weight.max() == 0.0


def _buffer_with_poses(n):
    b = KeyframeBuffer(24, 80, capacity=2)
    src = DisFlow()
    street = Street(0)
    for i in range(n):
        T = pose(0.0, 0.8 * i)
        rgb, _ = street.render(T)
        Tcw = lie.from_matrix(torch.from_numpy(np.linalg.inv(T)))
        b.append(i, 0.1 * i, 0, src.features(rgb), Tcw, torch.full((24, 80), 0.1, dtype=torch.float64))
    return b, src


def test_temporal_and_proximity_edges_with_duplicate_suppression():
    assert temporal_pairs(5, 0, 2) == [(3, 5), (5, 3), (4, 5), (5, 4)]
    assert temporal_pairs(1, 1, 2) == []
    b, _ = _buffer_with_poses(8)
    intr = torch.tensor(CAMERA.resize(80, 24).as_tuple(), dtype=torch.float64)
    pairs = proximity_pairs(b, intr, [7], [0, 1, 2, 3, 4], max_distance=1e9, max_pairs=3, suppression=1,
                            existing=set())
    # closest first (4, then 2 because 3 is suppressed by 4, then 0), both directions
    assert pairs == [(7, 4), (4, 7), (7, 2), (2, 7), (7, 0), (0, 7)]
    assert proximity_pairs(b, intr, [7], [0, 1], max_distance=0.1, max_pairs=3, suppression=1,
                           existing=set()) == []


def test_factor_graph_adds_each_edge_once_and_retires_old_ones():
    b, src = _buffer_with_poses(5)
    intr = torch.tensor(CAMERA.resize(80, 24).as_tuple(), dtype=torch.float64)
    g = FactorGraph(b, src, intr)
    g.add([(0, 1), (1, 0), (1, 2), (0, 1), (2, 2)])
    assert sorted(zip(g.active.ii.tolist(), g.active.jj.tolist(), strict=True)) == [(0, 1), (1, 0), (1, 2)]
    g.add([(0, 1)])
    assert len(g.active) == 3
    g.retire(before=1)
    assert len(g.active) == 1 and len(g.retired) == 2
    g.add([(1, 0)])  # retired edges count as existing
    assert len(g.active) == 1
    assert len(g.edges_within(keep_retired_from=0)) == 3 and len(g.edges_within(keep_retired_from=1)) == 1
    g.reactivate()
    assert len(g.active) == 3 and len(g.retired) == 0


def test_matched_pixels_of_each_keyframe_come_from_its_active_and_retired_edges():
    b, src = _buffer_with_poses(4)
    intr = torch.tensor(CAMERA.resize(80, 24).as_tuple(), dtype=torch.float64)
    g = FactorGraph(b, src, intr)
    g.add([(0, 1), (1, 2), (2, 1)])
    g.active.weight[:] = 0.0
    g.active.weight[0, 3, 4] = 1.0  # edge 0 -> 1 matches pixel (3, 4) of keyframe 0
    g.active.weight[1, 5, 6] = 1.0  # 1 -> 2: (5, 6) of keyframe 1
    g.active.weight[2, 7, 8] = 1.0  # 2 -> 1: (7, 8) of keyframe 2, but one axis too weak
    g.active.weight[2, 7, 8, 1] = 0.01
    g.retire(before=1)  # 0 -> 1 retired
    matched = g.matched(4, threshold=0.05)
    assert matched.shape == (4, 24, 80)
    assert [tuple(np.argwhere(m).ravel()) for m in matched] == [(3, 4), (5, 6), (), ()]
    assert g.matched(1, threshold=0.05).sum() == 1  # keyframe 0 alone: its retired edge's pixel


def test_chunked_matching_equals_matching_all_edges_at_once():
    b, src = _buffer_with_poses(6)
    intr = torch.tensor(CAMERA.resize(80, 24).as_tuple(), dtype=torch.float64)
    pairs = [(i, j) for i in range(6) for j in range(6) if i != j]
    whole, chunked = FactorGraph(b, src, intr), FactorGraph(b, src, intr)
    whole.add(pairs)
    chunked.add(pairs, chunk=4)
    assert chunked.active.target.dtype == torch.float32
    by_pair = {(i, j): e for e, (i, j) in enumerate(zip(chunked.active.ii.tolist(), chunked.active.jj.tolist(),
                                                         strict=True))}
    order = torch.tensor([by_pair[(i, j)] for i, j in zip(whole.active.ii.tolist(), whole.active.jj.tolist(),
                                                           strict=True)])
    assert torch.equal(chunked.active.target[order], whole.active.target)
    assert torch.equal(chunked.active.weight[order], whole.active.weight)
    chunked.refresh(torch.ones(len(pairs), dtype=torch.bool), chunk=3)
    assert torch.equal(chunked.active.target[order], whole.active.target)


def test_pair_chunks_cover_every_edge_once_and_keep_reverse_edges_together():
    ii = torch.tensor([0, 1, 2, 1, 3, 2, 0, 4, 4])
    jj = torch.tensor([1, 0, 1, 2, 2, 3, 4, 0, 3])
    chunks = pair_chunks(ii, jj, chunk=2)
    assert sorted(torch.cat(chunks).tolist()) == list(range(len(ii)))
    for c in chunks:
        inside = set(zip(ii[c].tolist(), jj[c].tolist(), strict=True))
        assert all((j, i) in inside for i, j in inside if (j, i) in set(zip(ii.tolist(), jj.tolist(), strict=True)))
    assert [c.tolist() for c in pair_chunks(ii[:2], jj[:2], chunk=4)] == [[0, 1]]  # small sets keep their order


def test_keyframe_depths_are_made_on_access_from_the_ba_inverse_depths():
    disps = np.stack([np.full((3, 4), 0.5, np.float32), np.full((3, 4), 1e-6, np.float32)])
    disps[0, 0, 0] = 0.25
    depths = KeyframeDepths(disps, size=(8, 6), min_disp=1e-4)
    assert len(depths) == 2 and depths.shape == (2, 6, 8)
    first = depths[0]
    assert first.shape == (6, 8) and first.dtype == np.float32
    assert first[-1, -1] == pytest.approx(2.0) and first[0, 0] == pytest.approx(4.0)
    assert np.all(depths[1] == 0)  # below min_disp: invalid
    assert np.array_equal(np.asarray(depths)[0], first)
    supported = np.ones((2, 3, 4), bool)
    supported[0, :, 2:] = False  # nothing measured the right half (e.g. the sky): not a depth for the map
    masked = KeyframeDepths(disps, size=(8, 6), min_disp=1e-4, supported=supported)[0]
    assert np.all(masked[:, 5:] == 0) and np.array_equal(masked[:, :3], first[:, :3])


def test_interpolation_is_halfway_along_the_geodesic():
    A = lie.identity(1)[0]
    xi = torch.tensor([0.4, -0.2, 1.0, 0.0, 0.3, 0.0], dtype=torch.float64)
    B = lie.exp(xi)
    mid = interpolate(A, B, 0.5)
    np.testing.assert_allclose(lie.log(mid).numpy(), 0.5 * xi.numpy(), atol=1e-10)
    np.testing.assert_allclose(interpolate(A, B, 1.0).numpy(), B.numpy(), atol=1e-10)


def _frame(index, depth):
    return Frame(index=index, timestamp=0.1 * index, rgb=np.zeros((*depth.shape, 3), np.uint8),
                 intrinsics=CAMERA.resize(depth.shape[1], depth.shape[0]), gt_depth=depth)


def test_noisy_ground_truth_has_the_stated_error_structure():
    depth = np.full((96, 320), 10.0, np.float32)
    depth[:10] = 0  # invalid ground truth stays invalid
    prior = NoisyGroundTruthPrior(seed=3)
    a, b = prior(_frame(0, depth)).depth, prior(_frame(0, depth)).depth
    np.testing.assert_array_equal(a, b)  # seeded by (seed, frame index)
    assert np.all(a[:10] == 0)
    valid = depth > 0
    holes = (a == 0) & valid
    assert 0.03 < holes.mean() / valid.mean() < 0.07
    scales = [np.median(prior(_frame(i, depth)).depth[valid & (prior(_frame(i, depth)).depth > 0)]) / 10
              for i in range(40)]
    assert 0.02 < np.std(np.log(scales)) < 0.12  # about 5 % plus the field's share
    ratio = a[valid & (a > 0)] / 10.0
    rel = np.log(ratio) - np.median(np.log(ratio))
    assert 0.06 < np.std(rel[np.abs(rel) < 0.5]) < 0.14  # the smooth 10 % field
    assert (np.abs(rel) > np.log(1.8)).mean() > 0.001  # gross outliers


def test_gt_prior_needs_ground_truth_and_unknown_names_fail_loudly():
    frame = Frame(index=0, timestamp=0.0, rgb=np.zeros((4, 4, 3), np.uint8), intrinsics=CAMERA.resize(4, 4))
    with pytest.raises(SlamPriorError, match="ground-truth depth"):
        ground_truth_prior(frame)
    assert make_prior("none") is None
    with pytest.raises(SlamPriorError):
        make_prior("/no/such/checkpoint.pth")


def test_chunked_ba_equals_one_chunk():
    seq = frames(Street(0), drive(3))
    g = torch.Generator().manual_seed(0)
    poses = lie.from_matrix(torch.from_numpy(np.linalg.inv(np.stack([f.gt_pose for f in seq]))))
    disps = 0.05 + 0.1 * torch.rand(3, 6, 10, generator=g, dtype=torch.float64)
    ii, jj = torch.tensor([0, 1, 1, 2, 0]), torch.tensor([1, 0, 2, 1, 2])
    target = 40 * torch.rand(5, 6, 10, 2, generator=g, dtype=torch.float64)
    weight = torch.rand(5, 6, 10, 2, generator=g, dtype=torch.float64)
    intr = torch.tensor([20.0, 20.0, 4.5, 2.5], dtype=torch.float64)
    fixed = torch.tensor([True, False, False])
    one = dense_ba(poses, disps, intr, ii, jj, target, weight, fixed, options=BAOptions(iterations=2))
    many = dense_ba(poses, disps, intr, ii, jj, target, weight, fixed, options=BAOptions(iterations=2, edge_chunk=1))
    np.testing.assert_allclose(one[0].numpy(), many[0].numpy(), atol=1e-10)
    np.testing.assert_allclose(one[1].numpy(), many[1].numpy(), atol=1e-10)
