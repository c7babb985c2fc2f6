"""Golden outputs of the official Metric3D v2 implementation under deterministic weights (../shared/metric3d).

The weights come from golden_weights.py, are saved as an official-format .pth and loaded through
DepthPrior.from_checkpoint. Acceptance per float array: max |impl − ref| ≤ 1e-4 × (max(ref) − min(ref)).
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch
from prior_support import METRIC3D, golden_state, golden_weights_module, one_torch_thread  # noqa: F401

from slam_prior.camera import Pinhole
from slam_prior.prior import DepthPrior, build_model, recipe
from slam_prior.prior.checkpoint import model_from_official

KITTI_RGB = METRIC3D.parent / "data" / "real" / "kitti_demo" / "rgb" / "0000000005.png"
KITTI_K = (707.0493, 707.0493, 604.0814, 180.5066)
TOLERANCE = 1e-4


def assert_close(name: str, impl, ref: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Assert the README acceptance; return the max error (over `mask` too when given, for clamped maps)."""
    impl = impl.detach().float().numpy() if torch.is_tensor(impl) else np.asarray(impl)
    assert impl.shape == ref.shape, f"{name}: shape {impl.shape} != {ref.shape}"
    error = np.abs(impl - ref)
    limit = TOLERANCE * float(ref.max() - ref.min())
    assert error.max() <= limit, f"{name}: max error {error.max():.3g} > {limit:.3g}"
    if mask is not None:
        assert mask.mean() > 0.05, f"{name}: too few pixels away from the clamps"
        assert error[mask].max() <= limit, f"{name}: max error away from clamps {error[mask].max():.3g}"
    return float(error.max())


def away_from_clamps(ref: np.ndarray, low: float, high: float) -> np.ndarray:
    return (ref > low * (1 + 1e-3)) & (ref < high * (1 - 1e-5))


@pytest.fixture(scope="module")
def golden_small() -> np.lib.npyio.NpzFile:
    if not (METRIC3D / "golden_vit_small.npz").is_file():
        pytest.skip(f"{METRIC3D / 'golden_vit_small.npz'} not found")
    return np.load(METRIC3D / "golden_vit_small.npz")


@pytest.fixture(scope="module")
def prior_small(tmp_path_factory) -> DepthPrior:
    """The golden ViT-S weights written as an official checkpoint and loaded through the public API."""
    path = tmp_path_factory.mktemp("golden") / "metric_depth_vit_small_800k.pth"
    torch.save({"model_state_dict": golden_state("small")}, path)
    return DepthPrior.from_checkpoint(path, model="vit_small", precision="fp32")


def check_case_c(model, golden) -> None:
    trace: dict = {}
    with torch.no_grad():
        out = model(torch.from_numpy(golden["c_input"]), trace=trace)
    for i in range(4):
        assert_close(f"encoder feature {i}", trace["features"][i], golden["c_encoder_features"][i])
    for mine, theirs in (("x3", "c_t2f_x_read3"), ("x2", "c_t2f_x2_read2"), ("x1", "c_t2f_x1_read1"),
                         ("x0", "c_t2f_x0_read0"), ("fused", "c_ref_feat"), ("depth_logits", "c_depth_logits"),
                         ("state_init", "c_depth_init")):
        assert_close(mine, trace[mine], golden[theirs])
    for (hidden, context), scale in zip(trace["context_raw"], ("04", "08", "16"), strict=True):
        assert_close(f"context {scale} hidden", hidden, golden[f"c_cnet{scale}_hidden_raw"])
        assert_close(f"context {scale} context", context, golden[f"c_cnet{scale}_context_raw"])
    assert_close("deltas", torch.stack(trace["deltas"]), golden["c_delta_per_iter"])
    assert_close("mask iteration 0", trace["masks"][0], golden["c_up_mask_iter0"])
    assert_close("depth list", torch.stack(out["depth_list"]), golden["c_predictions_list"])
    assert_close("confidence list", torch.stack(out["confidence_list"]), golden["c_confidence_list"])
    assert_close("normal list", torch.stack(out["normal_list"]), golden["c_normal_out_list"])


def check_case_a(model, golden) -> None:
    trace: dict = {}
    with torch.no_grad():
        out = model(torch.from_numpy(golden["a_input"]), trace=trace)
    if "a_encoder_tokens" in golden.files:
        assert_close("encoder tokens", trace["features"][3], golden["a_encoder_tokens"])
    assert_close("initial state", out["state_init"], golden["a_depth_init"])
    ref = golden["a_prediction"]
    assert_close("canonical depth", out["depth"], ref, away_from_clamps(ref, 0.1, 200.0))
    assert_close("confidence", out["confidence"], golden["a_confidence"])
    assert_close("normal and kappa", out["normal_list"][-1], golden["a_prediction_normal"])


def test_golden_weights_fingerprint_matches_reference(golden_small):
    meta = json.loads(str(golden_small["meta_json"]))["golden_weights"]
    fingerprint = golden_weights_module().fingerprint(golden_state("small"))
    assert fingerprint["n_keys"] == meta["n_keys"] and fingerprint["n_elements"] == meta["n_elements"]
    assert fingerprint["sum_all"] == pytest.approx(meta["sum_all"], rel=1e-9)


def test_vit_small_case_c_every_intermediate(prior_small, golden_small):
    check_case_c(prior_small.model, golden_small)


def test_vit_small_case_a_model_level(prior_small, golden_small):
    rgb = cv2.cvtColor(cv2.imread(str(KITTI_RGB)), cv2.COLOR_BGR2RGB)
    resized = cv2.resize(rgb, (532, 308), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_array_equal(resized, golden_small["a_rgb_u8"])
    x, _ = recipe.prepare(resized, 1.0, (308, 532))
    assert_close("model input", x[None], golden_small["a_input"])
    check_case_a(prior_small.model, golden_small)


def test_vit_small_case_b_end_to_end_kitti(prior_small, golden_small):
    rgb = cv2.cvtColor(cv2.imread(str(KITTI_RGB)), cv2.COLOR_BGR2RGB)
    camera = Pinhole.coerce(KITTI_K, rgb.shape[1], rgb.shape[0])
    outputs, (layout,) = prior_small.predict_canonical([rgb], [camera])
    assert layout.resized_hw == (321, 1064) and (layout.top, layout.bottom) == (147, 148)
    assert layout.scale == pytest.approx(0.856682769726248, rel=1e-12)
    x, _ = recipe.prepare(rgb, layout.scale, (616, 1064))
    raw = (x.permute(1, 2, 0) * torch.tensor(recipe.STD_RGB) + torch.tensor(recipe.MEAN_RGB)).round()
    np.testing.assert_array_equal(raw[147:-148].numpy().astype(np.uint8), golden_small["b_rgb_resized_u8"])
    np.testing.assert_array_equal(raw[0, 0].numpy().astype(np.uint8), golden_small["b_pad_value_u8"])

    ref = golden_small["b_pred_depth_canonical"]
    assert_close("canonical depth", outputs["depth"], ref, away_from_clamps(ref, 0.1, 200.0))
    assert_close("normal", recipe.unpad(outputs["normal"], layout)[0], golden_small["b_normal"])
    assert_close("kappa", recipe.unpad(outputs["kappa"], layout)[0, 0], golden_small["b_normal_kappa"])

    (prediction,) = prior_small.restore(outputs, [layout], [camera])
    ref = golden_small["b_depth_metric"]
    scale = 0.6057169526570049
    assert_close("metric depth", prediction.depth, ref, away_from_clamps(ref, 0.1 * scale, 200 * scale))
    assert prediction.depth.dtype == np.float32 and prediction.depth.shape == (375, 1242)
    assert prediction.normal.shape == (375, 1242, 3)
    np.testing.assert_allclose(np.linalg.norm(prediction.normal, axis=-1), 1.0, atol=1e-5)
    assert (np.einsum("hwc,hwc->hw", prediction.normal, camera.rays()) <= 0).all()


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["large", "giant2"])
def test_large_models_cases_a_and_c(variant):
    path = METRIC3D / f"golden_vit_{variant}.npz"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    golden = np.load(path)
    model, _ = model_from_official(golden_state(variant), f"golden vit_{variant}", expected=f"vit_{variant}")
    model.eval()
    check_case_c(model, golden)
    check_case_a(model, golden)


def test_untrained_model_builds_for_every_size():
    """Every official size builds with the parameter count its manifest records."""
    missing = [name for name in ("vit_small", "vit_large", "vit_giant2")
               if not (METRIC3D / f"manifest_{name}.json").is_file()]
    if missing:
        pytest.skip(f"manifests of {missing} not found in {METRIC3D}")
    with torch.device("meta"):
        sizes = {name: sum(p.numel() for p in build_model(name).parameters()) for name in
                 ("vit_small", "vit_large", "vit_giant2")}
    for name, size in sizes.items():
        assert size == json.loads((METRIC3D / f"manifest_{name}.json").read_text())["n_params"], name
