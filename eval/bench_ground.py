"""Metric scale from the camera's height above the road (`--camera-height`): on the real KITTI odometry heads of
../shared/data/real (cameras 1.65 m above the road) with no depth prior, and (`--drives`) on the demo drive
(150 frames, seed 0, made by scripts/demo.sh) and the held-out 483 m drive (400 frames, seed 5; rendered into
runs/ when missing) with `none`, `tiny-synth` and `noisy-gt`, each with and without the drive's own camera height
(its synthetic.json). Reported: ATE with no alignment of any kind (against the path length; Sim3-aligned for the
monocular runs without a height), KITTI t_rel on the drives, the scale a Sim3 fit would apply, the keyframes
with an accepted road plane, the camera height the BA ends with, and the time the road planes take against the
tracking. `--flow-strides 2 1` also runs the BA's flow at the working resolution; `--prior-seeds 0 1 2 3 4` runs
`noisy-gt` on the drives under each seed of its noise (its per-frame scale, smooth error, holes and outliers).

    .venv/bin/python eval/bench_ground.py --results eval/results/camera_height.md [--drives]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np

from slam_prior.datasets import open_dataset
from slam_prior.datasets.kitti_odometry import KITTI_CAMERA_HEIGHT
from slam_prior.evaluation.report import markdown_header, script_command
from slam_prior.evaluation.trajectory import align
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.shared_data import shared_dir
from slam_prior.pipeline import PipelineOptions, run_pipeline
from slam_prior.slam import SlamConfig
from slam_prior.synthetic.kitti_writer import synthetic_camera_height

REAL = shared_dir() / "data" / "real" / "kitti_odometry_slices" / "sequences"


DEMO = Path("runs/demo/data/sequences/00")
HELD_OUT = Path("runs/heldout_400_5/sequences/00")
HELD_OUT_SYNTH = ["--scene", "driving", "--frames", "400", "--seed", "5"]
DRIVE_PRIORS = ("none", "tiny-synth", "noisy-gt")

FINDINGS = """
## What the numbers say

- The depth and ground priors enter the BA as log residuals α(log d − log p)², Huber beyond 0.2 (slam/ba.py;
  before: (d − p)² weighted by 1 / p², which biases a shared scale by e^{1.5σ²} under a log-normal prior error,
  [prior_noise_bias.md](prior_noise_bias.md)). Against the weighting before, on this table: KITTI 06 / 01 heads
  + 1.65 m 0.64 / 4.71 → 0.61 / 4.56 % of the path; demo monocular + height 0.57 → 0.43 % t_rel, tiny-synth
  9.60 → 5.31 %, tiny-synth + height 1.54 → 2.22 %, noisy-gt 0.69 → 0.81 %, noisy-gt + height 0.38 → 0.53 %;
  held-out monocular + height 12.02 → 5.85 %, tiny-synth 5.88 → 5.53 %, tiny-synth + height 2.52 → 1.92 %,
  noisy-gt 0.81 → 1.04 %, noisy-gt + height 1.00 → 1.37 %. The log residual without the Huber loss took the
  held-out tiny-synth + height run to 4.54 % (4.78 % on one thread).
- The road planes are fitted to the working-resolution flow of a keyframe pair under the BA's relative pose,
  two keyframes after the pair was made (`GroundOptions.lag`), then aligned on the pair's images through the
  plane's homography (slam/plane_alignment.py). With the true relative poses, the flow alone put the synthetic
  drives' road 2–15 % too far below the camera (DIS patches only translate and fall short of the road's stretched
  motion) and the alignment 0.3 % (demo drive, median of 17 pairs).
- On the KITTI 01 head (a highway exit with a grass island and a banked ramp) the aligned planes sit 5–15 % too far
  below the camera against its baselines, and the run ends 7 % short (4.56 % of the path). Restricting the
  alignment to the near road (8 or 15 camera heights) moved it by ±0.5 m either way, not kept. Not solved.
- With a learned prior, the road's disagreement with the prior sets the prior's weight for the whole run
  (`GroundOptions.prior_tolerance`): `tiny-synth`'s road is 20–37 % off on the demo drive and its weight drops to
  about 5 %. Rescaling each keyframe's prior to its road instead gave 6.17 % on the demo drive: tiny-synth's
  depth is wrong in shape, not only in scale, so a road-fitted scale is wrong elsewhere. `noisy-gt` + height
  beats `noisy-gt` alone on the demo drive, not on the held-out drive.
- Monocular + height on the held-out drive (12 m/s, keyframes 4–5 m apart) stays over the target: the road's
  flow over such baselines is mostly inconsistent forward-backward, 48 of 128 keyframes get a plane, and the
  monocular tracking drifts between them. Looser plane checks accept wrong planes (facades: heights 3× off).
  Measuring the inliers' spread across the road (3 camera heights) instead of across the image gave more planes
  there, but the demo's monocular + height run diverged at one of five camera heights 0.5 mm apart. Not kept.
- Cost: fitted in line the planes took 8–17 % of the tracking time (the alignment about a quarter of it); since
  commit 622c92d they are fitted on a worker thread beside the tracking, which spends 0.2–3.4 % of its time on
  them (in line s); their own seconds (ground s) are unchanged and need the second core.
"""


def path_length(trajectory) -> float:
    return float(np.linalg.norm(np.diff(trajectory.poses[:, :3, 3], axis=0), axis=1).sum())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("runs/bench_ground"))
    parser.add_argument("--results", type=Path, default=Path("eval/results/camera_height.md"))
    parser.add_argument("--sequences", nargs="*", default=["06", "01"], help="KITTI heads (none: only the drives)")
    parser.add_argument("--flow-strides", nargs="+", type=int, default=[2])
    parser.add_argument("--drives", action="store_true", help="also the demo and held-out synthetic drives")
    parser.add_argument("--priors", nargs="+", default=list(DRIVE_PRIORS), choices=DRIVE_PRIORS,
                        help="the drives' priors")
    parser.add_argument("--prior-alpha", type=float, help="weight of the depth-prior residual (default: SlamConfig's)")
    parser.add_argument("--height-only", action="store_true",
                        help="only the runs with a camera height (those without one do not depend on slam/ground.py)")
    parser.add_argument("--prior-seeds", nargs="+", type=int, default=[0], help="seeds of the noisy-gt prior")
    args = parser.parse_args(argv)
    text = markdown_header("Metric scale from the camera height", script_command("eval/bench_ground.py", argv))
    text += ("ATE in metres with no alignment for the metric runs (a camera height or a depth prior; Sim3 for the "
             "monocular ones without a height); Sim3 scale: the factor a Sim3 fit onto the ground truth applies "
             "(1 = metric). Ground s: the plane fits' own seconds (on a worker beside the tracking); in line: "
             "the seconds the tracking spent on them (inputs, results and any wait), part of tracking s.\n\n"
             "| sequence | prior | seed | path m | camera height | BA flow stride | ATE m | ATE / path | t_rel % | "
             "Sim3 scale | keyframes with ground | BA camera height m | ground s | in line s | tracking s |\n"
             "| --- | --- | ---: | ---: | --- |" + " ---: |" * 10 + "\n")
    cases = [(f"KITTI {s} head", REAL / s, {"kind": "kitti", "camera": 0}, "none", 0) for s in args.sequences]
    if args.drives:
        if not HELD_OUT.is_dir():
            subprocess.run([sys.executable, "-m", "slam_prior.cli", "synth", *HELD_OUT_SYNTH, "--out",
                            str(HELD_OUT.parent.parent)], check=True)
        cases += [(name, folder, {"kind": "kitti"}, prior, seed) for name, folder in
                  (("demo drive", DEMO), ("held-out drive", HELD_OUT)) for prior in args.priors
                  for seed in (args.prior_seeds if prior == "noisy-gt" else [0])]
    for name, folder, loader, prior, seed in cases:
        if not folder.is_dir():
            print(f"{folder} not found: skipped", file=sys.stderr)
            continue
        frames = open_dataset(folder, **loader)
        known = KITTI_CAMERA_HEIGHT if name.startswith("KITTI") else round(synthetic_camera_height(folder), 3)
        for stride in args.flow_strides:
            for height in (known,) if args.height_only else (None, known):
                weight = {} if args.prior_alpha is None else {"prior_alpha": args.prior_alpha}
                config = SlamConfig(camera_height=height, flow_stride=stride, **weight)
                run = run_pipeline(frames, PipelineOptions(prior=prior, slam=config, map=False, progress=False,
                                                           seed=seed),
                                   args.out / f"{name.replace(' ', '_')}_{prior}_{seed}_{height}_{stride}")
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
                line = (f"| {name} | {prior} | {seed} | {length:.1f} | {height or 'none'}{aligned} | {stride} | "
                        f"{ate:.3f} | {100 * ate / length:.2f} % | {'-' if t_rel is None else f'{t_rel:.2f}'} | "
                        f"{scale:.4g} | {with_ground} | {ba_height} | {stats['ground_worker_seconds']:.2f} | "
                        f"{stats['ground_seconds']:.2f} | "
                        f"{stats['track_seconds']:.1f} |")
                print(line, flush=True)
                text += line + "\n"
    atomic_write_text(args.results, text + FINDINGS)
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
