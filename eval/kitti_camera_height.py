"""The KITTI cameras' height above the road, measured on the LiDAR depth of the real KITTI frames in
../shared/data/real/kitti_demo: the checked value of the 1.65 m that `--camera-height` takes for KITTI.

Per frame: the LiDAR pixels below the principal point closer than `--max-depth` metres, unprojected with the
frame's intrinsics (OpenCV camera: y down); the road plane by Open3D's RANSAC (`segment_plane`, inliers within
`--inlier-m`), refined by least squares on its inliers (the smallest singular vector); its normal must be within
15° of the camera's down axis. Reported: the camera's distance from the plane, the plane's forward tilt, and the
same restricted to the inliers closer than 10 and 15 m.

    .venv/bin/python eval/kitti_camera_height.py --results eval/results/ground_accuracy_lidar.md
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import open3d as o3d

sys.path.insert(0, str(Path(__file__).resolve().parent))

from depth_benchmark import real_frames  # noqa: E402

from slam_prior.evaluation.report import markdown_header, script_command  # noqa: E402
from slam_prior.io.atomic import atomic_write_text  # noqa: E402
from slam_prior.io.shared_data import shared_dir  # noqa: E402

MAX_TILT = 15.0  # degrees between the road's normal and the camera's down axis


def least_squares_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """(unit normal pointing down, i.e. +y, and distance from the camera) of the plane n·X = h through points
    (N, 3) in the least-squares sense."""
    centre = points.mean(axis=0)
    normal = np.linalg.svd(points - centre, full_matrices=False)[2][2]
    normal = normal if normal[1] > 0 else -normal
    return normal, float(normal @ centre)


def road_plane(points: np.ndarray, inlier_m: float) -> np.ndarray | None:
    """The RANSAC inliers (N,) bool of the dominant plane among points (N, 3), or None when it is no road."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    o3d.utility.random.seed(0)
    model, inliers = cloud.segment_plane(inlier_m, 3, 2000)
    normal = np.asarray(model[:3]) / np.linalg.norm(model[:3])
    if np.degrees(np.arccos(abs(normal[1]))) > MAX_TILT:
        return None
    mask = np.zeros(len(points), bool)
    mask[inliers] = True
    return mask


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--real-root", type=Path, default=shared_dir() / "data" / "real")
    parser.add_argument("--max-depth", type=float, default=25.0, help="m: farther LiDAR points are left out")
    parser.add_argument("--inlier-m", type=float, default=0.05, help="m from the plane for a RANSAC inlier")
    parser.add_argument("--results", type=Path)
    args = parser.parse_args(argv)
    text = markdown_header("The KITTI cameras' height above the road, from LiDAR",
                           script_command("eval/kitti_camera_height.py", argv))
    text += ("| frame | LiDAR points used | road inliers | height m | forward tilt ° | height, inliers < 10 m | "
             "height, inliers < 15 m |\n| --- | ---: | ---: | ---: | ---: | ---: | ---: |\n")
    heights = []
    for frame in real_frames(args.real_root, "kitti"):
        camera, depth = frame.intrinsics, frame.gt_depth
        v, u = np.nonzero((depth > 0) & (depth < args.max_depth))
        below = v > camera.cy
        uv = np.stack([u[below], v[below]], axis=1).astype(np.float64)
        points = camera.unproject(uv, depth[v[below], u[below]].astype(np.float64))
        inliers = road_plane(points, args.inlier_m)
        name = Path(frame.source).name
        if inliers is None:
            text += f"| {name} | {len(points)} | no road plane | - | - | - | - |\n"
            continue
        road = points[inliers]
        normal, height = least_squares_plane(road)
        near = [least_squares_plane(road[road[:, 2] < limit])[1] for limit in (10.0, 15.0)]
        heights.append(height)
        line = (f"| {name} | {len(points)} | {len(road)} | {height:.3f} | {np.degrees(np.arcsin(normal[2])):+.2f} | "
                f"{near[0]:.3f} | {near[1]:.3f} |")
        print(line, flush=True)
        text += line + "\n"
    if heights:
        text += f"\nMedian height: {np.median(heights):.3f} m over {len(heights)} frames.\n"
    if args.results:
        atomic_write_text(args.results, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
