"""Keyframe depth for the map from the depth prior, corrected to agree with the bundle adjustment.

The BA estimates inverse depth at 1/8 of the working resolution; the prior has every working pixel. The
map fuses the prior's depth at the working resolution, corrected per keyframe by a smooth field fitted
where both are valid: r = ln(BA inverse depth / prior inverse depth) at the BA resolution, outliers of r
(beyond 3 robust σ of its median) dropped, smoothed by a normalised Gaussian convolution and upsampled.
A per-frame scale error of the prior and its low-frequency distortions are so replaced by what the
multi-view BA measured, while the prior keeps its detail. Pixels whose BA cell disagrees (an outlier of
r: a gross prior error, a moving object) or whose prior confidence is low are left out.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from slam_prior.geometry.resample import mean_inverse_depth
from slam_prior.io.npz_folder import NpzFolder
from slam_prior.types import DepthPrediction


@dataclass(frozen=True)
class PriorCorrection:
    """Settings of the correction (BA pixels for the smoothing; confidence relative to its median)."""

    smooth_sigma: float = 2.0  # σ of the Gaussian smoothing of the log-ratio field, BA pixels
    outlier_sigmas: float = 3.0  # a BA cell is an outlier beyond this many robust σ of the median log ratio
    min_outlier_band: float = 0.05  # never call a log ratio within ±0.05 (5 %) of the median an outlier
    min_confidence: float = 0.5  # keep prior pixels with confidence ≥ this × the frame's median confidence
    max_detail: float = 0.01  # above this robust σ of the log ratio left by the smooth field, the BA depth


@dataclass(frozen=True)
class CorrectionField:
    """ln(BA / prior) of inverse depth, smoothed, and the cells that agree, at the BA resolution; detail:
    robust σ of what the smooth field leaves of the log ratio over those cells (how much the prior's
    detail disagrees with the BA depth)."""

    field: np.ndarray
    inlier: np.ndarray
    detail: float


def correction_field(prior_inv_ba: np.ndarray, ba_disp: np.ndarray, usable: np.ndarray,
                     settings: PriorCorrection = PriorCorrection()) -> CorrectionField | None:
    """The correction fitted on the cells where `usable` and both inverse depths are positive; None when
    no cell is."""
    both = usable & (prior_inv_ba > 0) & (ba_disp > 0)
    if not both.any():
        return None
    ratio = np.zeros(ba_disp.shape, np.float64)
    ratio[both] = np.log(ba_disp[both] / prior_inv_ba[both])
    median = float(np.median(ratio[both]))
    spread = 1.4826 * float(np.median(np.abs(ratio[both] - median)))
    inlier = both & (np.abs(ratio - median) <= max(settings.outlier_sigmas * spread, settings.min_outlier_band))
    weight = inlier.astype(np.float64)
    blur = (0, 0)
    smoothed = cv2.GaussianBlur(ratio * weight, blur, settings.smooth_sigma, borderType=cv2.BORDER_REFLECT)
    mass = cv2.GaussianBlur(weight, blur, settings.smooth_sigma, borderType=cv2.BORDER_REFLECT)
    field = np.where(mass > 1e-3, smoothed / np.maximum(mass, 1e-12), median)
    left = ratio[inlier] - field[inlier]
    detail = 1.4826 * float(np.median(np.abs(left - np.median(left)))) if left.size else 0.0
    return CorrectionField(field, inlier | ~both, detail)  # cells without both are not known to disagree


@dataclass(frozen=True)
class FittedCorrection:
    """What `fit_correction` found for one keyframe: the prior pixels worth keeping (H×W at the working
    resolution) and the correction field, or None where no cell had both depths."""

    valid: np.ndarray
    fitted: CorrectionField | None

    def too_noisy(self, settings: PriorCorrection) -> bool:
        """The prior's detail disagrees with the BA depth by more than `settings.max_detail` (a noisy prior:
        the multi-view BA depth is then the better map)."""
        return self.fitted is not None and self.fitted.detail > settings.max_detail


def fit_correction(prior_depth: np.ndarray, confidence: np.ndarray | None, ba_disp: np.ndarray,
                   supported: np.ndarray | None, settings: PriorCorrection = PriorCorrection()) -> FittedCorrection:
    """The correction of the prior's z-depth (H×W metres, 0 = invalid, at the working resolution) to the
    BA inverse depth `ba_disp` (h×w, H and W multiples of h and w), fitted at the BA resolution."""
    valid = np.isfinite(prior_depth) & (prior_depth > 0)
    if confidence is not None:
        good = valid & np.isfinite(confidence) & (confidence > 0)
        if good.any():
            valid = good & (confidence >= settings.min_confidence * float(np.median(confidence[good])))
    prior_inv_ba, mass = mean_inverse_depth(prior_depth, valid, (ba_disp.shape[1], ba_disp.shape[0]))
    usable = mass >= 0.5 if supported is None else (mass >= 0.5) & supported
    return FittedCorrection(valid, correction_field(prior_inv_ba, ba_disp, usable, settings))


def apply_correction(prior_depth: np.ndarray, correction: FittedCorrection) -> np.ndarray:
    """The prior's z-depth corrected by the fitted field; 0 where left out (invalid, low confidence, a BA
    cell that disagrees) and everywhere when nothing was fitted."""
    height, width = prior_depth.shape
    out = np.zeros((height, width), np.float32)
    fitted = correction.fitted
    if fitted is None:
        return out
    field_up = cv2.resize(fitted.field, (width, height), interpolation=cv2.INTER_LINEAR)
    inlier_up = cv2.resize(fitted.inlier.astype(np.uint8), (width, height), interpolation=cv2.INTER_NEAREST) > 0
    keep = correction.valid & inlier_up
    out[keep] = prior_depth[keep] * np.exp(-field_up[keep])
    return out


def corrected_prior_depth(prior_depth: np.ndarray, confidence: np.ndarray | None, ba_disp: np.ndarray,
                          supported: np.ndarray | None, settings: PriorCorrection = PriorCorrection()
                          ) -> np.ndarray | None:
    """The prior's z-depth corrected to agree with the BA inverse depth (`fit_correction`,
    `apply_correction`); None when the prior is too noisy for it (`FittedCorrection.too_noisy`)."""
    correction = fit_correction(prior_depth, confidence, ba_disp, supported, settings)
    return None if correction.too_noisy(settings) else apply_correction(prior_depth, correction)


class KeyframePriors:
    """The prior's depth (and confidence) of the frames that became keyframes, at the working resolution,
    float16 on disk (`NpzFolder`: a KITTI-length run has thousands of keyframes)."""

    def __init__(self, size: tuple[int, int]) -> None:
        self.size = size  # (W, H) working resolution
        self._store = NpzFolder("slam_prior_keyframe_priors_")

    @property
    def indices(self) -> set[int]:
        return self._store.indices

    def put(self, frame_index: int, prediction: DepthPrediction) -> None:
        depth = np.asarray(prediction.depth, dtype=np.float64)
        valid = np.isfinite(depth) & (depth > 0)
        inverse, mass = mean_inverse_depth(depth, valid, self.size)
        ok = (mass >= 0.5) & (inverse > 0)
        arrays = {"depth": np.where(ok, 1.0 / np.where(ok, inverse, 1.0), 0.0).astype(np.float16)}
        if prediction.confidence is not None:
            confidence = np.asarray(prediction.confidence, dtype=np.float32)
            arrays["confidence"] = cv2.resize(confidence, self.size, interpolation=cv2.INTER_AREA).astype(np.float16)
        self._store.save(frame_index, **arrays)

    def get(self, frame_index: int) -> tuple[np.ndarray, np.ndarray | None]:
        data = self._store.load(frame_index)
        confidence = data["confidence"].astype(np.float32) if "confidence" in data else None
        return data["depth"].astype(np.float32), confidence

    def covers(self, frame_indices: Sequence[int]) -> bool:
        return len(frame_indices) > 0 and all(int(i) in self.indices for i in frame_indices)

    def close(self) -> None:
        self._store.close()


class CorrectedPriorDepths(Sequence):
    """Keyframe depth maps for the map (working resolution, metres, 0 = invalid), made on access: the
    stored prior of each keyframe corrected to its BA inverse depth (see `corrected_prior_depth`). Where
    the prior is too noisy for that (`noisy`), `refine(k, corrected)` when given (a multi-view
    refinement, mapping/multiview.py), else the BA depth `ba_depths[k]`. ba_depths: the BA keyframe
    depths (slam.KeyframeDepths: `.disps` (K, h, w) inverse depth, `.supported` (K, h, w) bool or None).

    Which keyframes are too noisy is decided on construction, from the correction fields alone (BA
    resolution), so that the map knows its sources before it fuses anything."""

    def __init__(self, priors: KeyframePriors, frame_indices: Sequence[int], ba_depths,
                 settings: PriorCorrection = PriorCorrection(),
                 refine: Callable[[int, np.ndarray], np.ndarray] | None = None) -> None:
        self.priors, self.frame_indices = priors, list(frame_indices)
        self.ba_depths, self.settings, self.refine = ba_depths, settings, refine
        self.noisy = {k for k in range(len(self)) if self._fit(k)[1].too_noisy(settings)}

    @property
    def from_ba(self) -> set[int]:
        """The keyframes whose map depth is the BA depth."""
        return set() if self.refine is not None else self.noisy

    def __len__(self) -> int:
        return len(self.frame_indices)

    def _fit(self, k: int) -> tuple[np.ndarray, FittedCorrection]:
        depth, confidence = self.priors.get(self.frame_indices[k])
        supported = None if self.ba_depths.supported is None else self.ba_depths.supported[k]
        return depth, fit_correction(depth, confidence, self.ba_depths.disps[k], supported, self.settings)

    def __getitem__(self, k: int) -> np.ndarray:
        return self.get(k)

    def get(self, k: int, refined: bool = True) -> np.ndarray:
        """The k-th map; with refined=False a noisy keyframe's BA depth instead of its (costly) refinement."""
        if isinstance(k, slice):
            raise TypeError("CorrectedPriorDepths: index one keyframe at a time")
        k = range(len(self))[k]  # a negative index names the same keyframe as its positive one
        if k in self.noisy and (self.refine is None or not refined):
            return self.ba_depths[k]
        depth, correction = self._fit(k)
        corrected = apply_correction(depth, correction)
        return self.refine(k, corrected) if k in self.noisy else corrected

    def unrefined(self) -> Sequence[np.ndarray]:
        """The maps with the BA depth where a keyframe would be refined: the cheap stand-in the map's
        default scale is taken from (the same as without refinement)."""
        return _Unrefined(self)


class _Unrefined(Sequence):
    def __init__(self, maps: CorrectedPriorDepths) -> None:
        self.maps = maps

    def __len__(self) -> int:
        return len(self.maps)

    def __getitem__(self, k: int) -> np.ndarray:
        return self.maps.get(k, refined=False)
