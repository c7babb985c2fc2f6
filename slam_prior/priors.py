"""Depth priors for the SLAM: none, ground truth, ground truth spoiled like a learned prior, or a network.

They live beside the pipeline, not in slam_prior.slam: the SLAM knows only `DepthPrediction`.

A prior is a callable `Frame -> DepthPrediction | None`; a network prior also predicts several frames in one
batch (`predict_many`, `batch_size` frames at a time). `noisy-gt` stands in for a learned prior:
per frame a log-normal scale error, a smooth spatially correlated relative error, holes and a few gross
outliers, all seeded by (seed, frame index) so a run is reproducible.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from slam_prior.errors import SlamPriorError
from slam_prior.types import DepthPrediction, Frame

Prior = Callable[[Frame], DepthPrediction | None]


def _gt_depth(frame: Frame) -> np.ndarray:
    if frame.gt_depth is None:
        raise SlamPriorError(
            f"{frame.source or f'frame {frame.index}'}: the gt / noisy-gt prior needs ground-truth depth, "
            "which this dataset does not have; use --prior none or a depth network"
        )
    return np.asarray(frame.gt_depth, dtype=np.float32)


def ground_truth_prior(frame: Frame) -> DepthPrediction:
    """The frame's ground-truth depth as the prior."""
    return DepthPrediction(depth=_gt_depth(frame).copy())


@dataclass
class NoisyGroundTruthPrior:
    """Ground-truth depth with the error structure of a learned metric prior."""

    seed: int = 0
    scale_sigma: float = 0.05  # σ of the log of the per-frame scale error
    relative_sigma: float = 0.10  # σ of the smooth relative error
    correlation_px: float = 48.0  # spatial scale of the smooth error at the image size, pixels
    hole_fraction: float = 0.05  # share of pixels set invalid, in blobs
    outlier_fraction: float = 0.005  # share of pixels off by a factor 0.3–3

    def _smooth_field(self, rng: np.random.Generator, h: int, w: int) -> np.ndarray:
        """Zero-mean, unit-σ noise correlated over about `correlation_px` pixels."""
        gh = max(2, int(np.ceil(h / self.correlation_px)) + 1)
        gw = max(2, int(np.ceil(w / self.correlation_px)) + 1)
        field = cv2.resize(rng.standard_normal((gh, gw)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
        return (field - field.mean()) / max(float(field.std()), 1e-6)

    def __call__(self, frame: Frame) -> DepthPrediction:
        depth = _gt_depth(frame)
        h, w = depth.shape
        rng = np.random.default_rng([self.seed, frame.index])
        scale = float(np.exp(rng.normal(0.0, self.scale_sigma)))
        noisy = depth * scale * np.exp(self.relative_sigma * self._smooth_field(rng, h, w))
        blobs = self._smooth_field(rng, h, w)
        holes = blobs > np.quantile(blobs, 1 - self.hole_fraction)
        noisy[holes] = 0.0
        outliers = rng.random((h, w)) < self.outlier_fraction
        noisy[outliers] *= np.exp(rng.uniform(np.log(0.3), np.log(3.0), int(outliers.sum())))
        noisy[~(depth > 0)] = 0.0
        return DepthPrediction(depth=noisy.astype(np.float32))


def make_prior(name: str, seed: int = 0, device: str = "cpu", precision: str = "auto",
               input_size: tuple[int, int] | None = None) -> Prior | None:
    """`none` -> None; `gt`; `noisy-gt`; otherwise a DepthPrior checkpoint path or shipped model name
    (run at `precision`: auto, bf16 or fp32, with the network input `input_size` (H, W) or its own)."""
    if name == "none":
        return None
    if name == "gt":
        return ground_truth_prior
    if name == "noisy-gt":
        return NoisyGroundTruthPrior(seed=seed)
    try:
        from slam_prior.prior import DepthPrior
    except ImportError as exc:
        raise SlamPriorError(f"prior {name!r}: the depth network is not available ({exc})") from None
    return NetworkPrior(DepthPrior.load(name, device=device, precision=precision, input_size=input_size))


@dataclass
class NetworkPrior:
    """A depth network as the prior, frame by frame or in batches of `batch_size` (one forward pass for
    several frames amortises the per-layer costs: eval/results/prior_speed_tiny_synth.md)."""

    model: object  # slam_prior.prior.DepthPrior (imported lazily: the network is optional)

    @property
    def batch_size(self) -> int:
        return self.model.batch_size

    def __call__(self, frame: Frame) -> DepthPrediction:
        return self.model.infer(frame.rgb, frame.intrinsics)

    def predict_many(self, frames: list[Frame]) -> list[DepthPrediction]:
        return self.model.infer([frame.rgb for frame in frames], [frame.intrinsics for frame in frames])
