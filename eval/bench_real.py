"""SLAM on the real sequences of ../shared/data/real: KITTI odometry 06 and 01 (frames 0–50, grayscale
camera 0, monocular) and TUM RGB-D fr1/rpy (first 90 frames; RGB-D mode with the sensor depth as the
prior, and monocular), each with its loader's rolling-shutter readout (TUM fr1 0.025 s) as `slam-prior run`
uses it, and with the --readouts given.

    .venv/bin/python eval/bench_real.py --results eval/results/slam_real.md [--priors tiny-synth] \
        [--readouts 0 0.02 0.025 0.035 0.04]

Per run: ATE RMSE (Sim3-aligned for monocular, no alignment for a metric prior, as the pipeline scores
them), its ratio to the path length, KITTI t_rel where the path is ≥ 100 m (never for these heads),
tracking losses, keyframes and the tracking and overall rates (of the second tracking pass where the
rolling shutter is corrected). Ground truth is associated by timestamp
by the loaders (TUM: nearest within 0.02 s).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from slam_prior.datasets import open_dataset
from slam_prior.evaluation.report import markdown_header, script_command
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.shared_data import shared_dir
from slam_prior.pipeline import PipelineOptions, run_pipeline

REAL = shared_dir() / "data" / "real"
# (name, folder under REAL, loader options, priors run on it)
SEQUENCES = (
    ("KITTI 06 head", "kitti_odometry_slices/sequences/06", {"kind": "kitti", "camera": 0}, ("none",)),
    ("KITTI 01 head", "kitti_odometry_slices/sequences/01", {"kind": "kitti", "camera": 0}, ("none",)),
    ("TUM fr1/rpy head", "tum_fr1_rpy_head", {"kind": "tum", "camera": "fr1"}, ("gt", "none")),
)


def run_one(frames, prior: str, readout: float, out: Path) -> dict:
    options = PipelineOptions(prior=prior, map=False, progress=False, rolling_shutter=readout)
    result = run_pipeline(frames, options, out)
    t, speed = result.metrics["trajectory"], result.metrics["speed"]
    path = result.summary.ground_truth.path_length()
    return {"frames": len(frames), "path": path, "align": t["align"], "ate": t["ate_rmse"], "t_rel": t["t_rel"],
            "lost": result.summary.result.stats["tracking_lost"], "keyframes": speed["keyframes"],
            "track_fps": speed["tracking_fps"], "overall_fps": speed["overall_fps"]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--priors", nargs="*", default=[], help="priors run on every sequence besides its own")
    parser.add_argument("--readouts", type=float, nargs="*", default=[],
                        help="also run the rolling-shutter sequences (loader readout > 0, TUM fr1) with these "
                             "readouts (s; 0: no correction)")
    parser.add_argument("--out", type=Path, default=Path("runs/bench_real"))
    parser.add_argument("--results", type=Path, default=Path("eval/results/slam_real.md"))
    args = parser.parse_args(argv)
    if not REAL.is_dir():
        print(f"no real data at {REAL}; set SLAM_PRIOR_SHARED", file=sys.stderr)
        return 2
    text = markdown_header("SLAM on real KITTI and TUM RGB-D sequences",
                           script_command("eval/bench_real.py", argv))
    text += ("| sequence | prior | rolling-shutter readout s | frames | path m | alignment | ATE m | ATE / path | "
             "t_rel % | lost | keyframes | track frames/s | overall frames/s |\n| --- | --- | ---: | ---: | ---: | --- "
             "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n")
    for name, folder, options, priors in SEQUENCES:
        frames = open_dataset(REAL / folder, **options)
        default = frames.rolling_shutter_readout
        readouts = dict.fromkeys((default, *args.readouts)) if default > 0 else (default,)
        for prior in dict.fromkeys((*priors, *args.priors)):
            for readout in readouts:
                row = run_one(frames, prior, readout, args.out / f"{Path(folder).name}_{prior}_{readout:g}")
                t_rel = "–" if row["t_rel"] is None else f"{row['t_rel']:.2f}"
                share = 100 * row["ate"] / max(row["path"], 1e-9)
                line = (f"| {name} | {prior} | {readout:g} | {row['frames']} | {row['path']:.2f} | {row['align']} | "
                        f"{row['ate']:.3f} | {share:.1f} % | {t_rel} | {row['lost']} | {row['keyframes']} | "
                        f"{row['track_fps']:.1f} | {row['overall_fps']:.1f} |")
                text += line + "\n"
                print(line, flush=True)
    atomic_write_text(args.results, text)
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
