"""Rendering speed and memory of the synthetic world on one core.

    OMP_NUM_THREADS=1 .venv/bin/python eval/bench_synthetic.py [--frames 40 --runs 5 --width 640 --height 192]

For each case (driving, driving with sun shadows, indoor), in a fresh process: scene build time,
then `runs` passes over `frames` frames (raycasting with one thread); reports the median frames/s
by wall clock and by process CPU time, and the peak resident memory. Writes a markdown table to
stdout (and to --out if given).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")


CASES = [("driving", {}), ("driving", {"shadows": True}), ("indoor", {})]  # (scene, make_sequence options)


def measure(scene: str, options: dict, frames: int, runs: int, width: int, height: int) -> dict:
    import numpy as np

    from slam_prior.synthetic import make_sequence

    import_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # numpy, Open3D, OpenCV loaded
    start = time.perf_counter()
    sequence = make_sequence(scene, frames=frames, seed=0, width=width, height=height, threads=1, **options)
    build_s = time.perf_counter() - start
    sequence[0]  # warm-up: ray cache, first allocation
    wall, cpu = [], []
    for _ in range(runs):
        w0, c0 = time.perf_counter(), time.process_time()
        for i in range(frames):
            sequence[i]
        wall.append(frames / (time.perf_counter() - w0))
        cpu.append(frames / (time.process_time() - c0))
    return {
        "scene": scene + "".join(f", {k}={v}" for k, v in options.items()),
        "triangles": len(sequence.mesh.triangles),
        "build_s": build_s,
        "fps_wall": float(np.median(wall)),
        "fps_cpu": float(np.median(cpu)),
        "import_rss_mib": import_rss,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=192)
    parser.add_argument("--out", type=Path, default=None, help="also write the table to this markdown file")
    parser.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)  # internal: measure CASES[i]
    args = parser.parse_args()
    if args.one is not None:
        scene, options = CASES[args.one]
        print(json.dumps(measure(scene, options, args.frames, args.runs, args.width, args.height)))
        return 0

    rows = []
    for case in range(len(CASES)):
        command = [sys.executable, __file__, "--one", str(case), "--frames", str(args.frames), "--runs", str(args.runs),
                   "--width", str(args.width), "--height", str(args.height)]
        result = subprocess.run(command, check=True, capture_output=True, text=True)
        rows.append(json.loads(result.stdout.strip().splitlines()[-1]))
    from slam_prior.evaluation.report import machine_description  # after OMP_NUM_THREADS is set

    lines = [
        f"Machine: {machine_description()} (shared); one raycasting thread, OMP_NUM_THREADS=1.",
        f"Images {args.width}×{args.height}; median of {args.runs} runs of {args.frames} frames.",
        "",
        "| scene | triangles | scene build s | frames/s (wall) | frames/s (CPU time) | RSS after imports MiB "
        "| peak RSS MiB |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['triangles']} | {r['build_s']:.2f} | {r['fps_wall']:.1f} | "
                     f"{r['fps_cpu']:.1f} | {r['import_rss_mib']:.0f} | {r['peak_rss_mib']:.0f} |")
    table = "\n".join(lines) + "\n"
    print(table)
    if args.out:
        args.out.write_text(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
