"""Canonical-space training data from synthetic shards (see slam_prior/synthetic/shards.py).

Each sample is one frame of one clip, turned into a network input of `crop` = (H, W) pixels:

1. resize the image by s, with the intrinsics following exactly (`Pinhole.scale`):
   - CSTM_image (`mode="image"`): s = f_c / f, so that the resized focal is the canonical one;
   - CSTM_label (`mode="label"`) and no CSTM (`mode="none"`): s = the keep-ratio factor fitting the image
     into the model's inference input (`input_size`, default `crop`), so that training sees objects at
     the size inference will show them;
   with augmentation s is further multiplied by a factor drawn log-uniformly from `scale_jitter`;
2. canonical label = metric z-depth × f_c / f', f' the focal after resizing (so CSTM_image leaves the
   depth metric up to the jitter; `none` keeps it metric); depth and normals are resized by nearest
   neighbour;
3. a random (augmenting) or centred window of `crop`; where the image is smaller, padding with the
   mean colour and invalid labels;
4. with augmentation: horizontal flip (normal x and cx follow) and photometric jitter (brightness,
   contrast, saturation, gamma);
5. normalisation with the inference mean / std.

Depth metrics are scale-equivariant, so AbsRel and δ1 on canonical depths equal those in metres.
"""

from __future__ import annotations

import json
import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError
from slam_prior.io.shard_format import FORMAT, INDEX_FILE
from slam_prior.prior.canonical import CSTM_MODES, label_to_canonical
from slam_prior.prior.recipe import MEAN_RGB, STD_RGB, fit_scale


@dataclass(frozen=True)
class Augmentation:
    """Random changes of a training sample; `none()` for validation."""

    scale_jitter: tuple[float, float] = (0.8, 1.25)  # image resize factor range, log-uniform
    flip: float = 0.5  # probability of a horizontal flip
    brightness: float = 0.2  # ± fraction
    contrast: float = 0.2  # ± fraction
    saturation: float = 0.2  # ± fraction
    gamma: tuple[float, float] = (0.8, 1.25)

    @classmethod
    def none(cls) -> Augmentation:
        return cls((1.0, 1.0), 0.0, 0.0, 0.0, 0.0, (1.0, 1.0))


def read_index(shards: str | Path) -> list[dict]:
    """The clip entries of `shards/index.json`, each with its npz path under 'path'."""
    shards = Path(shards)
    index_path = shards / INDEX_FILE
    if not index_path.is_file():
        raise SlamPriorError(f"{shards}: no index.json; write shards with `slam-prior synth` or write_training_shards")
    index = json.loads(index_path.read_text())
    if index.get("format") != FORMAT:
        raise SlamPriorError(f"{index_path}: format {index.get('format')!r} is not {FORMAT!r}")
    clips = [dict(entry, path=str(shards / entry["file"]), frames=int(index["frames_per_clip"]))
             for entry in index["clips"] if (shards / entry["file"]).is_file()]
    if not clips:
        raise SlamPriorError(f"{shards}: index.json lists no clip file that exists")
    return clips


def split_clips(clips: list[dict], val_clips: int) -> tuple[list[dict], list[dict]]:
    """(training clips, the last `val_clips` clips held out for validation)."""
    if not 0 <= val_clips < len(clips):
        raise SlamPriorError(f"cannot hold out {val_clips} of {len(clips)} clips for validation; "
                             "write more clips or lower --val-clips")
    return clips[: len(clips) - val_clips], clips[len(clips) - val_clips :]


def photometric(rgb: np.ndarray, rng: np.random.Generator, aug: Augmentation) -> np.ndarray:
    """Brightness, contrast, saturation and gamma jitter of an H×W×3 uint8 image."""
    x = rgb.astype(np.float32) / 255.0
    x = x * (1 + rng.uniform(-aug.brightness, aug.brightness))
    mean = x.mean()
    x = (x - mean) * (1 + rng.uniform(-aug.contrast, aug.contrast)) + mean
    grey = x.mean(axis=2, keepdims=True)
    x = (x - grey) * (1 + rng.uniform(-aug.saturation, aug.saturation)) + grey
    x = np.clip(x, 0.0, 1.0) ** math.exp(rng.uniform(*np.log(aug.gamma)))
    return np.round(x * 255.0).astype(np.uint8)


def place(array: np.ndarray, crop: tuple[int, int], top: int, left: int, fill) -> np.ndarray:
    """The crop[0]×crop[1] window at (top, left) of `array`; negative offsets pad with `fill`."""
    h, w = crop
    out = np.empty((h, w) + array.shape[2:], dtype=array.dtype)
    out[...] = fill
    src_t, src_l = max(top, 0), max(left, 0)
    dst_t, dst_l = src_t - top, src_l - left
    rows = min(array.shape[0] - src_t, h - dst_t)
    cols = min(array.shape[1] - src_l, w - dst_l)
    out[dst_t : dst_t + rows, dst_l : dst_l + cols] = array[src_t : src_t + rows, src_l : src_l + cols]
    return out


def window_offset(size: int, crop: int, rng: np.random.Generator | None) -> int:
    """Top/left offset of the window: random when `rng` is given, else centred; negative means padding."""
    slack = size - crop
    if rng is None:
        return slack // 2 if slack >= 0 else -(-slack // 2)  # padding split as the inference recipe does
    return int(rng.integers(min(slack, 0), max(slack, 0) + 1))


def canonical_sample(rgb: np.ndarray, depth: np.ndarray, normal: np.ndarray, cam: Pinhole, crop: tuple[int, int],
                     mode: str, canonical_focal: float, aug: Augmentation,
                     rng: np.random.Generator | None,
                     input_size: tuple[int, int] | None = None) -> dict[str, np.ndarray]:
    """One frame (metres, camera-frame normals) → canonical network input and labels (numpy)."""
    if mode not in CSTM_MODES:
        raise SlamPriorError(f"unknown CSTM mode {mode!r}; use one of {CSTM_MODES}")
    fit = fit_scale((cam.height, cam.width), input_size or crop)
    scale = canonical_focal / cam.fx if mode == "image" else fit
    if rng is not None:
        scale *= math.exp(rng.uniform(*np.log(aug.scale_jitter)))
    cam = cam.scale(scale)
    size = (cam.width, cam.height)
    shrink = size[0] < rgb.shape[1]
    rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    depth = cv2.resize(depth, size, interpolation=cv2.INTER_NEAREST_EXACT)
    normal = cv2.resize(normal, size, interpolation=cv2.INTER_NEAREST_EXACT)
    top, left = window_offset(cam.height, crop[0], rng), window_offset(cam.width, crop[1], rng)
    cam = cam.crop(left, top, crop[1], crop[0])
    rgb = place(rgb, crop, top, left, np.round(MEAN_RGB).astype(np.uint8))
    depth = place(depth, crop, top, left, 0.0)
    normal = place(normal, crop, top, left, 0.0)
    if rng is not None and rng.random() < aug.flip:
        rgb, depth, normal = rgb[:, ::-1], depth[:, ::-1], normal[:, ::-1] * np.array([-1.0, 1.0, 1.0], np.float32)
        cam = Pinhole(cam.fx, cam.fy, cam.width - 1 - cam.cx, cam.cy, cam.width, cam.height)
    if rng is not None:
        rgb = photometric(rgb, rng, aug)
    image = (rgb.astype(np.float32) - np.array(MEAN_RGB, np.float32)) / np.array(STD_RGB, np.float32)
    canonical = label_to_canonical(depth, cam.fx, canonical_focal, mode).astype(np.float32)
    return {
        "image": np.ascontiguousarray(image.transpose(2, 0, 1)),
        "depth": np.ascontiguousarray(canonical[None]),
        "normal": np.ascontiguousarray(normal.transpose(2, 0, 1)),
        "intrinsics": np.array(cam.as_tuple(), np.float32),
    }


def has_normal_labels(clip: dict, unlabelled_driving: float) -> bool:
    """Whether the trainer may use a clip's normal labels: all indoor clips, and driving clips except a
    fraction `unlabelled_driving` chosen by their scene seed (the paper learns normals from depth-only
    data through the depth–normal consistency)."""
    return clip.get("scene") != "driving" or (int(clip.get("seed", 0)) % 1000) / 1000.0 >= unlabelled_driving


class ClipStore:
    """All frames of the given clips decoded once into memory, compactly: rgb uint8, depth float16 metres,
    normals int8 (×127). Random access then costs no decompression (an npz clip takes ~50 ms to read)."""

    def __init__(self, clips: list[dict]) -> None:
        # decompression releases the GIL: read the clips on all cores
        with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
            decoded = list(pool.map(self._read, [clip["path"] for clip in clips]))
        self.rgb, self.depth, self.normal, self.K = (list(arrays) for arrays in zip(*decoded, strict=True))

    @staticmethod
    def _read(path: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        try:
            with np.load(path) as data:
                rgb, depth, normal, k = data["rgb"], data["depth"], data["normal"], data["K"]
        except (OSError, KeyError, ValueError) as exc:
            raise SlamPriorError(f"{path}: cannot read training clip ({exc}); rewrite the shards") from exc
        depth = np.where(depth < 65000.0, depth, 0.0).astype(np.float16)
        return rgb, depth, np.round(normal.astype(np.float32) * 127.0).astype(np.int8), k

    def frame(self, c: int, f: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(rgb uint8, depth float32 metres, normals float32 of length 1 ± 1 % (int8 quantisation; the
        dataset renormalises them on the crop), K 3×3) of frame f of clip c."""
        return self.rgb[c][f], self.depth[c][f].astype(np.float32), self.normal[c][f] / np.float32(127.0), self.K[c]


class ShardDataset(Dataset):
    """Frames of synthetic training clips as canonical-space samples (a torch Dataset of tensor dicts).

    Each item: 'image' 3×H×W normalised, 'depth' 1×H×W canonical metres, 'depth_mask' 1×H×W bool (labels
    inside [min_depth, max_depth]), 'normal' 3×H×W, 'normal_mask' 1×H×W bool (False for the clips without
    normal labels, see `has_normal_labels`), 'intrinsics' 4 (fx, fy, cx, cy of the crop). Augmented items
    are drawn from (seed, epoch, index): call `set_epoch` each epoch. input_size: the model's inference
    input (H, W), default `crop` (see `canonical_sample`).
    """

    def __init__(self, clips: list[dict], crop: tuple[int, int], mode: str = "label",
                 canonical_focal: float = 1000.0, augmentation: Augmentation | None = None, seed: int = 0,
                 depth_range: tuple[float, float] = (0.1, 200.0), input_size: tuple[int, int] | None = None,
                 unlabelled_driving: float = 0.0):
        if not clips:
            raise SlamPriorError("training data: no clips given")
        self.items = [(c, f) for c, clip in enumerate(clips) for f in range(clip["frames"])]
        self.clips = clips
        self.crop = (int(crop[0]), int(crop[1]))
        self.input_size = tuple(int(v) for v in input_size) if input_size else self.crop
        self.mode = mode
        self.canonical_focal = float(canonical_focal)
        self.augmentation = augmentation
        self.seed = int(seed)
        self.depth_range = depth_range
        self.normal_labels = [has_normal_labels(clip, unlabelled_driving) for clip in clips]
        self.epoch = 0
        self.store = ClipStore(clips)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        c, f = self.items[index]
        rgb, depth, normal, k = self.store.frame(c, f)
        cam = Pinhole.from_K(k, depth.shape[1], depth.shape[0])
        rng = None if self.augmentation is None else np.random.default_rng([self.seed, self.epoch, index])
        sample = canonical_sample(rgb, depth, normal, cam, self.crop, self.mode, self.canonical_focal,
                                  self.augmentation or Augmentation.none(), rng, self.input_size)
        out = {k: torch.from_numpy(v) for k, v in sample.items()}
        # a sum of squares, not Tensor.norm: torch's CPU vector norm over the leading dim took 9 ms on a
        # 3×168×280 crop against 0.05 ms, over half of the data preparation of a sample
        length = (out["normal"] * out["normal"]).sum(dim=0, keepdim=True).sqrt()
        out["normal"] = torch.where(length > 0, out["normal"] / length.clamp_min(1e-6), 0.0)  # unit again
        low, high = self.depth_range
        out["depth_mask"] = (out["depth"] > low) & (out["depth"] < high)
        out["normal_mask"] = out["depth_mask"] & (length > 0.5)
        if not self.normal_labels[c]:
            out["normal_mask"] &= False
        return out
