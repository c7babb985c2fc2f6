"""The robust weights of the BA and the motion-only fit: Huber and the moving-object gate."""

import torch

from slam_prior.slam.robust import robust_weights


def test_the_gate_drops_what_stands_far_off_its_edge_and_huber_bounds_the_rest():
    r = torch.zeros(1, 100, 2, dtype=torch.float64)
    r[0, :, 0] = 0.5  # the static scene fits to half a pixel
    r[0, :10, 0] = 3.0  # within the gate (4 px): Huber only
    r[0, 90:, 0] = 9.0  # a moving object
    w = torch.ones(1, 100, 2, dtype=torch.float64)
    out = robust_weights(r, w, huber_px=2.0, gate_ratio=4.0, gate_px=4.0)
    assert torch.all(out[0, 90:] == 0)
    assert torch.allclose(out[0, :10], torch.full((10, 2), 2.0 / 3.0, dtype=torch.float64))
    assert torch.all(out[0, 10:90] == 1)
    assert torch.equal(robust_weights(r, w, 2.0, gate_ratio=0.0, gate_px=4.0)[0, 90:],
                       torch.full((10, 2), 2.0 / 9.0, dtype=torch.float64))


def test_a_poor_estimate_raises_the_median_and_keeps_every_pixel():
    r = torch.full((2, 50, 2), 6.0, dtype=torch.float64)  # a first guess off everywhere (edge 0)
    r[1] = 0.2  # edge 1 fits; the gate works per edge
    r[1, 0] = 5.0
    w = torch.ones(2, 50, 2, dtype=torch.float64)
    w[:, 1] = 0.0  # unweighted pixels neither count for the median nor get weight
    out = robust_weights(r, w, 2.0, 4.0, 4.0)
    assert torch.all(out[0, 2:] > 0) and torch.all(out[0, 1] == 0)
    assert torch.all(out[1, 0] == 0) and torch.all(out[1, 2:] == 1)


def test_pixels_weighted_on_one_axis_count_for_the_median():
    r = torch.full((1, 10, 2), 0.1, dtype=torch.float64)
    r[0, 2:, 0] = 30.0  # eight pixels matched along x only, all far out on x
    w = torch.zeros(1, 10, 2, dtype=torch.float64)
    w[0, :2] = 1.0
    w[0, 2:, 0] = 1.0
    out = robust_weights(r, w, 2.0, 4.0, 4.0)
    assert torch.all(out[0, 2:, 0] > 0)  # they are most of the edge: its median, not outliers


def test_only_the_residual_across_the_epipolar_line_is_gated():
    """A wrong depth moves a pixel along its epipolar line (a new keyframe's flat start): that stays in the
    BA to be corrected; the same residual across the line (a moving object) is dropped."""
    r = torch.zeros(1, 100, 2, dtype=torch.float64)
    r[0, :, 0] = 0.3
    r[0, :10, 0] = 9.0  # along x
    epipolar = torch.zeros(1, 100, 2, dtype=torch.float64)
    epipolar[0, :, 0] = 5.0  # a depth change moves the projection along x
    w = torch.ones(1, 100, 2, dtype=torch.float64)
    kept = robust_weights(r, w, 2.0, 4.0, 4.0, epipolar=epipolar)
    assert torch.all(kept[0, :10] > 0)
    epipolar[0, :, :] = torch.tensor([0.0, 5.0], dtype=torch.float64)  # now the line runs along y
    dropped = robust_weights(r, w, 2.0, 4.0, 4.0, epipolar=epipolar)
    assert torch.all(dropped[0, :10] == 0) and torch.all(dropped[0, 10:] == 1)
    # zero baseline (no depth derivative): the whole residual is gated
    assert torch.all(robust_weights(r, w, 2.0, 4.0, 4.0, epipolar=torch.zeros_like(r))[0, :10] == 0)
