"""Depth scale of priors on whole synthetic drives: per drive, the median over sampled frames of each frame's
median predicted / true depth (valid pixels up to 80 m). A metric prior's SLAM trajectory inherits this
ratio as its scale error (model card of tiny-synth), so a prior whose per-pixel accuracy improves can
still track worse.

    python eval/drive_scale.py --prior tiny-synth [--prior LABEL=runs/x/model.pth ...] [--seeds 0 5 6]
        [--frames 200 --every 20] [--out eval/results/drive_scale.md]

Seed 0 is the demo drive (scripts/demo.sh), seed 5 the held-out drive of eval/results/slam_tiny_synth.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from heldout_depth import labelled  # noqa: E402

from slam_prior.evaluation.report import markdown_header, script_command  # noqa: E402
from slam_prior.io.atomic import atomic_write_text  # noqa: E402
from slam_prior.prior import DepthPrior  # noqa: E402
from slam_prior.synthetic import make_sequence  # noqa: E402

MAX_DEPTH_M = 80.0


def drive_ratio(prior: DepthPrior, frames: list) -> float:
    """Median over frames of median(predicted / true depth) on valid pixels up to MAX_DEPTH_M."""
    ratios = []
    for frame in frames:
        depth = prior.infer(frame.rgb, frame.intrinsics).depth
        valid = (frame.gt_depth > 0) & (frame.gt_depth < MAX_DEPTH_M)
        ratios.append(np.median(depth[valid] / frame.gt_depth[valid]))
    return float(np.median(ratios))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--prior", action="append", required=True,
                        help="[LABEL=]shipped name or checkpoint (repeatable)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 5, 6, 7, 8, 9, 10, 11])
    parser.add_argument("--frames", type=int, default=200, help="frames per drive (10 Hz, 640×192)")
    parser.add_argument("--every", type=int, default=20, help="sample every N-th frame")
    parser.add_argument("--out", type=Path, default=Path("eval/results/drive_scale.md"))
    args = parser.parse_args(argv)
    command = script_command("eval/drive_scale.py", argv)
    sequences = {seed: make_sequence("driving", frames=args.frames, seed=seed, width=640, height=192)
                 for seed in args.seeds}
    drives = {seed: [sequence[i] for i in range(0, args.frames, args.every)] for seed, sequence in sequences.items()}
    lines = ["| prior | " + " | ".join(f"seed {s}" for s in args.seeds) + " | mean abs log ratio |",
             "| --- |" + " ---: |" * (len(args.seeds) + 1)]
    for label, spec in map(labelled, args.prior):
        prior = DepthPrior.load(spec)
        ratios = np.array([drive_ratio(prior, frames) for frames in drives.values()])
        lines.append(f"| {label} | " + " | ".join(f"{r:.2f}" for r in ratios)
                     + f" | {np.mean(np.abs(np.log(ratios))):.3f} |")
    text = markdown_header("Depth scale on synthetic drives", command)
    text += (f"Median over every {args.every}-th of {args.frames} frames (640×192, 10 Hz) of the frame's median "
             f"predicted / true depth, valid pixels up to {MAX_DEPTH_M:.0f} m; 1.00 is the true scale.\n\n")
    text += "\n".join(lines) + "\n"
    atomic_write_text(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
