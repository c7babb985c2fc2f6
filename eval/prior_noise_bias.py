"""Which part of a depth prior's error biases the metric scale of the SLAM: the demo drive (150 frames, seed 0,
made by scripts/demo.sh) with the ground-truth prior and with `noisy-gt` taken apart into its per-frame scale
error, its smooth relative error, and its holes and outliers, each alone and all together. Reported: t_rel (no
alignment) and the scale a Sim3 fit onto the ground truth applies (1 = metric; > 1: the trajectory too short).

    .venv/bin/python eval/prior_noise_bias.py --results eval/results/prior_noise_bias.md
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from slam_prior.datasets import open_dataset
from slam_prior.evaluation.report import markdown_header, script_command
from slam_prior.evaluation.trajectory import align
from slam_prior.io.atomic import atomic_write_text
from slam_prior.pipeline import PipelineOptions, run_pipeline
from slam_prior.priors import NoisyGroundTruthPrior, ground_truth_prior

DEMO = Path("runs/demo/data/sequences/00")
NO_ERROR = {"scale_sigma": 0.0, "relative_sigma": 0.0, "hole_fraction": 0.0, "outlier_fraction": 0.0}
VARIANTS = {
    "ground truth": None,
    "per-frame scale (σ 0.05)": {**NO_ERROR, "scale_sigma": NoisyGroundTruthPrior.scale_sigma},
    "smooth relative (σ 0.10)": {**NO_ERROR, "relative_sigma": NoisyGroundTruthPrior.relative_sigma},
    "holes and outliers": {**NO_ERROR, "hole_fraction": NoisyGroundTruthPrior.hole_fraction,
                           "outlier_fraction": NoisyGroundTruthPrior.outlier_fraction},
    "noisy-gt (all)": {},
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--drive", type=Path, default=DEMO, help="a KITTI-layout sequence with depth")
    parser.add_argument("--out", type=Path, default=Path("runs/prior_noise_bias"))
    parser.add_argument("--results", type=Path, default=Path("eval/results/prior_noise_bias.md"))
    args = parser.parse_args(argv)
    if not args.drive.is_dir():
        print(f"{args.drive} not found: run scripts/demo.sh first", file=sys.stderr)
        return 2
    text = markdown_header("The depth prior's error and the metric scale", script_command("eval/prior_noise_bias.py",
                                                                                           argv))
    text += "| prior | t_rel % | Sim3 scale |\n| --- | ---: | ---: |\n"
    for name, fields in VARIANTS.items():
        prior = ground_truth_prior if fields is None else NoisyGroundTruthPrior(**fields)
        run = run_pipeline(open_dataset(args.drive, kind="kitti"),
                           PipelineOptions(prior=prior, map=False, progress=False),
                           args.out / name.split(" (")[0].replace(" ", "_"))
        scale = align(run.summary.ground_truth, run.summary.trajectory, "sim3")[1].scale
        line = f"| {name} | {run.metrics['trajectory']['t_rel']:.2f} | {scale:.4f} |"
        print(line, flush=True)
        text += line + "\n"
    atomic_write_text(args.results, text)
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
