"""Building blocks of the depth-normal network against hand-computed values."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch
import torch.nn.functional as F
from prior_support import one_torch_thread  # noqa: F401

from slam_prior.prior import build_model
from slam_prior.prior.config import CONFIGS, ModelConfig
from slam_prior.prior.reassemble import NearestThreeAndHalf
from slam_prior.prior.state import (
    clamp_depth,
    depth_from_state,
    depth_to_state,
    initial_depth_state,
    log_depth_bins,
    normalize_normal_kappa,
)
from slam_prior.prior.update import ConvGRU, convex_upsample
from slam_prior.prior.vit import VisionTransformer


def test_convex_upsampling_with_uniform_mask_is_zero_padded_box_filter():
    state = torch.randn(1, 6, 5, 7, dtype=torch.float64)
    up = convex_upsample(state, torch.zeros(1, 144, 5, 7, dtype=torch.float64))
    box = F.avg_pool2d(state, 3, stride=1, padding=1, count_include_pad=True)
    expected = box.repeat_interleave(4, dim=2).repeat_interleave(4, dim=3)
    torch.testing.assert_close(up, expected)


def test_convex_upsampling_channel_order_is_neighbour_then_subpixel():
    state = torch.arange(2 * 4 * 5, dtype=torch.float64).reshape(1, 2, 4, 5)
    mask = torch.full((1, 144, 4, 5), -1e4, dtype=torch.float64)
    # sub-pixel (a, b) reads only neighbour k = (a + b) mod 9 (row-major over the 3×3)
    choice = {(a, b): (a + b) % 9 for a in range(4) for b in range(4)}
    for (a, b), k in choice.items():
        mask[:, k * 16 + a * 4 + b] = 0.0
    up = convex_upsample(state, mask).numpy()
    channels_last = convex_upsample(state, mask.contiguous(memory_format=torch.channels_last)).numpy()
    np.testing.assert_array_equal(channels_last, up)  # the pixel-major mask takes another path, same result
    padded = np.pad(state.numpy(), ((0, 0), (0, 0), (1, 1), (1, 1)))
    for (a, b), k in choice.items():
        di, dj = divmod(k, 3)
        for i in range(4):
            for j in range(5):
                np.testing.assert_allclose(up[0, :, 4 * i + a, 4 * j + b], padded[0, :, i + di, j + dj])


def test_depth_clamp_bounds_match_reference_rounding():
    d = clamp_depth(torch.tensor([-5.0, 0.05, 50.0, 250.0]), 0.1, 200.0)
    assert d.tolist() == [0.100006103515625, 0.100006103515625, 50.0, 200.0]
    assert depth_to_state(torch.tensor([200.0, 100.0]), 200.0).tolist() == [0.0, -1.0]
    bins = log_depth_bins(0.1, 200.0, 256)
    assert bins.dtype == torch.float32 and bins.shape == (256,)
    np.testing.assert_allclose(bins[[0, -1]].numpy(), [0.1, 200.0], rtol=1e-6)
    np.testing.assert_allclose(np.diff(np.log(bins.double().numpy())), np.log(2000) / 255, rtol=1e-4)


def test_log_depth_state_is_relative_and_starts_at_the_geometric_mean_of_the_bins():
    config = replace(CONFIGS["tiny"], depth_state="log")
    uniform = torch.zeros(1, config.num_bins, 1, 1)  # equal logits
    start = depth_from_state(initial_depth_state(uniform, config), config)
    np.testing.assert_allclose(float(start), (config.min_depth * config.max_depth) ** 0.5, rtol=1e-5)
    one_hot = torch.zeros(1, config.num_bins, 1, 1)
    one_hot[0, 10] = 200.0  # all the probability on bin 10
    bins = log_depth_bins(config.min_depth, config.max_depth, config.num_bins)
    np.testing.assert_allclose(float(depth_from_state(initial_depth_state(one_hot, config), config)), float(bins[10]),
                               rtol=1e-5)
    s = torch.log(torch.tensor([2.0, 30.0]) / config.max_depth)
    np.testing.assert_allclose(depth_from_state(s + 0.1, config).numpy(), np.array([2.0, 30.0]) * np.exp(0.1),
                               rtol=1e-5)  # one step is the same relative change at any depth
    far_out = depth_from_state(torch.tensor([-50.0, 3.0]), config)
    np.testing.assert_allclose(far_out.numpy(), [config.min_depth, config.max_depth], rtol=1e-5)


def test_linear_depth_state_is_the_official_one_and_old_configs_read_as_linear():
    config = CONFIGS["vit_small"]
    assert config.depth_state == "linear"
    logits = 5 * torch.randn(1, config.num_bins, 2, 3, dtype=torch.float64)
    probabilities = torch.softmax(logits, dim=1)
    bins = log_depth_bins(config.min_depth, config.max_depth, config.num_bins).double()
    expected = (probabilities * bins[None, :, None, None]).sum(dim=1, keepdim=True).float()
    s = initial_depth_state(logits.float(), config)
    torch.testing.assert_close(s, depth_to_state(expected, config.max_depth))
    torch.testing.assert_close(depth_from_state(s, config), expected)
    saved = CONFIGS["tiny"].to_dict()
    del saved["depth_state"]  # a checkpoint written before the field existed
    assert ModelConfig.from_dict(saved).depth_state == "linear"


def test_normal_kappa_normalisation():
    x = torch.tensor([[3.0, 0.0, -4.0, 0.0], [0.0, 2.0, 0.0, -30.0]]).reshape(2, 4, 1, 1)
    out = normalize_normal_kappa(x).reshape(2, 4)
    np.testing.assert_allclose(out[:, :3].numpy(), [[0.6, 0.0, -0.8], [0.0, 1.0, 0.0]], atol=1e-7)
    np.testing.assert_allclose(out[:, 3].numpy(), [1.01, np.expm1(-30.0) + 1.01], atol=1e-7)


def test_legacy_nearest_three_and_half_index_pattern():
    layer = NearestThreeAndHalf(1, 1)
    with torch.no_grad():
        layer.conv.weight.fill_(1.0)
        layer.conv.bias.zero_()
    x = torch.arange(4.0).reshape(1, 1, 4, 1).repeat(1, 1, 1, 2)
    out = layer(x)[0, 0, :, 0].tolist()
    assert out == [float(int(i / 3.5)) for i in range(14)]  # floor(dst / 3.5), 14 = floor(4 · 3.5)


def test_position_embedding_uses_scale_factors_not_target_size():
    torch.manual_seed(0)
    encoder = VisionTransformer(CONFIGS["tiny"])
    dim = encoder.pos_embed.shape[-1]
    grid = encoder.pos_embed[:, 1:].reshape(1, 37, 37, -1).permute(0, 3, 1, 2)
    by_size = F.interpolate(grid, size=(8, 12), mode="bicubic", align_corners=False)
    by_size = by_size.permute(0, 2, 3, 1).reshape(1, -1, dim)
    by_factor = F.interpolate(grid, scale_factor=(8.1 / 37, 12.1 / 37), mode="bicubic", align_corners=False)
    by_factor = by_factor.permute(0, 2, 3, 1).reshape(1, -1, dim)
    ours = encoder.interpolate_pos_embed(8, 12)
    assert ours.shape == (1, 97, dim)
    torch.testing.assert_close(ours[:, :1], encoder.pos_embed[:, :1])
    assert (ours[:, 1:] - by_size).abs().max() > 1e-3
    torch.testing.assert_close(ours[:, 1:], by_factor, rtol=0, atol=0)  # eager mode: the reference's call
    from slam_prior.prior.vit import bicubic_matrix  # the form used under export: the same to float32 rounding
    exported = (bicubic_matrix(8, 37) @ grid @ bicubic_matrix(12, 37).T).permute(0, 2, 3, 1).reshape(1, -1, dim)
    assert (exported - by_factor).abs().max() < 2e-5 * by_factor.abs().max()
    assert encoder.interpolate_pos_embed(37, 37) is encoder.pos_embed


def test_bicubic_matrix_matches_the_scale_factor_interpolation_in_float64():
    from slam_prior.prior.vit import bicubic_matrix

    x = torch.randn(1, 3, 37, 37, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    for h, w in [(3, 2), (14, 46), (44, 76), (60, 100)]:
        reference = F.interpolate(x, scale_factor=((h + 0.1) / 37, (w + 0.1) / 37), mode="bicubic",
                                  align_corners=False)
        ours = bicubic_matrix(h, 37).double() @ x @ bicubic_matrix(w, 37).double().T
        assert ours.shape == reference.shape
        assert (ours - reference).abs().max() < 1e-4  # the weights are float32
        np.testing.assert_allclose(bicubic_matrix(h, 37).sum(1).numpy(), 1.0, atol=1e-6)  # a partition of unity


def test_gru_keeps_state_when_update_gate_is_closed():
    gru = ConvGRU(4, 3)
    h = torch.randn(1, 4, 5, 5)
    closed_z, open_r = torch.full((1, 4, 5, 5), -1e4), torch.zeros(1, 4, 5, 5)
    closed = (torch.cat([closed_z, open_r], dim=1), torch.zeros(1, 4, 5, 5))
    torch.testing.assert_close(gru(h, closed, torch.randn(1, 3, 5, 5)), h)


def test_gru_with_fused_gate_convolution_is_the_textbook_conv_gru():
    torch.manual_seed(0)
    gru = ConvGRU(4, 5)
    h, a, b = torch.randn(2, 4, 6, 7), torch.randn(2, 2, 6, 7), torch.randn(2, 3, 6, 7)
    cz, cr, cq = torch.randn(3, 2, 4, 6, 7)
    x = torch.cat([a, b], dim=1)
    z = torch.sigmoid(gru.convz(torch.cat([h, x], dim=1)) + cz)
    r = torch.sigmoid(gru.convr(torch.cat([h, x], dim=1)) + cr)
    q = torch.tanh(gru.convq(torch.cat([r * h, x], dim=1)) + cq)
    expected = (1 - z) * h + z * q
    torch.testing.assert_close(gru(h, (torch.cat([cz, cr], dim=1), cq), a, b), expected, rtol=1e-5, atol=1e-6)


def test_tiny_model_trains_end_to_end_and_handles_any_patch_multiple():
    torch.manual_seed(0)
    model = build_model("tiny").train()
    out = model(torch.randn(1, 3, 112, 168))
    assert len(out["depth_list"]) == model.config.iters == 4
    assert out["depth"].shape == (1, 1, 112, 168) and out["normal"].shape == (1, 3, 112, 168)
    loss = sum(d.mean() for d in out["depth_list"]) + out["normal_list"][-1].mean() + out["confidence"].mean()
    loss.backward()
    without_grad = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert without_grad == []
    model.eval()
    with torch.no_grad():
        odd = model(torch.randn(1, 3, 100, 150), all_iterations=False)  # resized up to 112×154 for patches
    assert odd["depth"].shape[-2:] == (4 * int(8 * 3.5), 4 * int(11 * 3.5))
    assert len(odd["depth_list"]) == 1


def test_bf16_autocast_keeps_the_refinement_state_in_float32():
    torch.manual_seed(0)
    model = build_model("tiny").eval()
    x = torch.randn(1, 3, 112, 168)
    with torch.inference_mode():
        reference = model(x, all_iterations=False)["depth"]
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = model(x, all_iterations=False)
    assert out["depth"].dtype == torch.float32 and out["state_init"].dtype == torch.float32
    assert ((out["depth"] - reference).abs() / reference).median() < 0.01


def test_decoder_fed_by_raw_blocks_freezes_the_unused_final_norm():
    torch.manual_seed(0)
    config = replace(CONFIGS["tiny"], feature_blocks=(1, 2, 3, 4))
    model = build_model(config).train()
    out = model(torch.randn(1, 3, 56, 84))
    (out["depth"].mean() + out["normal"].mean()).backward()
    frozen = [n for n, p in model.named_parameters() if not p.requires_grad]
    assert frozen == ["encoder.norm.weight", "encoder.norm.bias"]
    assert all(p.grad is not None for p in model.encoder.blocks.parameters())

