"""Tracking speed with torch on one thread (what a run does: slam_prior/threads.py) against the caller's thread
count for the tracking too (how runs tracked before), side by side in turns in one process: tracking frames/s,
final BA seconds, overall frames/s and the result of each run (the two differ by rounding only).

    .venv/bin/python eval/bench_tracking_threads.py --results eval/results/tracking_threads.md
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import torch

import slam_prior.pipeline as pipeline
from slam_prior.datasets import open_dataset
from slam_prior.evaluation.report import markdown_header, script_command
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.shared_data import shared_dir
from slam_prior.slam import SlamConfig
from slam_prior.synthetic.kitti_writer import synthetic_camera_height

DEMO = Path("runs/demo/data/sequences/00")
HELD_OUT = Path("runs/heldout_400_5/sequences/00")
KITTI_06 = shared_dir() / "data" / "real" / "kitti_odometry_slices" / "sequences" / "06"
CASES = {  # name -> (folder, loader options, prior, camera height from synthetic.json)
    "demo-noisy-gt": (DEMO, {"kind": "kitti"}, "noisy-gt", False),
    "demo-none-height": (DEMO, {"kind": "kitti"}, "none", True),
    "heldout-noisy-gt": (HELD_OUT, {"kind": "kitti"}, "noisy-gt", False),
    "kitti06-none": (KITTI_06, {"kind": "kitti", "camera": 0}, "none", False),
}


def run(case: str, tracking_threads: int) -> dict:
    folder, options, prior, height = CASES[case]
    pipeline.TRACKING_THREADS = tracking_threads
    config = SlamConfig(camera_height=synthetic_camera_height(folder) if height else None)
    summary = pipeline.run_slam(open_dataset(folder, **options), prior, config, progress=False)
    if summary.keyframe_priors is not None:
        summary.keyframe_priors.close()
    speed = pipeline.speed_summary(summary)
    positions = summary.trajectory.positions
    end = float(((positions[-1] - summary.ground_truth.positions[-1]) ** 2).sum() ** 0.5)
    return {"tracking_fps": speed["tracking_fps"], "final_ba": speed["final_ba_seconds"],
            "overall_fps": speed["overall_fps"], "end_error": end, "keyframes": speed["keyframes"]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--repeats", type=int, default=3, help="runs of each setting, in turns")
    parser.add_argument("--results", type=Path, default=Path("eval/results/tracking_threads.md"))
    args = parser.parse_args(argv)
    callers = torch.get_num_threads()
    settings = [1, callers]
    text = markdown_header("Tracking on one torch thread against the caller's count",
                           script_command("eval/bench_tracking_threads.py", argv))
    text += (f"torch {torch.__version__}; the caller's count here: {callers} threads. Medians of {args.repeats} runs "
             "of each setting, in turns.\n\n| case | tracking threads | tracking frames/s | final BA s | overall "
             "frames/s | keyframes | end-point error m |\n| --- | ---: | ---: | ---: | ---: | ---: | ---: |\n")
    for case in args.cases:
        if not CASES[case][0].is_dir():
            print(f"{CASES[case][0]} not found: {case} skipped", file=sys.stderr)
            continue
        rows = {n: [] for n in settings}
        for _ in range(args.repeats):
            for n in settings:
                rows[n].append(run(case, n))
        for n in settings:
            med = {k: statistics.median(r[k] for r in rows[n]) for k in rows[n][0]}
            line = (f"| {case} | {n} | {med['tracking_fps']:.2f} | {med['final_ba']:.2f} | {med['overall_fps']:.2f} "
                    f"| {med['keyframes']:.0f} | {med['end_error']:.3f} |")
            text += line + "\n"
            print(line, flush=True)
    atomic_write_text(args.results, text)
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
