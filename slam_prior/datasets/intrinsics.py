"""Intrinsics for loaders without a calibration file: options (--fx --fy --cx --cy [--dist]) or an
`intrinsics.yaml|json` file beside the data with keys fx, fy, cx, cy (optionally width, height and dist,
the OpenCV distortion coefficients [k1, k2, p1, p2] or [k1, k2, p1, p2, k3])."""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError

INTRINSICS_FILES = ("intrinsics.yaml", "intrinsics.yml", "intrinsics.json")


def _read_file(path: Path) -> dict:
    try:
        text = path.read_text()
        data = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (OSError, ValueError, yaml.YAMLError) as exc:
        raise SlamPriorError(f"{path}: cannot parse intrinsics file ({exc})") from None
    if not isinstance(data, dict) or not {"fx", "fy", "cx", "cy"} <= set(data):
        raise SlamPriorError(f"{path}: intrinsics file needs keys fx, fy, cx, cy (pixels)")
    return data


def intrinsics_from_options(options: dict, width: int, height: int) -> Pinhole | None:
    """Pinhole from fx [fy cx cy] options (fy defaults to fx, (cx, cy) to the image centre), or None."""
    if options.get("fx") is None:
        return None
    fx = options["fx"]
    fy = options.get("fy") if options.get("fy") is not None else fx
    cx = options.get("cx") if options.get("cx") is not None else (width - 1) / 2
    cy = options.get("cy") if options.get("cy") is not None else (height - 1) / 2
    try:
        return Pinhole(fx, fy, cx, cy, width=width, height=height, dist=tuple(options.get("dist") or ()))
    except SlamPriorError as exc:
        raise SlamPriorError(f"options --fx/--fy/--cx/--cy/--dist: {exc}") from None


def resolve_intrinsics(options: dict, folder: Path, width: int, height: int) -> Pinhole:
    """Intrinsics from options, else from an intrinsics file in `folder`, for a `width`×`height` image."""
    from_options = intrinsics_from_options(options, width, height)
    if from_options is not None:
        return from_options
    files = [folder / name for name in INTRINSICS_FILES if (folder / name).is_file()]
    if not files:
        raise SlamPriorError(
            f"{folder}: no intrinsics; pass --fx (and --fy --cx --cy) or put intrinsics.yaml with "
            f"fx, fy, cx, cy in pixels beside the images"
        )
    data = _read_file(files[0])
    for key, actual in (("width", width), ("height", height)):
        if key in data and int(data[key]) != actual:
            raise SlamPriorError(f"{files[0]}: intrinsics are for {key} {data[key]} but the images have {actual}")
    dist = options.get("dist") or data.get("dist") or ()
    try:
        return Pinhole(data["fx"], data["fy"], data["cx"], data["cy"], width=width, height=height,
                       dist=tuple(dist) if isinstance(dist, list | tuple) else dist)
    except SlamPriorError as exc:
        raise SlamPriorError(f"{files[0]}: {exc}") from None


def resolve_image_intrinsics(options: dict, image: Path, width: int, height: int) -> tuple[Pinhole, str]:
    """(intrinsics of one photo, where they came from): options, else an intrinsics file beside it, else its
    EXIF focal length (principal point at the centre)."""
    from slam_prior.datasets.exif import focal_from_exif

    if options.get("fx") is not None or any((image.parent / n).is_file() for n in INTRINSICS_FILES):
        return resolve_intrinsics(options, image.parent, width, height), "options / intrinsics file"
    found = focal_from_exif(image, width, height)
    if found is None:
        raise SlamPriorError(
            f"{image}: no intrinsics: pass --fx (and --fy --cx --cy) in pixels, put intrinsics.yaml with fx, fy, "
            "cx, cy beside the image, or use a photo whose EXIF has FocalLengthIn35mmFilm or FocalLength with "
            "FocalPlaneXResolution"
        )
    focal, source = found
    return Pinhole(focal, focal, (width - 1) / 2, (height - 1) / 2, width, height), f"EXIF {source}"
