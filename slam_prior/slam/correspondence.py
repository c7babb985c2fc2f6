"""Dense correspondence sources for the BA: the interface and an OpenCV DIS optical-flow implementation.

A source turns a working-resolution image into per-frame features once (`features`) and, for a pair of
frames, returns target pixel coordinates in frame j for every BA pixel of frame i with a per-axis
confidence (`match`). The caller passes the coordinates induced by the current poses and depths as a
seed, so a source can refine instead of search. A learned matcher implements the same two methods.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import cv2
import numpy as np

from slam_prior.camera import pixel_coordinates


def _length(v: np.ndarray) -> np.ndarray:
    """Lengths of (..., 2) vectors: the same numbers as np.linalg.norm over the last axis, ten times faster."""
    return np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1])


class CorrespondenceSource(ABC):
    """Dense matcher between frames at the BA resolution."""

    @abstractmethod
    def features(self, rgb: np.ndarray) -> object:
        """Per-frame data computed once from an H×W×3 uint8 image at the working resolution."""

    @abstractmethod
    def match(self, feat_i, feat_j, seed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Targets (h, w, 2) float32 pixel coordinates in frame j (BA resolution) and weights (h, w, 2) ≥ 0.

        `seed` (h, w, 2): coordinates induced by the current estimate; NaN where unknown.
        """

    def match_both(self, feat_i, feat_j, seed_ij: np.ndarray, seed_ji: np.ndarray):
        """(target_ij, weight_ij, target_ji, weight_ji): both directions of a pair; sources that can share
        work between the two directions override this."""
        return self.match(feat_i, feat_j, seed_ij) + self.match(feat_j, feat_i, seed_ji)

    @abstractmethod
    def texture(self, feat) -> float:
        """Image structure measure of a frame (mean squared gradient, grey levels² per pixel²)."""


@dataclass
class DisFlowOptions:
    ba_stride: int = 8  # working pixels per BA pixel
    flow_stride: int = 2  # working pixels per flow pixel (must divide ba_stride)
    preset: int = cv2.DISOPTICAL_FLOW_PRESET_MEDIUM
    finest_scale: int | None = 0  # DIS pyramid level it stops at (None: the preset's; medium stops at 1,
    # half the flow resolution, which shrinks large flows)
    fb_sigma: float = 0.5  # forward–backward error (flow pixels) at which the confidence halves
    fb_max: float = 2.0  # forward–backward error (flow pixels) above which a pixel is rejected
    gradient_floor: float = 4.0  # squared grey-level gradient at which an axis weight halves
    deformation: float = 0.3  # flow gradient (px per px) at which the weight halves: DIS patches only
    # translate, so they are biased where the flow stretches them (close ground under forward motion)
    border: float = 1.0  # BA px: sources and targets this close to the image edge are not used (DIS is
    # biased towards small flows there)


@dataclass
class DisFeatures:
    gray: np.ndarray  # uint8 image at the flow resolution
    gradient: np.ndarray  # (h, w, 2) mean squared x / y gradient at the BA resolution


class DisFlow(CorrespondenceSource):
    """OpenCV DIS flow, seeded with the induced flow, with forward–backward and image-bound confidence."""

    def __init__(self, options: DisFlowOptions | None = None):
        self.options = options or DisFlowOptions()
        if self.options.ba_stride % self.options.flow_stride:
            raise ValueError("flow_stride must divide ba_stride")
        self._dis = cv2.DISOpticalFlow_create(self.options.preset)
        if self.options.finest_scale is not None:
            self._dis.setFinestScale(self.options.finest_scale)

    @property
    def factor(self) -> int:
        """Flow pixels per BA pixel."""
        return self.options.ba_stride // self.options.flow_stride

    def features(self, rgb: np.ndarray) -> DisFeatures:
        o = self.options
        h, w = rgb.shape[0] // o.ba_stride, rgb.shape[1] // o.ba_stride
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        size = (w * self.factor, h * self.factor)
        gray = cv2.resize(gray[: h * o.ba_stride, : w * o.ba_stride], size, interpolation=cv2.INTER_AREA)
        g = gray.astype(np.float32)
        gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3) / 8.0
        gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3) / 8.0
        energy = np.stack([gx * gx, gy * gy], axis=-1)
        gradient = cv2.resize(energy, (w, h), interpolation=cv2.INTER_AREA)
        return DisFeatures(gray, gradient)

    def texture(self, feat: DisFeatures) -> float:
        return float(feat.gradient.sum(-1).mean())

    def _seed(self, seed: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """BA-resolution seed coordinates -> initial flow at the flow resolution (0 where unknown)."""
        h, w = seed.shape[:2]
        init = np.nan_to_num(np.asarray(seed, np.float32) - pixel_coordinates(h, w, np.float32),
                             nan=0.0, posinf=0.0, neginf=0.0)
        return np.ascontiguousarray(cv2.resize(init * self.factor, shape[::-1], interpolation=cv2.INTER_LINEAR))

    def _to_ba(self, forward, backward, feat_i: DisFeatures, feat_j: DisFeatures):
        """Forward flow i -> j at the flow resolution, checked against the backward flow j -> i, as BA
        targets and weights."""
        o, f = self.options, self.factor
        h, w = feat_i.gradient.shape[:2]
        H, W = forward.shape[:2]
        fine = pixel_coordinates(H, W, np.float32)
        to = fine + forward
        back = cv2.remap(backward, to[..., 0], to[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        fb = _length(forward + back)
        m = o.border * f
        inside = (to[..., 0] >= m) & (to[..., 0] <= W - 1 - m) & (to[..., 1] >= m) & (to[..., 1] <= H - 1 - m)
        inside &= (fine[..., 0] >= m) & (fine[..., 0] <= W - 1 - m) & (fine[..., 1] >= m) & (fine[..., 1] <= H - 1 - m)
        conf = ((inside & (fb < o.fb_max)) / (1.0 + (fb / o.fb_sigma) ** 2)).astype(np.float32)
        mass = cv2.resize(conf, (w, h), interpolation=cv2.INTER_AREA)
        flow = cv2.resize(forward * conf[..., None], (w, h), interpolation=cv2.INTER_AREA)
        flow = flow / np.maximum(mass, 1e-6)[..., None] / f
        target = (pixel_coordinates(h, w, np.float32) + flow).astype(np.float32)
        gj = cv2.remap(feat_j.gradient, target[..., 0], target[..., 1], cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_REPLICATE)
        # an axis is only as reliable as the texture along it in both images
        axis = feat_i.gradient / (feat_i.gradient + o.gradient_floor) * gj / (gj + o.gradient_floor)
        gu, gv = np.gradient(flow, axis=(1, 0))
        stretch = np.sqrt((gu * gu).sum(-1) + (gv * gv).sum(-1)) / o.deformation
        weight = (mass[..., None] * axis / (1.0 + stretch * stretch)[..., None]).astype(np.float32)
        return target, weight

    def _flow(self, feat_a: DisFeatures, feat_b: DisFeatures, init: np.ndarray) -> np.ndarray:
        """Flow a -> b at the flow resolution from an initial flow `init` (H, W, 2). Image b is first warped
        by `init`, so DIS only finds the residual: its translation-only patches are biased where the flow
        stretches them (the close road under forward motion), and the warp removes most of that stretch."""
        grid = pixel_coordinates(*init.shape[:2], np.float32)
        to = grid + init
        warped = cv2.remap(feat_b.gray, to[..., 0], to[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        residual = self._dis.calc(feat_a.gray, warped, None)
        at = grid + residual
        return residual + cv2.remap(init, at[..., 0], at[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def dense_flow(self, feat_i: DisFeatures, feat_j: DisFeatures, seed_ij: np.ndarray,
                   seed_ji: np.ndarray | None = None, first_row: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Flow i -> j at the flow resolution (H, W, 2) of the rows from `first_row` down (NaN above), seeded by
        BA-resolution coordinates `seed_ij` (and the flow back by `seed_ji`, else by the negated flow), and its
        forward-backward error (H, W) in flow pixels (inf where unknown)."""
        shape = feat_i.gray.shape
        offset = np.array([0.0, first_row], np.float32)
        init = self._seed(seed_ij, shape)[first_row:] + offset  # to absolute coordinates of image j

        def below(feat):
            return DisFeatures(np.ascontiguousarray(feat.gray[first_row:]), feat.gradient)

        forward = self._flow(below(feat_i), feat_j, np.ascontiguousarray(init)) - offset
        back_init = (-forward if seed_ji is None else self._seed(seed_ji, shape)[first_row:]) + offset
        backward = self._flow(below(feat_j), feat_i, np.ascontiguousarray(back_init)) - offset
        to = pixel_coordinates(*forward.shape[:2], np.float32) + forward  # rows relative to first_row
        back = cv2.remap(backward, to[..., 0], to[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=(np.inf, np.inf))
        flow = np.full(shape + (2,), np.nan, np.float32)
        error = np.full(shape, np.inf, np.float32)
        flow[first_row:] = forward
        error[first_row:] = _length(forward + back)
        return flow, error

    def match(self, feat_i: DisFeatures, feat_j: DisFeatures, seed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        forward = self._flow(feat_i, feat_j, self._seed(seed, feat_i.gray.shape))
        backward = self._flow(feat_j, feat_i, np.ascontiguousarray(-forward))
        return self._to_ba(forward, backward, feat_i, feat_j)

    def match_both(self, feat_i, feat_j, seed_ij, seed_ji):
        forward = self._flow(feat_i, feat_j, self._seed(seed_ij, feat_i.gray.shape))
        backward = self._flow(feat_j, feat_i, self._seed(seed_ji, feat_j.gray.shape))
        return self._to_ba(forward, backward, feat_i, feat_j) + self._to_ba(backward, forward, feat_j, feat_i)
