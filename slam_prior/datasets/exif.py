"""Focal length in pixels from a photo's EXIF tags, for single images without intrinsics.

Two ways, in this order:
- FocalLengthIn35mmFilm (tag 0xA405): the focal length a 36×24 mm frame would need for the same field of
  view, defined on the diagonal (CIPA DC-008), so f_px = f35 · diag_px / 43.27 mm;
- FocalLength (0x920A, mm) with FocalPlaneXResolution (0xA20E, pixels per FocalPlaneResolutionUnit 0xA210:
  2 = inch, 3 = cm, 4 = mm) of the sensor image (PixelXDimension 0xA002 wide), rescaled to this image.
"""

from __future__ import annotations

import math
from pathlib import Path

FOCAL_35MM, FOCAL_LENGTH = 0xA405, 0x920A
PLANE_X_RESOLUTION, PLANE_UNIT, PIXEL_X_DIMENSION = 0xA20E, 0xA210, 0xA002
EXIF_IFD = 0x8769
MM_PER_UNIT = {2: 25.4, 3: 10.0, 4: 1.0, 5: 1e-3}  # FocalPlaneResolutionUnit codes
FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)


def exif_tags(path: str | Path) -> dict[int, object]:
    """The EXIF tags of an image (the Exif sub-IFD merged in); empty when it has none or is not a photo."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as image:
            exif = image.getexif()
            return {**dict(exif), **dict(exif.get_ifd(EXIF_IFD))}
    except (UnidentifiedImageError, OSError):
        return {}


def _number(value) -> float | None:
    try:
        number = float(value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return number if math.isfinite(number) and number > 0 else None


def focal_from_exif(path: str | Path, width: int, height: int) -> tuple[float, str] | None:
    """(focal length in pixels of this `width`×`height` image, which tags gave it), or None."""
    tags = exif_tags(path)
    f35 = _number(tags.get(FOCAL_35MM))
    if f35 is not None:
        return f35 * math.hypot(width, height) / FULL_FRAME_DIAGONAL_MM, f"FocalLengthIn35mmFilm {f35:g} mm"
    f_mm = _number(tags.get(FOCAL_LENGTH))
    resolution = _number(tags.get(PLANE_X_RESOLUTION))
    unit = MM_PER_UNIT.get(int(tags.get(PLANE_UNIT, 2) or 2))
    if f_mm is None or resolution is None or unit is None:
        return None
    pixels_per_mm = resolution / unit
    sensor_width = _number(tags.get(PIXEL_X_DIMENSION)) or width  # the image the resolution refers to
    return f_mm * pixels_per_mm * width / sensor_width, f"FocalLength {f_mm:g} mm, FocalPlaneXResolution"
