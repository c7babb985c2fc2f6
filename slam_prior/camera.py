"""Pinhole intrinsics with resize / crop / pad (and their exact inverses), projection and unprojection.

Conventions: pixels, OpenCV camera frame (x right, y down, z forward), z-depth. Pixel (u, v) = (0, 0)
is the *centre* of the top-left pixel, so a resize by s maps a coordinate as u' = (u + 0.5)·s − 0.5.

Intrinsics travel as a `Pinhole` between modules and in numpy code; torch kernels take the tensor
[fx, fy, cx, cy] (`Pinhole.as_tensor`; B×4 for a batch of cameras in training). Pixel grids and rays:
`pixel_coordinates` / `Pinhole.ray_axes` here, `geometry.projective.pixel_grid` / `normalized_coordinates`
for torch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from slam_prior.errors import SlamPriorError

# OpenCV's lens models: the standard (radial-tangential) one with k1 k2 p1 p2 [k3 [k4 k5 k6]] (ROS plumb_bob: 5,
# rational_polynomial: 8), and the fisheye (equidistant) one with k1 k2 k3 k4 (ROS and EuRoC "equidistant").
DISTORTION_LENGTHS = (0, 4, 5, 8)
FISHEYE_LENGTH = 4


def pixel_coordinates(height: int, width: int, dtype=np.float64) -> np.ndarray:
    """(H, W, 2) pixel-centre coordinates (u, v) of an H × W image (numpy; the torch twin is
    `geometry.projective.pixel_grid`)."""
    u, v = np.meshgrid(np.arange(width, dtype=dtype), np.arange(height, dtype=dtype))
    return np.stack([u, v], axis=-1)


@dataclass(frozen=True)
class Pinhole:
    """Pinhole intrinsics in pixels of an image of `width` × `height` pixels, optionally with the lens
    distortion of the raw images (OpenCV coefficients k1 k2 p1 p2 [k3], in normalised coordinates, so they
    do not change under resize or crop); with `fisheye` they are the four of OpenCV's fisheye model. Loaders
    undistort frames on load (`undistorted()` is the camera the frames then have); everything downstream sees
    a distortion-free pinhole."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    dist: tuple[float, ...] = ()
    fisheye: bool = False

    def __post_init__(self) -> None:
        self._check_distortion()
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            try:
                ok = math.isfinite(float(value))
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise SlamPriorError(f"intrinsics: {name}={value!r} is not a finite number; pass pixel units")
            object.__setattr__(self, name, float(value))
        if self.fx <= 0 or self.fy <= 0:
            raise SlamPriorError(
                f"intrinsics: focal lengths must be positive, got fx={self.fx}, fy={self.fy}; pass pixels"
            )
        for name in ("width", "height"):
            value = getattr(self, name)
            if int(value) != value or int(value) <= 0:
                raise SlamPriorError(f"intrinsics: {name}={value!r} must be a positive whole number of pixels")
            object.__setattr__(self, name, int(value))

    def _check_distortion(self) -> None:
        try:
            dist = tuple(float(d) for d in self.dist)
        except (TypeError, ValueError):
            raise SlamPriorError(f"intrinsics: distortion {self.dist!r} must be numbers k1 k2 p1 p2 [k3]") from None
        if not all(math.isfinite(d) for d in dist):
            raise SlamPriorError(f"intrinsics: distortion {self.dist!r} must be finite numbers")
        if self.fisheye and len(dist) not in (0, FISHEYE_LENGTH):
            raise SlamPriorError(f"intrinsics: fisheye distortion is 4 numbers k1 k2 k3 k4 (OpenCV), got {self.dist!r}")
        if len(dist) not in DISTORTION_LENGTHS:
            raise SlamPriorError(
                f"intrinsics: distortion must be 4, 5 or 8 finite numbers k1 k2 p1 p2 [k3 [k4 k5 k6]] (OpenCV), "
                f"got {self.dist!r}"
            )
        object.__setattr__(self, "dist", dist if any(dist) else ())
        object.__setattr__(self, "fisheye", bool(self.fisheye) and bool(self.dist))

    @property
    def distorted(self) -> bool:
        return bool(self.dist)

    def undistorted(self) -> Pinhole:
        """The same intrinsics without lens distortion: the camera of the undistorted images."""
        return replace(self, dist=(), fisheye=False)

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_K(cls, K: np.ndarray, width: int, height: int) -> Pinhole:
        """From a 3×3 camera matrix (skew must be zero)."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise SlamPriorError(f"intrinsics: K must be 3×3, got shape {K.shape}")
        if abs(K[0, 1]) > 1e-9:
            raise SlamPriorError(f"intrinsics: skewed camera matrices are not supported (K[0,1]={K[0, 1]})")
        return cls(K[0, 0], K[1, 1], K[0, 2], K[1, 2], width, height)

    @classmethod
    def coerce(cls, intrinsics, width: int, height: int) -> Pinhole:
        """Accept a `Pinhole` or an (fx, fy, cx, cy) sequence for an image of the given size."""
        if isinstance(intrinsics, Pinhole):
            if (intrinsics.width, intrinsics.height) != (width, height):
                raise SlamPriorError(
                    f"intrinsics are for a {intrinsics.width}×{intrinsics.height} image but the image is "
                    f"{width}×{height}; rescale them with Pinhole.resize"
                )
            return intrinsics
        values = np.asarray(intrinsics, dtype=np.float64).ravel()
        if values.shape != (4,):
            raise SlamPriorError(f"intrinsics must be a Pinhole or (fx, fy, cx, cy), got {intrinsics!r}")
        return cls(*values.tolist(), width=width, height=height)

    # ----------------------------------------------------------------- views
    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.width, self.height

    def as_tuple(self) -> tuple[float, float, float, float]:
        return self.fx, self.fy, self.cx, self.cy

    def as_tensor(self, dtype=None):
        """torch tensor (4,) [fx, fy, cx, cy], the form the torch geometry takes (default float64)."""
        import torch

        return torch.tensor(self.as_tuple(), dtype=dtype or torch.float64)

    # ----------------------------------------------------------------- image operations
    def resize(self, width: int, height: int) -> Pinhole:
        """Intrinsics of the image resized to `width` × `height` (half-pixel-centre convention)."""
        sx, sy = width / self.width, height / self.height
        return replace(self, fx=self.fx * sx, fy=self.fy * sy, cx=(self.cx + 0.5) * sx - 0.5,
                       cy=(self.cy + 0.5) * sy - 0.5, width=width, height=height)

    def scale(self, factor: float) -> Pinhole:
        """Resize by `factor`; the new size is rounded to whole pixels and the intrinsics follow exactly."""
        return self.resize(max(1, round(self.width * factor)), max(1, round(self.height * factor)))

    def subsample(self, step: int) -> Pinhole:
        """Intrinsics of `image[::step, ::step]`: it keeps the pixels u = 0, step, 2·step…, so u' = u / step
        (unlike an area resize, whose pixels are block centres)."""
        return replace(self, fx=self.fx / step, fy=self.fy / step, cx=self.cx / step, cy=self.cy / step,
                       width=-(-self.width // step), height=-(-self.height // step))

    def crop(self, left: int, top: int, width: int, height: int) -> Pinhole:
        """Intrinsics of the window [left, left+width) × [top, top+height). Inverse: `pad`."""
        return replace(self, cx=self.cx - left, cy=self.cy - top, width=width, height=height)

    def pad(self, left: int, top: int, right: int, bottom: int) -> Pinhole:
        """Intrinsics after adding borders. Inverse: `crop(left, top, width, height)`."""
        return replace(self, cx=self.cx + left, cy=self.cy + top, width=self.width + left + right,
                       height=self.height + top + bottom)

    # ----------------------------------------------------------------- geometry
    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame points (..., 3) in metres -> pixels (..., 2) and z-depth (...)."""
        points = np.asarray(points, dtype=np.float64)
        z = points[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx * points[..., 0] / z + self.cx
            v = self.fy * points[..., 1] / z + self.cy
        return np.stack([u, v], axis=-1), z

    def unproject(self, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) and z-depth (...) in metres -> camera-frame points (..., 3)."""
        uv = np.asarray(uv, dtype=np.float64)
        depth = np.asarray(depth, dtype=np.float64)
        x = (uv[..., 0] - self.cx) / self.fx * depth
        y = (uv[..., 1] - self.cy) / self.fy * depth
        return np.stack([x, y, depth], axis=-1)

    def pixel_grid(self) -> np.ndarray:
        """(H, W, 2) array of pixel-centre coordinates (u, v)."""
        return pixel_coordinates(self.height, self.width)

    def ray_axes(self, dtype=np.float64) -> tuple[np.ndarray, np.ndarray]:
        """The separable rays: x = (u − cx)/fx of every column (1, W) and y = (v − cy)/fy of every row (H, 1)."""
        x = (np.arange(self.width, dtype=dtype) - self.cx) / self.fx
        y = (np.arange(self.height, dtype=dtype) - self.cy) / self.fy
        return x[None, :], y[:, None]

    def rays(self) -> np.ndarray:
        """(H, W, 3) camera-frame rays with z = 1 through each pixel centre."""
        x, y = self.ray_axes()
        shape = (self.height, self.width)
        return np.stack([np.broadcast_to(x, shape), np.broadcast_to(y, shape), np.ones(shape)], axis=-1)

    def unproject_depth(self, depth: np.ndarray) -> np.ndarray:
        """A z-depth map (H, W) in metres -> camera-frame point map (H, W, 3)."""
        depth = np.asarray(depth)
        if depth.shape != (self.height, self.width):
            raise SlamPriorError(
                f"depth map is {depth.shape[1::-1]} (w×h) but the intrinsics are for {self.width}×{self.height}"
            )
        return self.rays() * depth[..., None]
