"""How well the world's vertical is measured in single images (geometry/vertical.py), on the frames the SLAM
tracks (its working resolution), against the ground truth.

The ground truth's world frame is the first camera's, whose true up is unknown; but each measurement u_i,
rotated into the world by the true camera-to-world rotation, R_i·u_i, is the same direction for every frame when
exact. Its angle to their mean is the measurement's error (the mean carries the errors' common part, which a
SLAM run would take for the world's up too). Also: the share of frames measured and the time a frame.

    .venv/bin/python eval/bench_verticals.py --results eval/results/vertical_lines.md \
        --drive runs/loop_1800_77/sequences/00
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from slam_prior.datasets import open_dataset
from slam_prior.evaluation.report import markdown_header, script_command
from slam_prior.geometry.vertical import vertical_direction
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.shared_data import shared_dir
from slam_prior.slam.system import SlamConfig, working_camera

REAL = shared_dir() / "data" / "real"
SEQUENCES = (  # (name, folder, loader options)
    ("KITTI 06 head", REAL / "kitti_odometry_slices/sequences/06", {"kind": "kitti", "camera": 0}),
    ("KITTI 01 head", REAL / "kitti_odometry_slices/sequences/01", {"kind": "kitti", "camera": 0}),
    ("TUM fr1/rpy head", REAL / "tum_fr1_rpy_head", {"kind": "tum", "camera": "fr1"}),
)


def measure(frames, step: int) -> dict:
    """Errors (degrees) of the measured verticals of every `step`-th frame, the share measured, ms a frame."""
    config = SlamConfig()
    world, seconds, tried = [], 0.0, 0
    for i in range(0, len(frames), step):
        frame = frames[i]
        if frame.gt_pose is None:
            continue
        camera = working_camera(frame.intrinsics, config)
        interpolation = cv2.INTER_AREA if camera.width < frame.rgb.shape[1] else cv2.INTER_LINEAR
        gray = cv2.cvtColor(cv2.resize(frame.rgb, camera.size, interpolation=interpolation), cv2.COLOR_RGB2GRAY)
        began = time.perf_counter()
        estimate = vertical_direction(gray, camera)
        seconds += time.perf_counter() - began
        tried += 1
        if estimate is not None:
            world.append(frame.gt_pose[:3, :3] @ estimate.up)
    result = {"frames": tried, "measured": len(world), "ms": 1000 * seconds / max(tried, 1)}
    if world:
        world = np.array(world)
        mean = world.mean(0) / np.linalg.norm(world.mean(0))
        error = np.degrees(np.arccos(np.clip(world @ mean, -1.0, 1.0)))
        result.update(median=float(np.median(error)), p90=float(np.percentile(error, 90)), max=float(error.max()))
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--drive", type=Path, action="append", default=[],
                        help="a synthetic drive's sequence folder (slam-prior synth), measured every --step frames")
    parser.add_argument("--step", type=int, default=10)
    parser.add_argument("--results", type=Path, default=Path("eval/results/vertical_lines.md"))
    args = parser.parse_args(argv)
    text = markdown_header("The world's vertical from an image's lines",
                           script_command("eval/bench_verticals.py", argv))
    text += ("| sequence | frames | measured | error median ° | p90 ° | max ° | ms a frame |\n"
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: |\n")
    cases = [(f"synthetic drive {d.parent.parent.name}", d, {"kind": "kitti"}, args.step) for d in args.drive]
    cases += [(name, folder, opts, 1) for name, folder, opts in SEQUENCES if folder.is_dir()]
    for name, folder, opts, step in cases:
        r = measure(open_dataset(folder, **opts), step)
        errors = (" | ".join(f"{r[k]:.2f}" for k in ("median", "p90", "max")) if "median" in r
                  else "– | – | –")
        line = (f"| {name} | {r['frames']} | {r['measured']} ({100 * r['measured'] / max(r['frames'], 1):.0f} %) | "
                f"{errors} | {r['ms']:.1f} |")
        text += line + "\n"
        print(line, flush=True)
    atomic_write_text(args.results, text)
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
