"""ONNX export of the shipped network: onnxruntime agrees with torch, and DepthPrior runs the file."""

import copy
import dataclasses

import numpy as np
import pytest

pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")

from slam_prior.cli import main  # noqa: E402
from slam_prior.errors import SlamPriorError  # noqa: E402
from slam_prior.prior import DepthPrior  # noqa: E402
from slam_prior.prior.onnx_export import TOLERANCE, compare_onnx  # noqa: E402


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    path = tmp_path_factory.mktemp("onnx") / "tiny.onnx"
    assert main(["export-onnx", "--prior", "tiny-synth", "--out", str(path), "--height", "112", "--width",
                 "224"]) == 0
    return path


def test_onnxruntime_matches_torch_within_the_tolerance(exported):
    torch_prior = DepthPrior.from_pretrained("tiny-synth", precision="fp32")
    errors = compare_onnx(torch_prior.model, exported, batch=3, seed=1)
    assert all(errors[k] <= TOLERANCE[k] for k in errors), errors


def test_depth_prior_runs_the_onnx_file_with_the_same_recipe(exported):
    onnx_prior = DepthPrior.load(exported)
    assert onnx_prior.config.input_size == (112, 224)
    model = copy.deepcopy(DepthPrior.from_pretrained("tiny-synth").model)
    model.config = dataclasses.replace(model.config, input_size=(112, 224))  # the recipe of the export
    torch_prior = DepthPrior(model, onnx_prior.metadata, precision="fp32")
    rgb = np.random.default_rng(0).integers(0, 255, (120, 300, 3), dtype=np.uint8)
    ours, reference = (p.infer(rgb, (250.0, 250.0, 149.5, 59.5)) for p in (onnx_prior, torch_prior))
    assert ours.depth.shape == (120, 300) and (ours.depth > 0).all()
    np.testing.assert_allclose(ours.depth, reference.depth, rtol=1e-4)
    with pytest.raises(SlamPriorError, match="CPU"):
        onnx_prior.model.to("cuda")


@pytest.fixture(scope="module")
def exported_dynamic(tmp_path_factory):
    path = tmp_path_factory.mktemp("onnx") / "tiny_dynamic.onnx"
    assert main(["export-onnx", "--prior", "tiny-synth", "--out", str(path), "--height", "112", "--width",
                 "224", "--dynamic-size"]) == 0  # the command itself checks 112×224 and 140×336
    return path


def test_a_dynamic_size_export_runs_at_other_sizes(exported_dynamic, exported):
    torch_prior = DepthPrior.from_pretrained("tiny-synth", precision="fp32")
    for size in [(56, 84), (196, 644)]:
        errors = compare_onnx(torch_prior.model, exported_dynamic, batch=1, input_size=size)
        assert all(errors[k] <= TOLERANCE[k] for k in errors), (size, errors)
    onnx_prior = DepthPrior.from_onnx(exported_dynamic, input_size=(196, 644))
    assert onnx_prior.config.input_size == (196, 644)
    rgb = np.random.default_rng(0).integers(0, 255, (375, 1242, 3), dtype=np.uint8)
    ours = onnx_prior.infer(rgb, (707.0, 707.0, 620.5, 187.0)).depth
    reference = DepthPrior(torch_prior.model, onnx_prior.metadata, precision="fp32").infer(
        rgb, (707.0, 707.0, 620.5, 187.0)).depth  # the shipped config's input size is 196×644
    np.testing.assert_allclose(ours, reference, rtol=1e-4)
    with pytest.raises(SlamPriorError, match="--dynamic-size"):
        DepthPrior.from_onnx(exported, input_size=(196, 644))
    with pytest.raises(SlamPriorError, match="multiples of 28"):
        DepthPrior.from_onnx(exported_dynamic, input_size=(100, 200))
