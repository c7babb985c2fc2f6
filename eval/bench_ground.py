"""Metric scale from the camera's height above the road (`--camera-height`), with no depth prior, on the real
KITTI odometry heads of ../shared/data/real (cameras 1.65 m above the road): ATE with no alignment of any kind
(against the path length), the scale a Sim3 fit would apply, the keyframes with an accepted road plane, the
camera height the BA ends with, and the time the road planes take against the tracking; the monocular run
(Sim3-aligned) beside it. `--flow-stride 1` also runs the BA's flow at the working resolution.

    .venv/bin/python eval/bench_ground.py --results eval/results/camera_height.md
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


def path_length(trajectory) -> float:
    return float(np.linalg.norm(np.diff(trajectory.poses[:, :3, 3], axis=0), axis=1).sum())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("runs/bench_ground"))
    parser.add_argument("--results", type=Path, default=Path("eval/results/camera_height.md"))
    parser.add_argument("--sequences", nargs="+", default=["06", "01"])
    parser.add_argument("--flow-strides", nargs="+", type=int, default=[2])
    args = parser.parse_args(argv)
    text = markdown_header("Metric scale from the camera height", script_command("eval/bench_ground.py", argv))
    text += ("`--prior none`; ATE in metres with no alignment for the camera-height runs (Sim3 for the monocular "
             "ones); Sim3 scale: the factor a Sim3 fit onto the ground truth applies (1 = metric).\n\n"
             "| sequence | path m | camera height | BA flow stride | ATE m | ATE / path | Sim3 scale | keyframes "
             "with ground | BA camera height m | ground s | tracking s |\n"
             "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n")
    for sequence in args.sequences:
        folder = REAL / sequence
        if not folder.is_dir():
            print(f"{folder} not found: skipped", file=sys.stderr)
            continue
        frames = open_dataset(folder, kind="kitti", camera=0)
        for stride in args.flow_strides:
            for height in (None, KITTI_CAMERA_HEIGHT):
                config = SlamConfig(camera_height=height, flow_stride=stride)
                run = run_pipeline(frames, PipelineOptions(prior="none", slam=config, map=False, progress=False),
                                   args.out / f"{sequence}_{height}_{stride}")
                summary, metrics = run.summary, run.metrics
                length = path_length(summary.ground_truth)
                scale = align(summary.ground_truth, summary.trajectory, "sim3")[1].scale
                ate = metrics["trajectory"]["ate_rmse"]
                stats = summary.result.stats
                ground = metrics.get("ground") or {}
                with_ground = (f"{ground['keyframes_with_ground']} / {len(summary.result.keyframe_indices)}"
                               if ground else "-")
                ba_height = f"{ground['median_height']:.3f}" if ground.get("median_height") else "-"
                line = (f"| KITTI {sequence} head | {length:.1f} | {height or 'none (Sim3 ATE)'} | {stride} | "
                        f"{ate:.3f} | {100 * ate / length:.2f} % | {scale:.4g} | {with_ground} | {ba_height} | "
                        f"{stats['ground_seconds']:.2f} | {stats['track_seconds']:.1f} |")
                print(line, flush=True)
                text += line + "\n"
    atomic_write_text(args.results, text)
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
