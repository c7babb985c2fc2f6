"""`slam-prior depth`: metric depth and normals for single images, and distances between pixels."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import cv2
import numpy as np

from slam_prior.camera import Pinhole
from slam_prior.commands.prior_args import add_prior_size_argument
from slam_prior.datasets.intrinsics import resolve_image_intrinsics
from slam_prior.errors import SlamPriorError
from slam_prior.io.atomic import atomic_write, atomic_write_text
from slam_prior.io.images import KITTI_DEPTH_SCALE, read_rgb, write_depth_png, write_normal_png, write_rgb
from slam_prior.metrology import measure_distance, parse_pixel_pair
from slam_prior.progress import Progress
from slam_prior.types import DepthPrediction

HELP = "predict metric depth and surface normals for images; measure distances between pixels"
log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("images", nargs="+", help="image files")
    parser.add_argument("--prior", required=True,
                        help="tiny-synth (shipped), metric3d-vit-small|large|giant2 (official, downloaded once) "
                             "or a checkpoint file (.pth)")
    parser.add_argument("--fx", type=float,
                        help="focal length in pixels (else intrinsics.yaml beside the image, else the photo's EXIF)")
    parser.add_argument("--fy", type=float)
    parser.add_argument("--cx", type=float)
    parser.add_argument("--cy", type=float)
    parser.add_argument("--measure", action="append", default=[], metavar="U1,V1:U2,V2",
                        help="print the distance in metres between the surfaces at two pixels (repeatable)")
    parser.add_argument("--out", help="folder for depth (16-bit PNG, value = m × 256, and .npy), normal and "
                                      "preview images and a coloured point cloud in metres (.ply); default: "
                                      "print measurements only")
    parser.add_argument("--device", default="cpu", help="cpu, cuda, cuda:1, mps")
    add_prior_size_argument(parser)


def depth_preview(depth: np.ndarray) -> np.ndarray:
    """Colour-mapped inverse depth (RGB uint8); invalid pixels black."""
    valid = depth > 0
    inv = np.zeros_like(depth)
    inv[valid] = 1.0 / depth[valid]
    if valid.any():
        lo, hi = np.percentile(inv[valid], [2, 98])
        inv = np.clip((inv - lo) / max(hi - lo, 1e-9), 0, 1)
    colour = cv2.applyColorMap((inv * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
    return np.where(valid[..., None], colour, 0).astype(np.uint8)


def depth_point_cloud(depth: np.ndarray, rgb: np.ndarray, intrinsics: Pinhole):
    """Open3D point cloud of the valid depth pixels: camera-frame points in metres, colours of the image."""
    import open3d as o3d

    valid = depth > 0
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(intrinsics.unproject_depth(depth)[valid])
    cloud.colors = o3d.utility.Vector3dVector(rgb[valid].astype(np.float64) / 255.0)
    return cloud


def write_outputs(out: Path, stem: str, prediction: DepthPrediction, rgb: np.ndarray, intrinsics: Pinhole) -> None:
    """Depth (PNG, .npy, preview), normals (PNG, preview) and the coloured point cloud `STEM_points.ply`."""
    from slam_prior.mapping.export import write_point_cloud

    write_depth_png(out / f"{stem}_depth.png", prediction.depth, KITTI_DEPTH_SCALE)
    write_point_cloud(out / f"{stem}_points.ply", depth_point_cloud(prediction.depth, rgb, intrinsics))
    atomic_write(out / f"{stem}_depth.npy", lambda tmp: np.save(tmp, prediction.depth))
    write_rgb(out / f"{stem}_depth_preview.png", depth_preview(prediction.depth))
    if prediction.normal is not None:
        write_normal_png(out / f"{stem}_normal.png", prediction.normal)
        write_rgb(out / f"{stem}_normal_preview.png", ((prediction.normal + 1) * 127.5).astype(np.uint8))


def run(args: argparse.Namespace) -> int:
    measurements = [parse_pixel_pair(m) for m in args.measure]
    from slam_prior.prior import DepthPrior

    prior = DepthPrior.load(args.prior, device=args.device, input_size=args.prior_size)
    out = Path(args.out) if args.out else None
    summary = []
    for path in Progress(args.images, desc="depth", unit="image", enabled=len(args.images) > 1):
        path = Path(path)
        rgb = read_rgb(path)
        options = {"fx": args.fx, "fy": args.fy, "cx": args.cx, "cy": args.cy}
        intrinsics, source = resolve_image_intrinsics(options, path, rgb.shape[1], rgb.shape[0])
        prediction = prior.infer(rgb, intrinsics)
        valid = prediction.depth[prediction.depth > 0]
        if valid.size == 0:
            raise SlamPriorError(f"{path}: the prior predicted no valid depth")
        entry = {"image": str(path), "fx": intrinsics.fx, "intrinsics_from": source,
                 "depth_median_m": float(np.median(valid)),
                 "depth_range_m": [float(valid.min()), float(valid.max())], "measurements": []}
        print(f"{path.name}: median depth {entry['depth_median_m']:.2f} m "
              f"(range {valid.min():.2f}–{valid.max():.2f} m; fx {intrinsics.fx:.1f} px from {source})")
        for a, b in measurements:
            metres = measure_distance(prediction.depth, intrinsics, a, b)
            entry["measurements"].append({"from": a, "to": b, "distance_m": metres})
            print(f"  distance ({a[0]:g}, {a[1]:g}) – ({b[0]:g}, {b[1]:g}): {metres:.3f} m")
        if out is not None:
            write_outputs(out, path.stem, prediction, rgb, intrinsics)
        summary.append(entry)
    if out is not None:
        atomic_write_text(out / "depth_summary.json", json.dumps(summary, indent=2))
        print(f"wrote {out}")
    return 0
