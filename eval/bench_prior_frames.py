"""The depth prior on every frame against only on the keyframes (`--prior-frames all | keyframes`): the
frames it runs on, the ATE and the overall rate, side by side in one process, on the real sequences of
../shared/data/real (KITTI 06 / 01 heads and the TUM fr1/rpy head with `tiny-synth`; TUM also with its
sensor depth) and the demo drive (tiny-synth, noisy-gt). `--vit-small` adds ViT-S (the official
architecture, seeded random weights: its time, not its accuracy) on the KITTI 06 head, end to end, on every
frame, on the keyframes, and on the keyframes at a quarter of the input pixels (`--prior-size 308x532`);
`--vit-small-only` runs just those.

    .venv/bin/python eval/bench_prior_frames.py --results eval/results/prior_frames.md [--vit-small]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from slam_prior.datasets import open_dataset
from slam_prior.evaluation.report import markdown_header, script_command
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.shared_data import shared_dir
from slam_prior.pipeline import PipelineOptions, run_pipeline, run_slam, speed_summary

REAL = shared_dir() / "data" / "real"
CASES = (  # name, folder, loader options, prior
    ("KITTI 06 head", REAL / "kitti_odometry_slices/sequences/06", {"kind": "kitti", "camera": 0}, "tiny-synth"),
    ("KITTI 01 head", REAL / "kitti_odometry_slices/sequences/01", {"kind": "kitti", "camera": 0}, "tiny-synth"),
    ("TUM fr1/rpy head", REAL / "tum_fr1_rpy_head", {"kind": "tum", "camera": "fr1"}, "gt"),
    ("TUM fr1/rpy head", REAL / "tum_fr1_rpy_head", {"kind": "tum", "camera": "fr1"}, "tiny-synth"),
    ("demo drive", Path("runs/demo/data/sequences/00"), {"kind": "kitti"}, "tiny-synth"),
    ("demo drive", Path("runs/demo/data/sequences/00"), {"kind": "kitti"}, "noisy-gt"),
)


def vit_small_rows(out: Path) -> str:
    """ViT-S end to end on the KITTI 06 head: the prior on every frame, on the keyframes only, and on the keyframes
    at 308×532."""
    import torch

    from slam_prior.prior import DepthPrior, build_model
    from slam_prior.prior.checkpoint import OFFICIAL_METADATA
    from slam_prior.priors import NetworkPrior

    torch.manual_seed(0)
    model = build_model("vit_small")
    frames = open_dataset(CASES[0][1], **CASES[0][2])
    lines = ["| ViT-S (random weights), KITTI 06 head | prior frames | seconds in the prior | tracking frames/s | "
             "overall frames/s | speed-up |", "| --- | ---: | ---: | ---: | ---: | ---: |"]
    first = None
    for which, size in (("all", None), ("keyframes", None), ("keyframes", (308, 532))):
        prior = NetworkPrior(DepthPrior(model, OFFICIAL_METADATA, input_size=size))
        label = f"--prior-frames {which}" + ("" if size is None else f" --prior-size {size[0]}x{size[1]}")
        summary = run_slam(frames, prior, out_dir=out / f"vit_small_{which}_{size}", progress=False,
                           prior_frames=which)
        speed = speed_summary(summary)
        first = first or speed["overall_fps"]
        fps = speed["overall_fps"]
        lines.append(f"| {label} | {speed['prior_frames']} | {speed['prior_seconds']:.1f} | "
                     f"{speed['tracking_fps']:.1f} | {fps:.2f} | {fps / first:.1f}× |")
        print(lines[-1], flush=True)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("runs/bench_prior_frames"))
    parser.add_argument("--results", type=Path, default=Path("eval/results/prior_frames.md"))
    parser.add_argument("--vit-small", action="store_true", help="also time ViT-S end to end on KITTI 06")
    parser.add_argument("--vit-small-only", action="store_true", help="only the ViT-S rows")
    parser.add_argument("--sequences", nargs="+", metavar="NAME", help="only the sequences whose name starts so")
    args = parser.parse_args(argv)
    text = markdown_header("The depth prior on every frame or only on the keyframes",
                           script_command("eval/bench_prior_frames.py", argv))
    text += ("| sequence | prior | prior frames | frames | share | ATE m (all) | ATE m (keyframes) | ATE change | "
             "overall frames/s (all) | overall frames/s (keyframes) |\n"
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n")
    if args.vit_small_only:
        text = markdown_header("ViT-S end to end with the prior on every frame, the keyframes, a smaller input",
                               script_command("eval/bench_prior_frames.py", argv))
    for name, folder, options, prior in () if args.vit_small_only else CASES:
        if args.sequences and not any(name.startswith(prefix) for prefix in args.sequences):
            continue
        if not folder.is_dir():
            print(f"{folder} not found: {name} skipped", file=sys.stderr)
            continue
        frames = open_dataset(folder, **options)
        runs = {}
        for which in ("all", "keyframes"):
            run = PipelineOptions(prior=prior, map=False, progress=False, prior_frames=which,
                                  rolling_shutter=frames.rolling_shutter_readout)
            runs[which] = run_pipeline(frames, run, args.out / f"{folder.name}_{prior}_{which}").metrics
        a, k = runs["all"], runs["keyframes"]
        ate_a, ate_k = a["trajectory"]["ate_rmse"], k["trajectory"]["ate_rmse"]
        n, used = k["speed"]["frames"], k["speed"]["prior_frames"]
        line = (f"| {name} | {prior} | {used} | {n} | {100 * used / n:.0f} % | {ate_a:.4f} | {ate_k:.4f} | "
                f"{100 * (ate_k - ate_a) / ate_a:+.1f} % | {a['speed']['overall_fps']:.1f} | "
                f"{k['speed']['overall_fps']:.1f} |")
        text += line + "\n"
        print(line, flush=True)
    if args.vit_small or args.vit_small_only:
        text += "\n" + vit_small_rows(args.out) + "\n"
    atomic_write_text(args.results, text)
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
