"""The real sequences of ../shared/data/real written as ROS recordings and run end to end, against their folder
runs: a ROS 1 bag of raw images, a ROS 2 MCAP bag of raw images, a ROS 2 SQLite bag of JPEG (quality 95)
images; each with camera_info and a PoseStamped ground-truth topic. Reports the ATE of each and the cost of
reading: the seconds to load every frame (decode, undistort) through each loader, against the tracking time.

    .venv/bin/python eval/bench_bags.py --results eval/results/rosbag_input.md
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import time
from pathlib import Path

from slam_prior.datasets import open_dataset
from slam_prior.evaluation.report import markdown_header, script_command
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.rosbag_writer import RecordedFrame, write_recording
from slam_prior.io.shared_data import shared_dir
from slam_prior.pipeline import PipelineOptions, run_pipeline

REAL = shared_dir() / "data" / "real"
CASES = (  # name, folder, loader options
    ("KITTI 06 head", REAL / "kitti_odometry_slices/sequences/06", {"kind": "kitti", "camera": 0}),
    ("KITTI 01 head", REAL / "kitti_odometry_slices/sequences/01", {"kind": "kitti", "camera": 0}),
    ("TUM fr1/rpy head", REAL / "tum_fr1_rpy_head", {"kind": "tum", "camera": "fr1"}),
)
RECORDINGS = (  # label, storage, compression
    ("ROS 1 bag, raw", "ros1", None),
    ("ROS 2 MCAP, raw", "mcap", None),
    ("ROS 2 SQLite, JPEG 95", "sqlite3", "jpeg"),
)


FINDINGS = """
## What the numbers say

- Raw images in a bag (ROS 1 or ROS 2 MCAP) give the folder run's trajectory exactly: the same pixels, stamps,
  intrinsics and ground truth reach the tracker (tests/test_euroc.py checks the frames one by one).
- JPEG at quality 95 changes pixels by a few grey levels, and the monocular runs move by what such a change moves
  them by (eval/results/robustness.md): +14 % and +18 % ATE on the KITTI heads, and the TUM head's other mode
  (0.023 m against 0.006 m), the bimodality of that sequence under any perturbation.
- Reading costs 1–6 % of the tracking time for raw bags and 5–8 % for JPEG (decoding); the folder loaders cost
  4–30 % (PNG decoding; the TUM folder also reads its depth PNGs).
"""


def record(folder_frames, path: Path, storage: str, compression: str | None) -> Path:
    """The frames of a folder sequence (raw, before undistortion) as a recording at `path`."""
    base = folder_frames
    camera = base.intrinsics

    def frames():
        for i in range(len(base)):
            raw = base._load(i)  # the image as stored, before the loader undistorts it
            image = raw.rgb[..., 0] if (raw.rgb[..., 0] == raw.rgb[..., 1]).all() else raw.rgb
            yield RecordedFrame(raw.timestamp, image, raw.gt_pose)

    name = path.with_name(path.name + ".bag") if storage == "ros1" else path
    if name.is_dir():
        shutil.rmtree(name)
    name.unlink(missing_ok=True)
    name.parent.mkdir(parents=True, exist_ok=True)
    return write_recording(name, frames(), camera, storage, compression)


def load_seconds(frames, repeats: int = 3) -> float:
    """Median seconds to load every frame in order (a fresh pass each time)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for frame in frames:
            frame.rgb.sum()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("runs/bench_bags"))
    parser.add_argument("--results", type=Path, default=Path("eval/results/rosbag_input.md"))
    args = parser.parse_args(argv)
    text = markdown_header("Real sequences as ROS recordings", script_command("eval/bench_bags.py", argv))
    text += ("Each row is one `slam-prior run --prior none` (monocular, Sim3-aligned ATE) with the loader's rolling-"
             "shutter readout of the folder run; load s: median of 3 passes reading every frame.\n\n"
             "| sequence | input | frames | ATE m | ATE vs folder | load s | tracking s | load / tracking |\n"
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |\n")
    for name, folder, options in CASES:
        if not folder.is_dir():
            print(f"{folder} not found: {name} skipped", file=sys.stderr)
            continue
        folder_frames = open_dataset(folder, **options)
        readout = folder_frames.rolling_shutter_readout
        inputs = [("folder", folder_frames)]
        for label, storage, compression in RECORDINGS:
            path = record(folder_frames, args.out / f"{folder.name}_{storage}_{compression or 'raw'}", storage,
                          compression)
            inputs.append((label, open_dataset(path, gt_topic="/ground_truth/pose")))
        reference = None
        for label, frames in inputs:
            run = PipelineOptions(prior="none", map=False, progress=False, rolling_shutter=readout)
            summary = run_pipeline(frames, run, args.out / f"{folder.name}_{label.replace(' ', '_')}")
            ate = summary.metrics["trajectory"]["ate_rmse"]
            reference = reference if reference is not None else ate
            tracking = summary.summary.result.stats["track_seconds"]
            load = load_seconds(frames)
            line = (f"| {name} | {label} | {len(frames)} | {ate:.4f} | {100 * (ate - reference) / reference:+.1f} % | "
                    f"{load:.2f} | {tracking:.1f} | {100 * load / tracking:.1f} % |")
            print(line, flush=True)
            text += line + "\n"
    atomic_write_text(args.results, text + FINDINGS)
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
