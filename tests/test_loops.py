"""Loop closure (slam/loops.py) on keyframes of the analytic street: a drifted return to an old keyframe is
verified and corrected by the pose graph, its edges kept for the global BA; a candidate that only the drifted
estimate puts near an old keyframe is rejected; a return beyond the search radius and a look-alike, by appearance;
without a metric scale, a loop closed in Sim3."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from slam_scene import CAMERA, Street, pose

from slam_prior.geometry import lie
from slam_prior.geometry.resample import mean_inverse_depth
from slam_prior.slam.ba import BAOptions
from slam_prior.slam.correspondence import DisFlow, DisFlowOptions
from slam_prior.slam.graph import FactorGraph
from slam_prior.slam.keyframes import KeyframeBuffer
from slam_prior.slam.loops import LoopCloser, LoopOptions, camera_centres

BA_CAMERA = CAMERA.resize(CAMERA.width // 8, CAMERA.height // 8)
FIRST_PASS = 34  # keyframes 1 m apart down the street; then the camera is back near the start


def _world_to_camera(T_wc: np.ndarray) -> torch.Tensor:
    return lie.from_matrix(torch.from_numpy(np.linalg.inv(T_wc)))


def _buffer(second_pass_z: list[float], drift: np.ndarray | list[np.ndarray], metric: bool = True,
            units: float = 1.0) -> FactorGraph:
    """Keyframes at z = 0, 1, … (first pass) and then at `second_pass_z` (truth), the latter placed by the
    estimate with the error T_wc(estimate) = T_wc(truth) · `drift` (one, or one per second-pass keyframe); depths
    exact at the BA resolution. Without
    `metric`, no prior, and the second pass drifted in scale: its depths and positions `units` times the truth."""
    street = Street(seed=4)
    source = DisFlow(DisFlowOptions(preset=0))
    buffer = KeyframeBuffer(BA_CAMERA.height, BA_CAMERA.width)
    truth = [pose(0.2 * np.sin(0.3 * z), float(z)) for z in range(FIRST_PASS)]
    truth += [pose(0.2 * np.sin(0.3 * z), z, yaw=0.02) for z in second_pass_z]
    drifts = drift if isinstance(drift, list) else [drift] * len(second_pass_z)
    for k, T_wc in enumerate(truth):
        rgb, depth = street.render(T_wc, CAMERA)
        inverse, mass = mean_inverse_depth(depth.astype(np.float64), depth > 0, BA_CAMERA.size)
        disps = torch.from_numpy(np.where(mass > 0.5, inverse, 0.02))
        estimate = T_wc @ drifts[k - FIRST_PASS] if k >= FIRST_PASS else T_wc.copy()
        if k >= FIRST_PASS:
            estimate[:3, 3] *= units
            disps = disps / units
        prior = disps if metric else None
        alpha = torch.full_like(disps, 1.0) if metric else None
        buffer.append(k, 0.1 * k, 0, source.features(rgb), _world_to_camera(estimate), disps, prior, alpha)
    graph = FactorGraph(buffer, source, BA_CAMERA.as_tensor())
    graph.truth = np.stack(truth)
    return graph


def _drift(lateral: float, yaw: float) -> np.ndarray:
    return pose(lateral, 0.0, yaw=yaw)


def test_a_drifted_return_is_verified_and_the_pose_graph_closes_the_loop():
    graph = _buffer([0.5, 1.5, 2.5], _drift(0.6, np.radians(1.5)))
    b = graph.buffer
    closer = LoopCloser(graph, LoopOptions(), BAOptions())
    k = b.count - 1
    error_before = np.linalg.norm(camera_centres(b.poses[k:k + 1])[0][0] - graph.truth[k][:3, 3])
    assert error_before > 0.5
    assert closer.check(k)
    (old, new), = closer.summary()["pairs"]
    assert new == k and abs(graph.truth[old][2, 3] - graph.truth[k][2, 3]) <= 1.0  # a truly overlapping keyframe
    error_after = np.linalg.norm(camera_centres(b.poses[k:k + 1])[0][0] - graph.truth[k][:3, 3])
    assert error_after < 0.1 < error_before / 5
    kept = camera_centres(b.poses[: old + 1])[0]  # the keyframes up to the loop's old end stay
    np.testing.assert_allclose(kept, graph.truth[: old + 1, :3, 3], atol=1e-9)
    # the pair's edges wait for the global BA in the retired set, matched under the corrected poses
    assert graph.has_edge(old, k) and graph.has_edge(k, old) and len(graph.active) == 0
    retired = graph.retired
    assert {(int(i), int(j)) for i, j in zip(retired.ii, retired.jj, strict=True)} == {(old, k), (k, old)}
    assert float(retired.weight.mean()) > 0.1
    (before, after), = closer.corrections  # what a live view shows: the keyframes before and after the pose graph
    assert len(before) == len(after) == k + 1 and np.linalg.norm(before[-1] - after[-1]) > 0.5


def test_a_drift_too_large_for_the_estimate_s_seed_is_closed_from_the_same_place_guess():
    graph = _buffer([0.5, 1.5, 2.5], _drift(3.0, np.radians(3.0)))  # within what 65 m of path may drift
    b = graph.buffer
    k = b.count - 1
    assert LoopCloser(graph, LoopOptions(), BAOptions()).check(k)
    error_after = np.linalg.norm(camera_centres(b.poses[k:k + 1])[0][0] - graph.truth[k][:3, 3])
    assert error_after < 0.15


def test_a_heading_drift_within_the_bound_is_closed_and_one_beyond_it_is_refused(caplog):
    bound = 2.0 + LoopOptions().drift_deg * 0.65  # degrees: the estimate's path from the start is about 65 m
    graph = _buffer([0.5, 1.5, 2.5], _drift(0.6, np.radians(bound - 0.4)))
    assert LoopCloser(graph, LoopOptions(), BAOptions()).check(graph.buffer.count - 1)
    graph = _buffer([0.5, 1.5, 2.5], _drift(0.6, np.radians(bound + 0.6)))
    with caplog.at_level("DEBUG", logger="slam_prior.slam.loops"):
        assert not LoopCloser(graph, LoopOptions(), BAOptions()).check(graph.buffer.count - 1)
    assert "a correction of" in caplog.text  # refused by the bound, not by the matches


def test_a_return_that_only_the_estimate_makes_is_rejected():
    # truly 12 m further down the street, believed back at the start: the views do not agree
    graph = _buffer([12.5, 13.5, 14.5], _drift(0.0, 0.0) @ pose(0.0, -12.0))
    b = graph.buffer
    before = b.poses.clone()
    closer = LoopCloser(graph, LoopOptions(), BAOptions())
    assert not closer.check(b.count - 1)
    assert closer.summary()["accepted"] == 0 and closer.summary()["pairs"] == []
    assert closer.summary()["rejected"] >= 1
    torch.testing.assert_close(b.poses, before)


def test_the_last_keyframe_is_looked_at_within_the_wait_after_a_rejected_candidate():
    # keyframe 34 is truly 12 m down the street but believed back at the start: rejected, and the next keyframes
    # wait; keyframe 35, the run's last, is truly back at the start
    graph = _buffer([12.5, 0.5], [pose(0.0, -12.0), _drift(0.6, np.radians(1.5))])
    closer = LoopCloser(graph, LoopOptions(), BAOptions())
    assert not closer.check(FIRST_PASS) and closer.rejected >= 1
    assert not closer.check(FIRST_PASS + 1)  # within the wait
    assert closer.check(FIRST_PASS + 1, last=True)
    (old, new), = closer.summary()["pairs"]
    assert new == FIRST_PASS + 1 and old <= 2
    assert not closer.check(FIRST_PASS + 1, last=True)  # looked at once


def test_without_a_metric_scale_a_loop_found_by_appearance_is_closed_in_sim3():
    # a monocular run whose scale drifted by 1.5× before it came back: the poses cannot find the loop (their
    # distances have no unit), appearance does; the pair's depths measure the scale and the Sim3 graph undoes it
    units = 1.5
    graph = _buffer([0.5, 1.5, 2.5], _drift(0.3, np.radians(1.0)), metric=False, units=units)
    b = graph.buffer
    k = b.count - 1
    truth_disps = b.disps[k].clone() * units
    closer = LoopCloser(graph, LoopOptions(), BAOptions())
    assert not closer.check(k) and closer.rejected == 0  # no image indexed: no geometric search without a scale
    closer = LoopCloser(graph, LoopOptions(), BAOptions())
    _index_images(closer, graph)
    assert closer.check(k)
    (loop,) = closer.loops
    assert loop.scale == pytest.approx(units, rel=0.03)
    for n in range(FIRST_PASS, b.count):  # the whole second pass back in the first's units
        assert np.linalg.norm(camera_centres(b.poses[n:n + 1])[0][0] - graph.truth[n][:3, 3]) < 0.15
    valid = truth_disps > 0.03
    assert float((b.disps[k][valid] / truth_disps[valid]).median()) == pytest.approx(1.0, abs=0.03)


def _index_images(closer: LoopCloser, graph: FactorGraph, images: dict[int, np.ndarray] | None = None) -> None:
    """Give the closer every keyframe's image (rendered at its true pose unless `images` says otherwise)."""
    street = Street(seed=4)
    for k, T_wc in enumerate(graph.truth):
        closer.add_image(k, images[k] if images and k in images else street.render(T_wc, CAMERA)[0])


def test_a_drift_beyond_the_search_radius_is_found_by_appearance():
    graph = _buffer([0.5, 1.5, 2.5], _drift(3.0, np.radians(3.0)))
    b = graph.buffer
    k = b.count - 1
    blind = LoopCloser(graph, LoopOptions(radius=1.0, appearance=False), BAOptions())
    assert not blind.check(k) and blind.rejected == 0  # the poses alone find no candidate
    closer = LoopCloser(graph, LoopOptions(radius=1.0), BAOptions())
    _index_images(closer, graph)
    assert closer.check(k)
    (old, new), = closer.summary()["pairs"]
    assert new == k and abs(graph.truth[old][2, 3] - graph.truth[k][2, 3]) <= 2.0  # views that overlap
    assert np.linalg.norm(camera_centres(b.poses[k:k + 1])[0][0] - graph.truth[k][:3, 3]) < 0.15


def test_a_look_alike_found_by_appearance_is_rejected_by_the_geometry():
    # truly 12 m down the street, but its images are those of the start (a repeated facade): appearance proposes
    # the start; with the default drift bound it is too far to be a candidate, and with a bound loose enough to let
    # it through, the dense matches of the keyframes' own views refuse it
    graph = _buffer([12.5, 13.5, 14.5], _drift(0.0, 0.0))
    b = graph.buffer
    k = b.count - 1
    before = b.poses.clone()
    street = Street(seed=4)
    start = {j: street.render(graph.truth[j - FIRST_PASS + 1], CAMERA)[0] for j in range(FIRST_PASS, b.count)}
    tight = LoopCloser(graph, LoopOptions(), BAOptions())
    _index_images(tight, graph, start)
    assert tight._similar[k][0][1] > 0.9 and not tight._look_alikes(k)  # the same image, 12 m away
    loose = LoopCloser(graph, LoopOptions(drift=0.5), BAOptions())
    _index_images(loose, graph, start)
    assert loose._look_alikes(k)
    assert not loose.check(k) and loose.rejected >= 1
    torch.testing.assert_close(b.poses, before)


def test_the_fits_agreement_is_the_gap_between_where_they_put_the_pixels():
    """A sideways shift of 0.1 m moves pixels at 10 m by fx · 0.01 px; a turn moves a pixel as its ray turns,
    whatever its depth; a turn and a shift together as `reproject` puts the pixels."""
    from slam_prior.geometry.projective import reproject
    from slam_prior.slam.loops import _reprojection_gap

    intrinsics = torch.tensor([200.0, 180.0, 31.5, 23.5], dtype=torch.float64)
    disp = torch.full((48, 64), 0.1, dtype=torch.float64)
    pixels = torch.zeros(48, 64, dtype=torch.bool)
    pixels[10:40, 5:60] = True
    still = lie.from_matrix(torch.eye(4, dtype=torch.float64))
    shifted = torch.eye(4, dtype=torch.float64)
    shifted[0, 3] = 0.1
    assert _reprojection_gap(disp, intrinsics, still, lie.from_matrix(shifted), pixels) == pytest.approx(2.0, rel=1e-9)
    theta = np.radians(0.5)
    turn = torch.eye(4, dtype=torch.float64)
    turn[:3, :3] = torch.tensor([[np.cos(theta), 0, np.sin(theta)], [0, 1, 0], [-np.sin(theta), 0, np.cos(theta)]])
    one = torch.zeros_like(pixels)
    one[23, 31] = True  # the ray (−0.5 / fx, −0.5 / fy, 1)
    x, y = -0.5 / 200.0, -0.5 / 180.0
    z = -np.sin(theta) * x + np.cos(theta)
    moved = np.hypot(200.0 * ((np.cos(theta) * x + np.sin(theta)) / z - x), 180.0 * (y / z - y))
    for depth in (0.1, 0.01):  # 10 m and 100 m
        gap = _reprojection_gap(torch.full_like(disp, depth), intrinsics, still, lie.from_matrix(turn), one)
        assert gap == pytest.approx(moved, rel=1e-9)
    both = turn.clone()
    both[:3, 3] = torch.tensor([0.3, -0.1, 1.2], dtype=torch.float64)
    ramp = 0.05 + 0.002 * torch.arange(64, dtype=torch.float64).expand(48, 64)  # depths 7-20 m
    moving = lie.from_matrix(both)
    rep = reproject(torch.stack([still, moving]), ramp[None].expand(2, -1, -1), intrinsics, torch.tensor([0]),
                    torch.tensor([1]))
    v, u = torch.nonzero(pixels, as_tuple=True)
    start = torch.stack([u, v], -1).double()
    expected = float((rep.coords[0][v, u] - start).norm(dim=-1).median())
    assert _reprojection_gap(ramp, intrinsics, still, moving, pixels) == pytest.approx(expected, rel=1e-9)
    assert np.isnan(_reprojection_gap(disp, intrinsics, still, still, torch.zeros_like(pixels)))
