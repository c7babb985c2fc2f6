"""DepthPrior: metric depth, surface normals, confidence and kappa for RGB images with known intrinsics.

`infer` owns the whole recipe (resize, pad, normalise, network, un-pad, upsample, de-canonicalise,
clamp), so callers pass raw H×W×3 uint8 images and intrinsics in pixels of those images.
"""

from __future__ import annotations

import logging
from numbers import Real
from pathlib import Path

import numpy as np
import torch

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError
from slam_prior.prior import recipe
from slam_prior.prior.canonical import canonical_to_metric_scale, image_scale
from slam_prior.prior.checkpoint import load_checkpoint
from slam_prior.prior.config import check_input_size
from slam_prior.prior.device import autocast, resolve_device, uses_bf16
from slam_prior.prior.model import DepthNormalNet
from slam_prior.prior.official_weights import OFFICIAL, resolve_official
from slam_prior.types import DepthPrediction, check_rgb

log = logging.getLogger(__name__)

MAX_METRIC_DEPTH = 300.0  # metres; the official recipe clamps metric depth to [0, 300]
ASSETS = Path(__file__).resolve().parents[1] / "assets" / "models"
PRETRAINED: dict[str, str] = {"tiny-synth": "tiny_synth.pth"}  # shipped name → file in slam_prior/assets/models


class DepthPrior:
    """A loaded depth-normal network on one device with its recipe.

    metadata needs 'cstm_mode' ('label', 'image' or 'none') and 'canonical_focal' (pixels), as in
    checkpoints. precision: 'auto' (bf16 autocast on CUDA and on CPUs with native bf16, else fp32),
    'bf16' or 'fp32'. input_size: the network input (H, W) pixels, multiples of 28; None: the config's (the
    size the model was trained and checked at; a smaller one is faster: eval/results/prior_sizes.md).
    """

    def __init__(self, model: DepthNormalNet, metadata: dict, device: str | torch.device = "cpu",
                 batch_size: int = 4, precision: str = "auto", input_size: tuple[int, int] | None = None) -> None:
        missing = [k for k in ("cstm_mode", "canonical_focal") if k not in metadata]
        if missing:
            raise SlamPriorError(f"DepthPrior: metadata lacks {missing}; pass the checkpoint's metadata")
        self.device = resolve_device(device)
        # channels_last: oneDNN convolutions without layout reorders (ViT-S bf16 on the 2-core CPU: 1.8 → 1.2 s)
        self.model = model.to(self.device, memory_format=torch.channels_last).eval()
        self.metadata = dict(metadata)
        self.batch_size = batch_size  # images per forward pass
        uses_bf16(self.device, precision)  # rejects an unknown precision here rather than at the first image
        self.precision = precision
        self.input_size = check_input_size(model.config.input_size if input_size is None else input_size,
                                           "depth prior input size")
        log.info("depth prior %s on %s (CSTM %s)", model.config.name, self.device, self.metadata["cstm_mode"])

    @property
    def config(self):
        return self.model.config

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str | torch.device = "cpu",
                        model: str | None = None, precision: str = "auto",
                        input_size: tuple[int, int] | None = None) -> DepthPrior:
        """Load an official Metric3D v2 .pth or a checkpoint of ours; `model` names the size it must be."""
        device = resolve_device(device)
        network, metadata = load_checkpoint(path, expected=model)
        return cls(network, metadata, device, precision=precision, input_size=input_size)

    @classmethod
    def from_pretrained(cls, name: str, device: str | torch.device = "cpu", precision: str = "auto",
                        input_size: tuple[int, int] | None = None) -> DepthPrior:
        """A model by name: shipped with the package (`tiny-synth`) or an official Metric3D v2 checkpoint
        (`metric3d-vit-small|large|giant2`, found on disk or downloaded; see official_weights.py)."""
        if name in OFFICIAL:
            path, config = resolve_official(name)
            return cls.from_checkpoint(path, device=device, model=config, precision=precision, input_size=input_size)
        if name not in PRETRAINED:
            available = ", ".join(sorted(PRETRAINED) + sorted(OFFICIAL))
            raise SlamPriorError(
                f"no depth prior named {name!r} (available: {available}); "
                "use DepthPrior.from_checkpoint(path) for a file on disk"
            )
        return cls.from_checkpoint(ASSETS / PRETRAINED[name], device=device, precision=precision,
                                   input_size=input_size)

    @classmethod
    def from_onnx(cls, path: str | Path, threads: int | None = None,
                  input_size: tuple[int, int] | None = None) -> DepthPrior:
        """A network exported by `slam-prior export-onnx`, run by onnxruntime on the CPU (float32) with the
        same recipe as the torch model; `input_size` (H, W, multiples of 28) for a dynamic-size export."""
        from slam_prior.prior.onnx_export import OnnxNetwork

        network = OnnxNetwork(path, threads, input_size)
        return cls(network, network.metadata, "cpu", precision="fp32")

    @classmethod
    def load(cls, spec: str | Path, device: str | torch.device = "cpu", precision: str = "auto",
             input_size: tuple[int, int] | None = None) -> DepthPrior:
        """A checkpoint file (official Metric3D v2 .pth, ours, or an exported .onnx) or a model name, run at
        `input_size` (H, W) or the size it was made for."""
        path = Path(spec)
        if path.suffix == ".onnx":
            return cls.from_onnx(path, input_size=input_size)
        if path.suffix in (".pth", ".pt", ".ckpt") or path.exists():
            if not path.is_file():
                raise SlamPriorError(f"{path}: checkpoint file not found")
            return cls.from_checkpoint(path, device=device, precision=precision, input_size=input_size)
        return cls.from_pretrained(str(spec), device=device, precision=precision, input_size=input_size)

    # ------------------------------------------------------------------ inference
    def infer(self, rgb, intrinsics) -> DepthPrediction | list[DepthPrediction]:
        """Predict for one H×W×3 uint8 image or a list of them.

        intrinsics: a Pinhole or (fx, fy, cx, cy) in pixels of the image; for a list of images either one
        for all or one per image. Returns a DepthPrediction (or a list) at each image's size: depth in
        metres (z-depth, float32), unit normals in the OpenCV camera frame facing the camera,
        the raw network confidence and the normal concentration kappa.
        """
        single = not isinstance(rgb, (list, tuple))
        images = [rgb] if single else list(rgb)
        cameras = self._cameras(images, intrinsics, single)
        results = []
        for start in range(0, len(images), self.batch_size):
            chunk = slice(start, start + self.batch_size)
            outputs, layouts = self.predict_canonical(images[chunk], cameras[chunk])
            results += self.restore(outputs, layouts, cameras[chunk])
        return results[0] if single else results

    def predict_canonical(self, images: list[np.ndarray], cameras: list[Pinhole]):
        """Run the network on model-input-sized tensors; return (outputs on CPU in float32, layouts).

        outputs: 'depth' B×1×H_in×W_in canonical metres, 'confidence', 'normal' B×3, 'kappa' B×1.
        """
        mode, focal_c = self.metadata["cstm_mode"], float(self.metadata["canonical_focal"])
        tensors, layouts = [], []
        for image, cam in zip(images, cameras, strict=True):
            scale = image_scale(mode, cam.fx, recipe.fit_scale(image.shape[:2], self.input_size), focal_c)
            x, layout = recipe.prepare(image, scale, self.input_size)
            tensors.append(x)
            layouts.append(layout)
        batch = torch.stack(tensors).to(self.device).contiguous(memory_format=torch.channels_last)
        with torch.inference_mode(), autocast(self.device, self.precision):
            out = self.model(batch, all_iterations=False)
        keys = ("depth", "confidence", "normal", "kappa")
        return {k: out[k].float().cpu() for k in keys}, layouts

    def restore(self, outputs: dict, layouts: list[recipe.Layout], cameras: list[Pinhole]) -> list[DepthPrediction]:
        """The inverse of the pre-processing for each image of a `predict_canonical` batch."""
        return [self._restore_one(outputs, i, layout, cam)
                for i, (layout, cam) in enumerate(zip(layouts, cameras, strict=True))]

    def _restore_one(self, outputs: dict, i: int, layout: recipe.Layout, cam: Pinhole) -> DepthPrediction:
        metric = canonical_to_metric_scale(cam.fx * layout.scale, float(self.metadata["canonical_focal"]),
                                           self.metadata["cstm_mode"])
        maps = torch.cat([outputs[k][i : i + 1] for k in ("depth", "confidence", "normal", "kappa")], dim=1)
        maps = recipe.restore(maps, layout)[0].numpy()  # 6×H×W: depth, confidence, normal xyz, kappa
        return DepthPrediction(
            depth=np.clip(maps[0] * np.float32(metric), np.float32(0.0), np.float32(MAX_METRIC_DEPTH)),
            normal=unit_normals_facing_camera(maps[2:5], cam),
            confidence=maps[1],
            kappa=maps[5],
        )

    def _cameras(self, images: list, intrinsics, single: bool) -> list[Pinhole]:
        if not images:
            raise SlamPriorError("infer: got an empty list of images")
        values = np.asarray(intrinsics, dtype=object)
        shared = single or isinstance(intrinsics, Pinhole) or (
            values.shape == (4,) and all(isinstance(v, Real) for v in values)
        )
        per_image = [intrinsics] * len(images) if shared else list(intrinsics)
        if len(per_image) != len(images):
            raise SlamPriorError(
                f"infer: {len(images)} images but {len(per_image)} intrinsics; pass one for all or one per image"
            )
        cameras = []
        patch = self.config.patch_size
        for k, (image, intr) in enumerate(zip(images, per_image, strict=True)):
            where = "infer: image" if single else f"infer: image {k}"
            check_rgb(image, where=where)
            h, w = image.shape[:2]
            if h < patch or w < patch:
                raise SlamPriorError(f"{where} is {w}×{h} pixels, smaller than one {patch}×{patch} patch")
            cameras.append(Pinhole.coerce(intr, w, h))
        return cameras


def unit_normals_facing_camera(xyz: np.ndarray, cam: Pinhole) -> np.ndarray:
    """3×H×W resampled normals → H×W×3 float32 unit vectors, flipped where they point away (n · ray > 0).

    The ray through pixel (u, v) is ((u − cx)/fx, (v − cy)/fy, 1) (`Pinhole.ray_axes`, separable).
    """
    x, y, z = xyz
    ray_u, ray_v = cam.ray_axes(np.float32)
    norm = np.maximum(np.sqrt(x * x + y * y + z * z), np.float32(1e-12))
    scale = np.where(x * ray_u + y * ray_v + z > 0, np.float32(-1.0), np.float32(1.0)) / norm
    return np.stack([x * scale, y * scale, z * scale], axis=-1)
