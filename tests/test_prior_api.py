"""DepthPrior.infer on a small untrained network: shapes, units, conventions, batches, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from prior_support import one_torch_thread  # noqa: F401

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError
from slam_prior.prior import DepthPrior, build_model
from slam_prior.prior.canonical import canonical_to_metric_scale, image_scale, label_to_canonical
from slam_prior.prior.checkpoint import OFFICIAL_METADATA
from slam_prior.prior.device import resolve_device
from slam_prior.prior.recipe import fit_scale, prepare, restore, unpad
from slam_prior.priors import NetworkPrior
from slam_prior.types import Frame

K = (300.0, 300.0, 160.0, 48.0)


@pytest.fixture(scope="module")
def prior() -> DepthPrior:
    torch.manual_seed(3)
    return DepthPrior(build_model("tiny"), OFFICIAL_METADATA)


@pytest.fixture(scope="module")
def images() -> list[np.ndarray]:
    rng = np.random.default_rng(7)
    return [rng.integers(0, 256, (97, 320, 3), dtype=np.uint8) for _ in range(2)]


def test_single_image_prediction_has_input_size_and_conventions(prior, images):
    pred = prior.infer(images[0], K)
    assert pred.depth.shape == (97, 320) and pred.depth.dtype == np.float32
    assert pred.normal.shape == (97, 320, 3) and pred.normal.dtype == np.float32
    assert pred.confidence.shape == (97, 320) and pred.kappa.shape == (97, 320)
    assert np.isfinite(pred.depth).all() and (pred.depth >= 0).all() and (pred.depth <= 300).all()
    np.testing.assert_allclose(np.linalg.norm(pred.normal, axis=-1), 1.0, atol=1e-5)
    rays = Pinhole.coerce(K, 320, 97).rays()
    assert (np.einsum("hwc,hwc->hw", pred.normal, rays) <= 0).all()
    assert (pred.kappa > 1.0).all()  # ELU(k) + 1.01 > 0.01, applied twice


def test_metric_depth_scales_with_focal_length(prior, images):
    near = prior.infer(images[0], K)
    far = prior.infer(images[0], (2 * K[0], 2 * K[1], K[2], K[3]))
    np.testing.assert_allclose(far.depth, 2 * near.depth, rtol=1e-5)


def test_a_chosen_network_input_size_is_what_the_network_sees_and_the_output_keeps_the_image_size(images):
    torch.manual_seed(3)
    small = DepthPrior(build_model("tiny"), OFFICIAL_METADATA, input_size=(56, 168))
    seen = []
    small.model.register_forward_hook(lambda module, args, out: seen.append(tuple(args[0].shape)))
    pred = small.infer(images[0], K)
    assert seen == [(1, 3, 56, 168)] and pred.depth.shape == (97, 320) and pred.normal.shape == (97, 320, 3)
    outputs, layouts = small.predict_canonical([images[0]], [Pinhole.coerce(K, 320, 97)])
    scale = 168 / 320  # the width binds: 97 · 168/320 = 50.9 rows of the 56
    assert layouts[0].scale == pytest.approx(scale) and layouts[0].resized_hw == (50, 168)
    # CSTM_label: metric depth = canonical depth × (fx of the resized image) / 1000
    canonical = restore(outputs["depth"], layouts[0])[0, 0].numpy()
    np.testing.assert_allclose(pred.depth, np.clip(canonical * K[0] * scale / 1000.0, 0, 300), rtol=1e-5)
    with pytest.raises(SlamPriorError, match="multiples of 28"):
        DepthPrior(build_model("tiny"), OFFICIAL_METADATA, input_size=(50, 168))


def test_batch_equals_single_images(prior, images):
    batch = prior.infer(images, K)
    assert isinstance(batch, list) and len(batch) == 2
    for image, pred in zip(images, batch, strict=True):
        alone = prior.infer(image, Pinhole.coerce(K, 320, 97))
        np.testing.assert_allclose(pred.depth, alone.depth, rtol=1e-4, atol=1e-4)
    per_image = prior.infer(images, np.array([K, (2 * K[0], 2 * K[1], K[2], K[3])]))
    np.testing.assert_allclose(per_image[1].depth, 2 * batch[1].depth, rtol=1e-4)
    four = prior.infer(images * 2, [Pinhole.coerce(K, 320, 97)] * 4)
    np.testing.assert_allclose(four[3].depth, batch[1].depth, rtol=1e-4, atol=1e-4)


def test_the_network_prior_predicts_frames_alone_or_in_one_batch(prior, images):
    frames = [Frame(index=n, timestamp=0.1 * n, rgb=image, intrinsics=Pinhole.coerce(K, 320, 97))
              for n, image in enumerate(images)]
    network = NetworkPrior(prior)
    assert network.batch_size == prior.batch_size == 4
    for frame, batched in zip(frames, network.predict_many(frames), strict=True):
        np.testing.assert_allclose(batched.depth, network(frame).depth, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(batched.depth, prior.infer(frame.rgb, K).depth, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize(
    "image, intrinsics, message",
    [
        (np.zeros((40, 60, 4), np.uint8), K, "H×W×3"),
        (np.zeros((40, 60, 3), np.float32), K, "uint8"),
        (np.zeros((40, 60), np.uint8), K, "grayscale"),
        (np.zeros((10, 60, 3), np.uint8), K, "smaller than one 14×14 patch"),
        (np.zeros((40, 60, 3), np.uint8), (np.nan, 300.0, 30.0, 20.0), "not a finite number"),
        (np.zeros((40, 60, 3), np.uint8), (-300.0, 300.0, 30.0, 20.0), "must be positive"),
        (np.zeros((40, 60, 3), np.uint8), (300.0, 30.0, 20.0), "fx, fy, cx, cy"),
        (np.zeros((40, 60, 3), np.uint8), Pinhole(300, 300, 30, 20, 61, 40), "rescale them"),
    ],
)
def test_bad_input_is_a_clear_error(prior, image, intrinsics, message):
    with pytest.raises(SlamPriorError, match=message):
        prior.infer(image, intrinsics)


def test_batch_with_wrong_number_of_intrinsics_is_refused(prior, images):
    with pytest.raises(SlamPriorError, match="2 images but 3 intrinsics"):
        prior.infer(images, [K, K, K])
    with pytest.raises(SlamPriorError, match="empty"):
        prior.infer([], K)


def test_devices_are_checked():
    assert resolve_device("cpu") == torch.device("cpu")
    if not torch.cuda.is_available():
        with pytest.raises(SlamPriorError, match="no CUDA GPU"):
            resolve_device("cuda")
    with pytest.raises(SlamPriorError, match="not a torch device"):
        resolve_device("gpu0")


def test_recipe_layout_and_exact_unpad():
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (375, 1242, 3), dtype=np.uint8)
    scale = fit_scale(rgb.shape[:2], (616, 1064))
    x, layout = prepare(rgb, scale, (616, 1064))
    assert x.shape == (3, 616, 1064) and layout.resized_hw == (321, 1064)
    assert (layout.top, layout.bottom, layout.left, layout.right) == (147, 148, 0, 0)
    constant = torch.full((1, 1, 616, 1064), 5.0)
    constant[..., :147, :] = -1.0
    out = restore(constant, layout)
    assert out.shape == (1, 1, 375, 1242) and torch.all(out == 5.0)
    assert unpad(x[None], layout).shape == (1, 3, 321, 1064)


def test_canonical_transform_round_trip_and_modes():
    depth = np.array([1.0, 10.0, 80.0])
    canonical = label_to_canonical(depth, 500.0, 1000.0)
    np.testing.assert_allclose(canonical * canonical_to_metric_scale(500.0, 1000.0), depth)
    assert image_scale("label", 500.0, 0.8, 1000.0) == 0.8
    assert image_scale("image", 2000.0, 0.8, 1000.0) == 0.5
    assert image_scale("image", 500.0, 0.8, 1000.0) == 0.8
    with pytest.raises(SlamPriorError, match="CSTM mode"):
        image_scale("both", 500.0, 0.8, 1000.0)


def test_cstm_image_mode_resizes_to_the_canonical_focal(images):
    torch.manual_seed(3)
    prior = DepthPrior(build_model("tiny"), OFFICIAL_METADATA | {"cstm_mode": "image"})
    camera = Pinhole.coerce((2000.0, 2000.0, 160.0, 48.0), 320, 97)
    _, (layout,) = prior.predict_canonical([images[0]], [camera])
    assert layout.scale == 0.5 and layout.resized_hw == (48, 160)


def test_without_cstm_the_network_depth_is_metric_as_it_is():
    depth = np.array([[2.0, 8.0]], np.float32)
    np.testing.assert_array_equal(label_to_canonical(depth, 500.0, 1000.0, mode="none"), depth)
    assert canonical_to_metric_scale(500.0, 1000.0, mode="none") == 1.0
    assert image_scale("none", 500.0, 0.8, 1000.0) == 0.8


def test_precision_choice():
    from slam_prior.prior.device import cpu_has_native_bf16, uses_bf16

    cpu = resolve_device("cpu")
    assert uses_bf16(cpu, "bf16") and not uses_bf16(cpu, "fp32")
    assert uses_bf16(cpu, "auto") == cpu_has_native_bf16()
    with pytest.raises(SlamPriorError, match="precision"):
        uses_bf16(cpu, "fp16")
    with pytest.raises(SlamPriorError, match="precision"):
        DepthPrior(build_model("tiny"), OFFICIAL_METADATA, precision="half")
