"""Metric scale from the camera's height above the road (`--camera-height`), with no depth prior, on the real
KITTI odometry heads of ../shared/data/real (cameras 1.65 m above the road): ATE with no alignment of any kind
(against the path length), the scale a Sim3 fit would apply, the keyframes with an accepted road plane, the
camera height the BA ends with, and the time the road planes take against the tracking; the monocular run
(Sim3-aligned) beside it. `--flow-strides 2 1` also runs the BA's flow at the working resolution. `--demo` adds
the demo drive (runs/demo, made by scripts/demo.sh) with and without `tiny-synth`, its camera height measured
from the ground-truth depth of its first frame.

    .venv/bin/python eval/bench_ground.py --results eval/results/camera_height.md [--demo]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from slam_prior.datasets import open_dataset
from slam_prior.evaluation.report import markdown_header, script_command
from slam_prior.evaluation.trajectory import align
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.shared_data import shared_dir
from slam_prior.pipeline import PipelineOptions, run_pipeline
from slam_prior.slam import SlamConfig

REAL = shared_dir() / "data" / "real" / "kitti_odometry_slices" / "sequences"
KITTI_CAMERA_HEIGHT = 1.65  # m, KITTI's published mounting height of its cameras


DEMO = Path("runs/demo/data/sequences/00")


FINDINGS = """
## What the numbers say

- The road planes themselves are close to the truth when the flow is at the working resolution: with the
  ground-truth relative poses, the planes of the KITTI 06 head put the camera 1.66 m above the road (median of the
  accepted keyframes; KITTI's 1.65 m), those of the demo drive 1.50 m (1.506 m from its ground-truth depth). At the
  BA's half resolution the same planes came out 1.85 m (06) and 1.81 m (01): DIS shrinks the road's stretched
  motion there, which is why the planes use their own working-resolution flow.
- In the BA the ground pixels end at the given height (the "BA camera height" column), yet the trajectory stays
  short of metric (Sim3 scale above 1): the BA's flow weights of the ground pixels are a third to a half of the
  other pixels' (mean edge weight per BA pixel 0.084 vs 0.149 on the KITTI 06 head, 0.046 vs 0.163 on the demo
  drive: the deformation and texture terms of `DisFlowOptions` down-weight the close road), so with an
  inverse-depth prior alone (the road's depths pinned, not the translation) the poses followed the free depths of
  the rest of the image: Sim3 scale 1.058 (06) and 1.124 (01). Hence the baseline residual (slam/baseline.py):
  each accepted plane also holds its keyframe pair's translation to the length the plane gives, |t| · H / h.
- On the demo drive the planes come from the BA's relative poses, which the monocular start leaves poorer than
  on the KITTI heads; only about half of its keyframes get a plane, and the run stays short of metric.
"""


def height_from_depth(frame) -> float:
    """The camera's distance (m) from a plane fitted (SVD) to the ground-truth depth of the bottom-centre road
    patch (the lowest 40 rows, the middle 120 columns)."""
    k, depth = frame.intrinsics, frame.gt_depth
    v, u = np.mgrid[depth.shape[0] - 40 : depth.shape[0], depth.shape[1] // 2 - 60 : depth.shape[1] // 2 + 60]
    z = depth[v, u]
    points = np.stack([(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z], -1)[z > 0]
    plane = np.linalg.svd(np.c_[points, np.ones(len(points))])[2][-1]
    return float(abs(plane[3]) / np.linalg.norm(plane[:3]))


def path_length(trajectory) -> float:
    return float(np.linalg.norm(np.diff(trajectory.poses[:, :3, 3], axis=0), axis=1).sum())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("runs/bench_ground"))
    parser.add_argument("--results", type=Path, default=Path("eval/results/camera_height.md"))
    parser.add_argument("--sequences", nargs="+", default=["06", "01"])
    parser.add_argument("--flow-strides", nargs="+", type=int, default=[2])
    parser.add_argument("--demo", action="store_true", help="also the demo drive (tiny-synth and none)")
    args = parser.parse_args(argv)
    text = markdown_header("Metric scale from the camera height", script_command("eval/bench_ground.py", argv))
    text += ("`--prior none`; ATE in metres with no alignment for the camera-height runs (Sim3 for the monocular "
             "ones); Sim3 scale: the factor a Sim3 fit onto the ground truth applies (1 = metric).\n\n"
             "| sequence | prior | path m | camera height | BA flow stride | ATE m | ATE / path | t_rel % | Sim3 "
             "scale | keyframes with ground | BA camera height m | ground s | tracking s |\n"
             "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n")
    cases = [(f"KITTI {s} head", REAL / s, {"kind": "kitti", "camera": 0}, "none") for s in args.sequences]
    if args.demo:
        cases += [("demo drive", DEMO, {"kind": "kitti"}, prior) for prior in ("none", "tiny-synth")]
    for name, folder, loader, prior in cases:
        if not folder.is_dir():
            print(f"{folder} not found: skipped", file=sys.stderr)
            continue
        frames = open_dataset(folder, **loader)
        known = KITTI_CAMERA_HEIGHT if name.startswith("KITTI") else round(height_from_depth(frames[0]), 3)
        for stride in args.flow_strides:
            for height in (None, known):
                config = SlamConfig(camera_height=height, flow_stride=stride)
                run = run_pipeline(frames, PipelineOptions(prior=prior, slam=config, map=False, progress=False),
                                   args.out / f"{folder.name}_{prior}_{height}_{stride}")
                summary, metrics = run.summary, run.metrics
                length = path_length(summary.ground_truth)
                scale = align(summary.ground_truth, summary.trajectory, "sim3")[1].scale
                ate = metrics["trajectory"]["ate_rmse"]
                stats = summary.result.stats
                ground = metrics.get("ground") or {}
                with_ground = (f"{ground['keyframes_with_ground']} / {len(summary.result.keyframe_indices)}"
                               if ground else "-")
                ba_height = f"{ground['median_height']:.3f}" if ground.get("median_height") else "-"
                t_rel = metrics["trajectory"]["t_rel"]
                aligned = " (Sim3 ATE)" if metrics["trajectory"]["align"] == "sim3" else ""
                line = (f"| {name} | {prior} | {length:.1f} | {height or 'none'}{aligned} | {stride} | {ate:.3f} | "
                        f"{100 * ate / length:.2f} % | {'-' if t_rel is None else f'{t_rel:.2f}'} | {scale:.4g} | "
                        f"{with_ground} | {ba_height} | {stats['ground_seconds']:.2f} | "
                        f"{stats['track_seconds']:.1f} |")
                print(line, flush=True)
                text += line + "\n"
    atomic_write_text(args.results, text + FINDINGS)
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
