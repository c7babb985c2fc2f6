"""A small analytic street for SLAM tests: textured ground and two walls, exact depth and poses.

Kept inside the tests so the SLAM tests depend on nothing but the SLAM; rendered by ray–plane
intersection in numpy (a few milliseconds a frame at 640×192).
"""

from __future__ import annotations

import cv2
import numpy as np

from slam_prior.camera import Pinhole
from slam_prior.slam.correspondence import CorrespondenceSource
from slam_prior.types import Frame

CAMERA = Pinhole(370.0, 370.0, 319.5, 95.5, 640, 192)
FAR = 150.0  # metres; rays that hit nothing closer see a flat sky (depth 0)


def _texture(seed: int) -> np.ndarray:
    """Periodic multi-octave grey noise, 512×512 texels."""
    rng = np.random.default_rng(seed)
    tex = np.zeros((512, 512), np.float32)
    for octave, amp in ((8, 1.0), (32, 0.6), (128, 0.4)):
        grid = rng.standard_normal((octave, octave)).astype(np.float32)
        tex += amp * cv2.resize(np.tile(grid, (3, 3)), (1536, 1536), interpolation=cv2.INTER_CUBIC)[512:1024, 512:1024]
    tex = (tex - tex.mean()) / tex.std()
    return np.clip(128 + 45 * tex, 0, 255).astype(np.float32)


def _bilinear_wrap(tex: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear lookup with wrap-around at texel coordinates (u, v)."""
    u0, v0 = np.floor(u).astype(int), np.floor(v).astype(int)
    fu, fv = (u - u0).astype(np.float32), (v - v0).astype(np.float32)
    n = tex.shape[0]
    a, b = tex[v0 % n, u0 % n], tex[v0 % n, (u0 + 1) % n]
    c, d = tex[(v0 + 1) % n, u0 % n], tex[(v0 + 1) % n, (u0 + 1) % n]
    return (a * (1 - fu) + b * fu) * (1 - fv) + (c * (1 - fu) + d * fu) * fv


class Street:
    """Ground at y = +1.5 m (camera y points down) and walls at x = ±6 m, in the world frame; with `rise`
    (z0, κ) the ground rises from z = z0 on into a vertical curve, y = 1.5 − κ·(z − z0)²/2."""

    def __init__(self, seed: int = 0, texels_per_metre: float = 12.0, flat: bool = False,
                 rise: tuple[float, float] | None = None):
        self.textures = [_texture(seed + k) for k in range(3)]
        self.scale = texels_per_metre
        self.flat = flat
        self.rise = rise

    def ground_y(self, z: np.ndarray) -> np.ndarray:
        """The ground's y (m, down) at z."""
        if self.rise is None:
            return np.full_like(z, 1.5, dtype=np.float64)
        z0, kappa = self.rise
        return 1.5 - kappa * np.maximum(z - z0, 0.0) ** 2 / 2

    def _ground_hit(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Ray parameter t > 0 where the rays o + t·d meet the ground (inf: nowhere)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (1.5 - o[1]) / d[:, 1]
        flat_part = np.isfinite(t) & (t > 0)
        if self.rise is None:
            return np.where(flat_part, t, np.inf)
        z0, kappa = self.rise
        flat_part &= o[2] + np.nan_to_num(t) * d[:, 2] <= z0
        # o_y + t·d_y = 1.5 − κ/2·(o_z + t·d_z − z0)²: a·t² + b·t + c = 0
        a = kappa / 2 * d[:, 2] ** 2
        b = d[:, 1] + kappa * d[:, 2] * (o[2] - z0)
        c = o[1] - 1.5 + kappa / 2 * (o[2] - z0) ** 2
        root = np.sqrt(np.maximum(b * b - 4 * a * c, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            roots = np.stack([(-b - root) / (2 * a), (-b + root) / (2 * a)])
        curved = (b * b - 4 * a * c >= 0) & (roots > 0) & (o[2] + roots * d[:, 2] > z0)
        curved_t = np.where(curved, roots, np.inf).min(0)
        return np.where(flat_part, t, curved_t)

    def render(self, T_wc: np.ndarray, camera: Pinhole = CAMERA,
               car: tuple[float, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """RGB uint8 (H, W, 3) and z-depth float32 (H, W) of the camera with pose T_wc; `car` (x, z): the centre
        of a textured board 3 m wide and 2.5 m tall standing on the ground across the street (a moving object
        when it changes from frame to frame)."""
        rays_c = camera.rays().reshape(-1, 3)
        d = rays_c @ T_wc[:3, :3].T
        o = T_wc[:3, 3]
        best = np.full(len(d), np.inf)
        grey = np.full(len(d), 150.0, np.float32)
        planes = [(1, 1.5, (0, 2), 0), (0, -6.0, (2, 1), 1), (0, 6.0, (2, 1), 2)]
        if car is not None:
            planes.append((2, car[1], (0, 1), 1))
        for axis, offset, uv_axes, tex in planes:
            with np.errstate(divide="ignore", invalid="ignore"):
                t = self._ground_hit(o, d) if axis == 1 else (offset - o[axis]) / d[:, axis]
            hit = (t > 0) & (t < best) & np.isfinite(t)
            if axis == 2:  # the car: only its rectangle
                p = o + np.nan_to_num(t)[:, None] * d
                hit &= (np.abs(p[:, 0] - car[0]) < 1.5) & (p[:, 1] > -1.0) & (p[:, 1] < 1.5)
            best[hit] = t[hit]
            p = o + t[hit, None] * d[hit]
            if not self.flat:
                shift = car[0] if axis == 2 else 0.0  # the car's texture moves with it
                u = ((p[:, uv_axes[0]] - shift) * self.scale) % 512
                v = (p[:, uv_axes[1]] * self.scale) % 512
                grey[hit] = _bilinear_wrap(self.textures[tex], u, v)
        depth = np.where(best * rays_c[:, 2] < FAR, best * rays_c[:, 2], 0.0)
        grey[depth == 0] = 200.0
        if self.flat:
            grey[:] = 128.0
        rgb = np.repeat(np.clip(grey, 0, 255).astype(np.uint8)[:, None], 3, axis=1)
        h, w = camera.height, camera.width
        return rgb.reshape(h, w, 3), depth.reshape(h, w).astype(np.float32)


def pose(x: float, z: float, yaw: float = 0.0, pitch: float = 0.0) -> np.ndarray:
    """T_wc of a camera at (x, 0, z) turned by `yaw` about the vertical (y) axis, then `pitch` about x."""
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    T = np.eye(4)
    T[:3, :3] = Ry @ Rx
    T[:3, 3] = [x, 0.0, z]
    return T


def drive(n: int, speed: float = 8.0, fps: float = 10.0, sway: float = 0.6) -> np.ndarray:
    """(n, 4, 4) T_wc down the street at `speed` m/s with a gentle lateral sway and heading change."""
    t = np.arange(n) / fps
    x = sway * np.sin(0.5 * t)
    yaw = 0.5 * sway * 0.5 * np.cos(0.5 * t) / speed * 4
    return np.stack([pose(xi, speed * ti, yi) for xi, ti, yi in zip(x, t, yaw, strict=True)])


def drive_over(street: Street, n: int, speed: float = 8.0, fps: float = 10.0) -> np.ndarray:
    """(n, 4, 4) T_wc of a camera 1.5 m above the street's ground along its normal, pitched with its slope, driving
    up the street at `speed` m/s (a car on its wheels)."""
    z = speed * np.arange(n) / fps
    if street.rise is None:
        slope = np.zeros(n)
    else:
        slope = street.rise[1] * np.maximum(z - street.rise[0], 0.0)  # rise per metre
    pitch = np.arctan(slope)
    out = []
    for zi, p in zip(z, pitch, strict=True):
        T = pose(0.0, zi, pitch=p)
        T[:3, 3] = [0.0, street.ground_y(np.array([zi]))[0], zi] + 1.5 * np.array([0.0, -np.cos(p), -np.sin(p)])
        out.append(T)
    return np.stack(out)


def frames(street: Street, poses: np.ndarray, fps: float = 10.0, camera: Pinhole = CAMERA) -> list[Frame]:
    out = []
    for i, T in enumerate(poses):
        rgb, depth = street.render(T, camera)
        out.append(Frame(index=i, timestamp=i / fps, rgb=rgb, intrinsics=camera, gt_depth=depth, gt_pose=T))
    return out


class ExactMatches(CorrespondenceSource):
    """Correspondence source that knows the truth: exact target coordinates from ground-truth poses and
    depths (full weight where the point is visible). Frames must be tracked in the order given."""

    def __init__(self, frame_list: list[Frame], ba_stride: int = 8):
        import torch

        from slam_prior.geometry import lie

        self.frames = frame_list
        self.stride = ba_stride
        self.calls = 0
        cam = frame_list[0].intrinsics
        self.ba_camera = cam.resize(cam.width // ba_stride, cam.height // ba_stride)
        self.poses = lie.from_matrix(torch.from_numpy(np.linalg.inv(np.stack([f.gt_pose for f in frame_list]))))
        size = self.ba_camera.size
        disps = []
        for f in frame_list:
            valid = (f.gt_depth > 0).astype(np.float64)
            inv = np.where(f.gt_depth > 0, 1.0 / np.maximum(f.gt_depth, 1e-9), 0.0)
            mass = cv2.resize(valid, size, interpolation=cv2.INTER_AREA)
            mean = cv2.resize(inv, size, interpolation=cv2.INTER_AREA) / np.maximum(mass, 1e-9)
            disps.append(np.where(mass > 0.99, mean, 0.0))
        self.disps = torch.from_numpy(np.stack(disps))

    def features(self, rgb):
        self.calls += 1
        return self.calls - 1

    def texture(self, feat) -> float:
        return 100.0

    def match(self, i, j, seed):
        import torch

        from slam_prior.geometry.projective import reproject

        rep = reproject(self.poses, self.disps.clamp(min=1e-6), torch.tensor(self.ba_camera.as_tuple()).double(),
                        torch.tensor([i]), torch.tensor([j]))
        c = rep.coords[0].numpy().astype(np.float32)
        w, h = self.ba_camera.size
        ok = rep.valid[0].numpy() & (self.disps[i].numpy() > 0)
        ok &= (c[..., 0] >= 0) & (c[..., 0] <= w - 1) & (c[..., 1] >= 0) & (c[..., 1] <= h - 1)
        return c, np.repeat(ok[..., None], 2, axis=-1).astype(np.float32)


def speeding_up(slow: float = 6.0, fast: float = 24.0, n_slow: int = 5, n: int = 16, fps: float = 10.0) -> np.ndarray:
    """(n, 4, 4) T_wc down the street at `slow` m/s for `n_slow` frames, then at `fast`, with a lateral sway."""
    speeds = np.array([slow] * n_slow + [fast] * (n - n_slow))
    z = np.concatenate([[0.0], np.cumsum(speeds[:-1]) / fps])
    return np.stack([pose(0.3 * np.sin(0.5 * i), zi) for i, zi in enumerate(z)])


# SlamConfig settings for `speeding_up`: keyframes by the matched share only and no guess confirmed, so that a frame
# whose match to the last keyframe weakens fails
WEAKENING = {"height": 96, "keyframe_flow": 1e9, "keyframe_matched": 0.25, "min_explained": 0.99}
