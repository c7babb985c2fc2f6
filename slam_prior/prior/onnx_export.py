"""ONNX export of the depth-normal network, its check with onnxruntime, and running it in DepthPrior.

The exported graph is the network alone, float32, with a dynamic batch: image B×3×H×W (normalised as
recipe.prepare makes it) → depth (canonical metres), confidence B×1×H×W, normal B×3×H×W, kappa B×1×H×W of
the last refinement iteration. The input size is fixed (H, W) or, with `dynamic_size`, any multiple of 28
(H, W then is the size the recipe uses unless `DepthPrior.from_onnx(..., input_size=)` picks another). The
recipe resizes and pads every image to one input size, so one size serves every camera. The checkpoint
metadata the recipe needs (config, CSTM mode, canonical focal, whether the size is dynamic) is stored in
the model's metadata_props, so `DepthPrior.from_onnx(path)` runs the same recipe as the torch model.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import torch

from slam_prior.errors import SlamPriorError
from slam_prior.io.atomic import atomic_write
from slam_prior.prior.config import ModelConfig

OUTPUTS = ("depth", "confidence", "normal", "kappa")
TOLERANCE = {"depth": 1e-4, "confidence": 1e-4, "normal": 1e-4, "kappa": 1e-4}  # max |Δ| / max |torch output|
EXTERNAL_DATA_BYTES = 1 << 30  # larger networks keep their weights beside the .onnx file (2 GB protobuf limit)


class _FinalOutputs(torch.nn.Module):
    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.model = model

    def forward(self, image: torch.Tensor):
        out = self.model(image, all_iterations=False)
        return tuple(out[k] for k in OUTPUTS)


def _onnx_modules():
    try:
        import onnx
        import onnxruntime
    except ImportError as exc:
        raise SlamPriorError(f"ONNX export needs the packages onnx, onnxscript and onnxruntime ({exc}); "
                             "pip install 'slam_prior[onnx]'") from None
    return onnx, onnxruntime


MAX_SIDE_PATCHES = 160  # a dynamic-size export accepts up to 160 × 28 = 4,480 pixels a side


def export_onnx(model: torch.nn.Module, metadata: dict, path: str | Path,
                input_size: tuple[int, int] | None = None, dynamic_size: bool = False) -> Path:
    """Write `model` (float32, eval) as ONNX for inputs of `input_size` (default the config's), or for any
    multiple of 28 with `dynamic_size` (`input_size` is then the recipe's default)."""
    onnx, _ = _onnx_modules()
    config: ModelConfig = model.config
    size = tuple(input_size or config.input_size)
    config = dataclasses.replace(config, input_size=size)  # checks multiples of 28
    wrapper = _FinalOutputs(model.float().eval()).eval()
    example = torch.zeros(2, 3, *size)  # batch 2: a batch of 1 would be specialised away
    external = sum(p.numel() * 4 for p in model.parameters()) > EXTERNAL_DATA_BYTES
    path = Path(path)
    dims = {0: torch.export.Dim("batch", min=1, max=256)}
    if dynamic_size:  # multiples of 28: the 1/14 grid and its 1/2 (the 1/28 level of the decoder) stay whole
        dims.update({axis: 28 * torch.export.Dim(name, min=1, max=MAX_SIDE_PATCHES)
                     for axis, name in ((2, "height_28"), (3, "width_28"))})
    with torch.no_grad():
        program = torch.onnx.export(wrapper, (example,), dynamo=True, input_names=["image"],
                                    output_names=list(OUTPUTS), dynamic_shapes={"image": dims},
                                    external_data=external)
    proto = program.model_proto
    props = {"slam_prior.config": json.dumps(config.to_dict()), "cstm_mode": str(metadata["cstm_mode"]),
             "canonical_focal": str(float(metadata["canonical_focal"])),
             "slam_prior.dynamic_size": str(bool(dynamic_size))}
    onnx.helper.set_model_props(proto, props)

    def write(tmp: Path) -> None:
        if external:
            onnx.save_model(proto, str(tmp), save_as_external_data=True, location=path.name + ".data")
        else:
            onnx.save_model(proto, str(tmp))

    return atomic_write(path, write)


class OnnxNetwork:
    """An onnxruntime session behind the network's interface (`config`, `to`, `eval`, `__call__`)."""

    def __init__(self, path: str | Path, threads: int | None = None, input_size: tuple[int, int] | None = None):
        _, ort = _onnx_modules()
        path = Path(path)
        if not path.is_file():
            raise SlamPriorError(f"{path}: ONNX file not found")
        options = ort.SessionOptions()
        if threads:
            options.intra_op_num_threads = threads
        self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        props = self.session.get_modelmeta().custom_metadata_map
        if "slam_prior.config" not in props:
            raise SlamPriorError(f"{path}: not exported by slam-prior export-onnx (no slam_prior.config metadata)")
        self.config = ModelConfig.from_dict(json.loads(props["slam_prior.config"]))
        self.dynamic_size = props.get("slam_prior.dynamic_size") == "True"
        if input_size is not None and tuple(input_size) != self.config.input_size:
            if not self.dynamic_size:
                raise SlamPriorError(f"{path}: exported for {self.config.input_size[0]}×{self.config.input_size[1]} "
                                     "inputs only; export it with --dynamic-size to choose the input size")
            if max(input_size) > 28 * MAX_SIDE_PATCHES:
                raise SlamPriorError(f"{path}: input size {input_size} beyond the export's {28 * MAX_SIDE_PATCHES} "
                                     "pixels a side")
            self.config = dataclasses.replace(self.config, input_size=tuple(input_size))  # checks multiples of 28
        self.metadata = {"cstm_mode": props["cstm_mode"], "canonical_focal": float(props["canonical_focal"]),
                         "training_data": f"ONNX export {path.name}", "metrics": {}}

    def to(self, device, memory_format=None):  # the torch Module signature; the layout is onnxruntime's
        if torch.device(device).type != "cpu":
            raise SlamPriorError("an ONNX depth prior runs on the CPU (onnxruntime's CPU provider)")
        return self

    def eval(self):
        return self

    def __call__(self, image: torch.Tensor, all_iterations: bool = False) -> dict:
        outputs = self.session.run(list(OUTPUTS), {"image": np.ascontiguousarray(image.float().cpu().numpy())})
        return {k: torch.from_numpy(v) for k, v in zip(OUTPUTS, outputs, strict=True)}


def compare_onnx(model: torch.nn.Module, onnx_path: str | Path, batch: int = 2, seed: int = 0,
                 input_size: tuple[int, int] | None = None) -> dict[str, float]:
    """Max |ONNX − torch| / max |torch| of each output on a random normalised batch (float32, CPU) of
    `input_size` (default the export's)."""
    network = OnnxNetwork(onnx_path, input_size=input_size)
    size = network.config.input_size
    image = torch.randn(batch, 3, *size, generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():
        reference = model.float().eval()(image, all_iterations=False)
    ours = network(image)
    return {k: float((ours[k] - reference[k]).abs().max() / reference[k].abs().max().clamp_min(1e-12))
            for k in OUTPUTS}


def check_tolerance(errors: dict[str, float], where: str) -> None:
    failed = {k: v for k, v in errors.items() if not np.isfinite(v) or v > TOLERANCE[k]}
    if failed:
        raise SlamPriorError(f"{where}: the ONNX model differs from torch beyond the tolerance: {failed} "
                             f"(tolerance {TOLERANCE})")
