"""The picture of a run for the README and the docs: the map from above with the ground truth and the
estimate, the camera paths, and the map in perspective, from a run folder of `slam-prior run`.

The ground truth is read again from the dataset the run's config.yaml names; the estimate is aligned as
metrics.json says the run was scored; the map is map_mesh.ply, decimated.

    .venv/bin/python eval/plot_run_figure.py runs/readme_tum --out docs/images/run_tum_fr1_rpy.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import yaml

from slam_prior.commands.dataset_args import DATASET_SETTINGS, open_dataset_from_args
from slam_prior.errors import SlamPriorError
from slam_prior.evaluation.run_figure import RunView, draw_run_figure
from slam_prior.evaluation.trajectory import align
from slam_prior.io.trajectory import read_tum
from slam_prior.pipeline import ground_truth_at

TRIANGLES = 40_000  # of the decimated map mesh: a legible surface in a PNG of < 300 KB
PRIOR_NAMES = {"none": "monocular, Sim3-aligned", "gt": "the dataset's depth as the prior"}


def ground_truth_poses(settings: dict) -> tuple[list, str]:
    """Each frame's ground-truth pose (None where it has none) and the dataset's one-line description."""
    args = argparse.Namespace(**{name: settings.get(name) for name in DATASET_SETTINGS})
    args.dist = None if args.dist is None else tuple(args.dist)
    frames = open_dataset_from_args(args)
    return [frames[i].gt_pose for i in range(len(frames))], frames.describe().split(":")[0]


def load_run(run_dir: str | Path, triangles: int = TRIANGLES) -> RunView:
    """The run folder's map (its mesh, decimated to `triangles`), estimate and ground truth, in the frame of
    the first camera with ground truth."""
    import open3d as o3d

    run_dir = Path(run_dir)
    config = yaml.safe_load((run_dir / "config.yaml").read_text())
    metrics = json.loads((run_dir / "metrics.json").read_text())
    trajectory = read_tum(run_dir / "trajectory_tum.txt")
    poses, name = ground_truth_poses(config["dataset"])
    if len(poses) != len(trajectory):
        raise SlamPriorError(f"{run_dir}: {len(trajectory)} poses, but the dataset has {len(poses)} frames")
    gt, gt_frames = ground_truth_at(trajectory, poses)
    if gt is None:
        raise SlamPriorError(f"{run_dir}: the dataset has no ground truth to draw")
    est, fit = align(gt, trajectory.at(gt_frames).relative_to_first(), metrics["trajectory"]["align"])
    mesh = o3d.io.read_triangle_mesh(str(run_dir / "map_mesh.ply"))
    if len(mesh.triangles) > triangles:
        mesh = mesh.simplify_quadric_decimation(triangles)
    points = np.asarray(mesh.vertices, dtype=np.float64)
    to_first_gt = np.linalg.inv(trajectory.poses[gt_frames[0]])
    points = points @ to_first_gt[:3, :3].T + to_first_gt[:3, 3]
    points = fit.scale * points @ fit.rotation.T + fit.translation
    colours = np.asarray(mesh.vertex_colors) if mesh.has_vertex_colors() else np.full((len(points), 3), 0.6)
    return RunView(gt, est, points, np.clip(colours, 0.0, 1.0), title(name, config["prior"], metrics["trajectory"]),
                   np.asarray(mesh.triangles))


def title(name: str, prior: str, scores: dict) -> str:
    t_rel = "" if scores.get("t_rel") is None else f", KITTI t_rel {scores['t_rel']:.2f} %"
    return (f"{name}: prior {prior} ({PRIOR_NAMES.get(prior, 'metric, no alignment')}); "
            f"ATE {scores['ate_rmse']:.3f} m{t_rel}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="run folder of `slam-prior run` (with map_points.ply and metrics.json)")
    parser.add_argument("--out", required=True, help="PNG to write")
    parser.add_argument("--dpi", type=int, default=100)
    args = parser.parse_args(argv)
    try:
        path = draw_run_figure(load_run(args.run), args.out, dpi=args.dpi)
    except (SlamPriorError, OSError) as exc:
        print(f"plot_run_figure: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({path.stat().st_size // 1024} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
