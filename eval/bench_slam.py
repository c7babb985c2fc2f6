"""SLAM benchmark on synthetic driving sequences of at least 800 m, 192×640 at 10 Hz.

For each sequence and each prior mode — `none` (monocular, Sim3-aligned before scoring, as monocular
methods are reported), `noisy-gt` and `gt` (both scored without any alignment) — the KITTI t_rel (%) and
r_rel (deg / 100 m) of the full trajectory (one pose per input frame), the tracking rate (SlamSystem.track
only, depth prior excluded) and the final global BA + filler time. Then the local BA time per keyframe
against the window size, on the first --window-frames frames of the first sequence with the gt prior.

    OMP_NUM_THREADS=1 .venv/bin/python eval/bench_slam.py --frames 900 --seeds 0 --out /tmp/bench_slam

Writes the markdown table to --results (default eval/results/slam.md) and the run folders under --out.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from slam_prior.evaluation.kitti import kitti_metric
from slam_prior.evaluation.report import machine_description
from slam_prior.evaluation.trajectory import align, alignment_for_prior
from slam_prior.io.atomic import atomic_write_text
from slam_prior.pipeline import run_slam
from slam_prior.slam import SlamConfig
from slam_prior.slam.frontend import FrontendOptions
from slam_prior.synthetic import make_sequence
from slam_prior.types import Trajectory

MODES = ("none", "noisy-gt", "gt")  # the defaults; --modes also takes shipped priors and checkpoints


def render(seed: int, frames: int) -> tuple[list, Trajectory]:
    start = time.perf_counter()
    sequence = make_sequence("driving", frames=frames, seed=seed, width=640, height=192, threads=1)
    frame_list = [sequence[i] for i in range(len(sequence))]
    gt = Trajectory(np.array([f.timestamp for f in frame_list]), np.stack([f.gt_pose for f in frame_list]))
    print(f"seed {seed}: rendered {len(frame_list)} frames, {gt.path_length():.0f} m in "
          f"{time.perf_counter() - start:.0f} s", flush=True)
    return frame_list, gt.relative_to_first()


def score(gt: Trajectory, est: Trajectory, mode: str) -> tuple[float, float, float]:
    aligned, alignment = align(gt, est, alignment_for_prior(mode))
    result = kitti_metric(gt, aligned)
    return result.t_rel, result.r_rel, alignment.scale


def window_study(frame_list, sizes, frames: int) -> list[dict]:
    rows = []
    for size in sizes:
        config = SlamConfig(frontend=FrontendOptions(window=size), run_global_ba=False, refine_filled=False)
        summary = run_slam(frame_list[:frames], "gt", config, progress=False)
        stats = summary.result.stats
        keyframes = len(summary.result.keyframe_indices)
        gt = Trajectory(np.array([f.timestamp for f in frame_list[:frames]]),
                        np.stack([f.gt_pose for f in frame_list[:frames]])).relative_to_first()
        end = np.linalg.norm(summary.trajectory.poses[-1, :3, 3] - gt.poses[-1, :3, 3]) / gt.path_length()
        rows.append({"window": size, "keyframes": keyframes,
                     "ms_per_keyframe": 1000 * stats["keyframe_cpu_seconds"] / max(keyframes - 1, 1),
                     "fps": len(summary.trajectory) / stats["track_cpu_seconds"], "end_error": 100 * end})
        print(f"window {size}: {rows[-1]['ms_per_keyframe']:.0f} ms per keyframe", flush=True)
    return rows


def speed_study(frame_list, frames: int, repeats: int) -> dict:
    """Tracking rate with the gt prior on the first `frames` frames, `repeats` times: median wall-clock and
    median process-CPU frames/s (the CPU rate is what an unshared core gives)."""
    wall, cpu = [], []
    for _ in range(repeats):
        summary = run_slam(frame_list[:frames], "gt", SlamConfig(), progress=False)
        stats = summary.result.stats
        wall.append(frames / stats["track_seconds"])
        cpu.append(frames / stats["track_cpu_seconds"])
    print(f"speed: {statistics.median(wall):.1f} wall / {statistics.median(cpu):.1f} CPU frames/s", flush=True)
    return {"frames": frames, "repeats": repeats, "wall": statistics.median(wall), "cpu": statistics.median(cpu),
            "wall_all": wall, "cpu_all": cpu}


def markdown(runs: list[dict], windows: list[dict], args, paths: dict, speed: dict | None = None) -> str:
    lines = [
        "# SLAM on synthetic driving sequences",
        "",
        f"Command: `OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', '')} "
        f"{' '.join([Path(sys.executable).name, *sys.argv])}`  ",
        f"Machine: {machine_description()}, {torch.get_num_threads()} torch threads, CPU only. "
        "Input 640×192 at 10 Hz, BA at 1/8 (80×24). "
        f"1-minute load average of the shared machine: {args.load_start:.1f} at the start, "
        f"{os.getloadavg()[0]:.1f} when this table was written.",
        "",
        "KITTI devkit metric over the whole trajectory (one pose per input frame). `none` is Sim3-aligned "
        "(its fitted scale in the last column); `noisy-gt`, `gt` and network priors (e.g. the shipped "
        "`tiny-synth`, whose confidence weights the prior unless marked 'no confidence') are scored metric, "
        "without alignment. "
        "`noisy-gt` is ground-truth depth with a per-frame log-normal scale error (σ 5 %), a smooth 10 % "
        "relative error, 5 % holes and 0.5 % gross outliers. Tracking rate: SlamSystem.track only, depth "
        "prior excluded, wall clock on a machine shared with other jobs.",
        "",
        "| sequence | length | mode | t_rel % | r_rel °/100 m | keyframes | lost | track frames/s wall / CPU "
        "| final BA + filler s | Sim3 scale |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in runs:
        scale = f"{r['scale']:.3f}" if r["mode"] == "none" else "–"
        lines.append(f"| seed {r['seed']} | {paths[r['seed']]:.0f} m | {r['mode']} | {r['t_rel']:.2f} | "
                     f"{r['r_rel']:.2f} | {r['keyframes']} | {r['lost']} | {r['fps']:.1f} / {r['cpu_fps']:.1f} | "
                     f"{r['terminate']:.0f} | {scale} |")
    fps, cpu = [r["fps"] for r in runs], [r["cpu_fps"] for r in runs]
    if fps:
        lines += ["", f"Tracking rate, median over the {len(fps)} runs: {statistics.median(fps):.1f} frames/s wall "
                  f"clock, **{statistics.median(cpu):.1f} frames/s** of process CPU time.", ""]
    if speed:
        lines += ["## Tracking speed (gt prior, depth network excluded)", "",
                  f"First {speed['frames']} frames of seed {args.seeds[0]}, {speed['repeats']} runs: median "
                  f"**{speed['wall']:.1f} frames/s** wall clock, **{speed['cpu']:.1f} frames/s** of process CPU "
                  f"time (wall runs: {', '.join(f'{v:.1f}' for v in speed['wall_all'])}; CPU runs: "
                  f"{', '.join(f'{v:.1f}' for v in speed['cpu_all'])}).", ""]
    if windows:
        lines += [f"## Local BA against window size (gt prior, first {args.window_frames} frames of seed "
                  f"{args.seeds[0]}, no global BA)", "",
                  "Times are process CPU time (the machine is shared, wall clock is not comparable).", "",
                  "| window (keyframes) | keyframes | matching + local BA, CPU ms per keyframe | track frames/s CPU | "
                  "end-point error % of path |", "| --- | --- | --- | --- | --- |"]
        for w in windows:
            lines.append(f"| {w['window']} | {w['keyframes']} | {w['ms_per_keyframe']:.0f} | {w['fps']:.1f} | "
                         f"{w['end_error']:.2f} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=900, help="frames per sequence (10 Hz)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--modes", nargs="*", default=list(MODES),
                        help="priors: none, noisy-gt, gt, a shipped prior (tiny-synth) or a checkpoint path")
    parser.add_argument("--out", default="/tmp/bench_slam", help="folder for the run folders")
    parser.add_argument("--results", default="eval/results/slam.md")
    parser.add_argument("--window-sizes", type=int, nargs="*", default=[4, 6, 8, 12])
    parser.add_argument("--window-frames", type=int, default=150)
    parser.add_argument("--speed-frames", type=int, default=200)
    parser.add_argument("--speed-repeats", type=int, default=0, help="timed gt runs for the speed section")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (the machine is shared)")
    parser.add_argument("--without-confidence", action="store_true",
                        help="also run each network prior with its confidence left out of the BA weights")
    parser.add_argument("--prior-alphas", type=float, nargs="*", default=[],
                        help="also run every prior mode with these weights of the depth-prior residual "
                             "(SlamConfig.prior_alpha; the default's rows are the plain ones)")
    args = parser.parse_args()
    args.load_start = os.getloadavg()[0]
    torch.set_num_threads(args.threads)
    runs, paths, windows, speed = [], {}, [], None
    default_alpha = SlamConfig().prior_alpha
    for seed in args.seeds:
        frame_list, gt = render(seed, args.frames)
        paths[seed] = gt.path_length()
        variants = [(mode, mode, True, default_alpha) for mode in args.modes]
        if args.without_confidence:  # network priors once more with the prior weighted alike everywhere
            variants += [(f"{mode} (no confidence)", mode, False, default_alpha)
                         for mode in args.modes if mode not in MODES]
        variants += [(f"{mode} (prior weight {alpha:g})", mode, True, alpha)
                     for mode in args.modes if mode != "none" for alpha in args.prior_alphas]
        for label, mode, confidence, alpha in variants:
            config = SlamConfig(prior_confidence=confidence, prior_alpha=alpha)
            summary = run_slam(frame_list, mode, config, Path(args.out) / f"seed{seed}" / label.replace(" ", "_"),
                               seed=seed)
            t_rel, r_rel, scale = score(gt, summary.trajectory, mode)
            stats = summary.result.stats
            runs.append({"seed": seed, "mode": label, "t_rel": t_rel, "r_rel": r_rel, "scale": scale,
                         "keyframes": len(summary.result.keyframe_indices), "lost": stats["tracking_lost"],
                         "fps": summary.tracking_fps, "cpu_fps": len(frame_list) / stats["track_cpu_seconds"],
                         "terminate": summary.terminate_seconds})
            print(f"seed {seed} {label}: t_rel {t_rel:.2f} % r_rel {r_rel:.2f} deg/100m, "
                  f"{summary.tracking_fps:.1f} frames/s", flush=True)
            atomic_write_text(args.results, markdown(runs, windows, args, paths, speed))
        if seed == args.seeds[0] and args.window_sizes:
            windows = window_study(frame_list, args.window_sizes, args.window_frames)
        if seed == args.seeds[0] and args.speed_repeats:
            speed = speed_study(frame_list, args.speed_frames, args.speed_repeats)
        atomic_write_text(args.results, markdown(runs, windows, args, paths, speed))
    print(markdown(runs, windows, args, paths, speed))
    return 0


if __name__ == "__main__":
    sys.exit(main())
