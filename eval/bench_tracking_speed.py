"""Tracking speed of source trees side by side (a commit against another, `git worktree` or `git archive` copies),
each run a subprocess that imports the tree's `slam_prior`, the trees in turns: tracking frames/s, where the
tracking's time goes (per frame: new keyframes' matching and window BA, the vertical lines, the rest — the motion
filter, the loop search, the road planes waited for, the bookkeeping), the final BA, and the result (t_rel, ATE,
keyframes), with whether each tree's trajectory equals the first tree's bit for bit. A child that imports any of
the package from outside its tree stops the benchmark.

    .venv/bin/python eval/bench_tracking_speed.py --trees /tmp/before . --cases demo-noisy-gt kitti06-none \\
        --results eval/results/tracking_speed.md [--avx2]

`--avx2` holds the libraries to their AVX2 kernels (bench_robustness.AVX2_ENVIRONMENT): the code paths of a CPU
without AVX-512, on a CPU that has it (not its speed: the cores stay those of this CPU).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from slam_prior.evaluation.report import markdown_header, script_command
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.shared_data import shared_dir
from slam_prior.synthetic.kitti_writer import synthetic_camera_height

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_ground import DEMO, HELD_OUT  # noqa: E402
from bench_robustness import AVX2_ENVIRONMENT, CASES, SYNTHETIC, ensure_drives  # noqa: E402

# the robustness cases and the drives with the noisy ground-truth depth (the tracking without a network's time)
SPEED_CASES = {**CASES, "demo-noisy-gt": (DEMO, {"kind": "kitti"}, "noisy-gt", True, None),
               "heldout-noisy-gt": (HELD_OUT, {"kind": "kitti"}, "noisy-gt", True, None)}

# run in the child with the tree's slam_prior first on the path: only API that every tree compared has
CHILD = """
import hashlib, json, sys
import numpy as np
import slam_prior
from slam_prior.datasets import open_dataset
from slam_prior.pipeline import PipelineOptions, run_pipeline
from slam_prior.slam import SlamConfig
folder, options, prior, height, out = json.loads(sys.argv[1])
frames = open_dataset(folder, **options)
run = PipelineOptions(prior=prior, map=False, progress=False, rolling_shutter=frames.rolling_shutter_readout,
                      slam=SlamConfig(camera_height=height))
result = run_pipeline(frames, run, out)
s, t = result.summary.result.stats, result.metrics["trajectory"]
poses = np.ascontiguousarray(result.summary.trajectory.poses)
sources = [m.__file__ for name, m in list(sys.modules.items())
           if name.split(".")[0] in ("slam_prior", "third_party_adapters") and getattr(m, "__file__", None)]
print(json.dumps({"fps": result.summary.tracking_fps, "frames": s["frames"], "keyframes": s["keyframes"],
                  "track": s["track_seconds"], "keyframe": s["keyframe_seconds"], "vertical": s["vertical_seconds"],
                  "final": s["terminate_seconds"], "t_rel": t["t_rel"], "ate": t["ate_rmse"],
                  "hash": hashlib.sha1(poses.tobytes()).hexdigest(), "sources": sources}))
"""
PARTS = ("keyframe", "vertical")  # stats seconds inside the tracking time only (the loop and road stats also count
# the final checks at the end of a run)


def tree_label(tree: Path) -> str:
    """The tree's commit (short hash, "+changes" when files differ from it), or its folder name when it is not the
    top of a git checkout."""
    def git(*args: str) -> str | None:
        done = subprocess.run(["git", "-C", str(tree), *args], capture_output=True, text=True, check=False)
        return done.stdout.strip() if done.returncode == 0 else None

    top = git("rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != tree.resolve():
        return tree.name
    return git("rev-parse", "--short", "HEAD") + ("+changes" if git("status", "--porcelain", "--untracked-files=no")
                                                  else "")


def run_child(tree: Path, case: str, avx2: bool, out: Path) -> dict:
    folder, options, prior, _, height = SPEED_CASES[case]
    if height == SYNTHETIC:
        height = synthetic_camera_height(folder)
    env = dict(os.environ, PYTHONPATH=str(tree.resolve()), OMP_NUM_THREADS="2",
               SLAM_PRIOR_SHARED=str(shared_dir()))
    if avx2:
        env.update(AVX2_ENVIRONMENT)
    spec = json.dumps([str(folder), options, prior, height, str(out)])
    # -P: not the working folder first on the path, so that the tree's slam_prior is the one imported
    done = subprocess.run([sys.executable, "-P", "-c", CHILD, spec], env=env, capture_output=True, text=True,
                          check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{case} on {tree} failed:\n{done.stderr[-2000:]}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    elsewhere = [f for f in result["sources"] if not Path(f).resolve().is_relative_to(tree.resolve())]
    if elsewhere:
        raise RuntimeError(f"{tree}: the child imported {elsewhere[0]} from outside the tree")
    return result


def _number(value: float | None, digits: int) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def row(case: str, label: str, runs: list[dict], reference_hash: str) -> str:
    frames = runs[0]["frames"]
    for r in runs:
        r["rest"] = r["track"] - sum(r[k] for k in PARTS)
    per_frame = {k: 1e3 * statistics.median(r[k] for r in runs) / frames for k in ("track", *PARTS, "rest")}
    same = "yes" if all(r["hash"] == reference_hash for r in runs) else "no"
    rates = [r["fps"] for r in runs]
    cells = [case, label, f"{statistics.median(rates):.2f}", f"{min(rates):.2f}–{max(rates):.2f}",
             *(f"{per_frame[k]:.1f}" for k in ("track", *PARTS, "rest")),
             f"{statistics.median(r['final'] for r in runs):.2f}", f"{runs[0]['keyframes']}",
             _number(runs[0]["t_rel"], 2), _number(runs[0]["ate"], 4), same]
    return "| " + " | ".join(cells) + " |"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trees", nargs="+", type=Path, default=[Path(".")],
                        help="source trees (the first: the reference)")
    parser.add_argument("--cases", nargs="+", default=["demo-noisy-gt", "demo-none-height", "kitti06-none"],
                        choices=list(SPEED_CASES))
    parser.add_argument("--repeats", type=int, default=3, help="runs of each tree, in turns")
    parser.add_argument("--avx2", action="store_true", help="the libraries held to their AVX2 kernels")
    parser.add_argument("--results", type=Path, default=Path("eval/results/tracking_speed.md"))
    args = parser.parse_args(argv)
    folders = {SPEED_CASES[c][0] for c in args.cases}
    ensure_drives([c for c in CASES if CASES[c][0] in folders])  # the drives the cases need, rendered if missing
    labels = [tree_label(t) for t in args.trees]
    kernels = "AVX2 kernels (`--avx2`)" if args.avx2 else "the CPU's own kernels"
    text = markdown_header("Tracking speed, source trees side by side",
                           script_command("eval/bench_tracking_speed.py", argv))
    text += (f"Kernels: {kernels}; 2 torch threads (the tracking itself runs on one). Trees: "
             + ", ".join(f"{lab} (`{t}`)" for lab, t in zip(labels, args.trees, strict=True))
             + f". Medians of {args.repeats} runs each, the trees in turns.\n\n"
             "Milliseconds per frame of the tracking (medians of each run's own): all of it, then the new keyframes "
             "(matching their edges and the window BA), the vertical lines, and the rest (the motion filter, the loop "
             "search, the road planes the tracking waited for, the bookkeeping). t_rel, ATE and keyframes of the "
             "first run; \"same\": every run's trajectory (positions and rotations) equals the first tree's first "
             "run bit for bit.\n\n"
             "| case | tree | tracking frames/s | range | track | new keyframes | verticals | rest | final BA s "
             "| keyframes | t_rel % | ATE m | same |\n"
             "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |\n")
    with tempfile.TemporaryDirectory() as scratch:
        for case in args.cases:
            runs: dict[int, list[dict]] = {n: [] for n in range(len(args.trees))}
            for repeat in range(args.repeats):
                for n, tree in enumerate(args.trees):
                    runs[n].append(run_child(tree, case, args.avx2, Path(scratch) / f"{case}-{n}-{repeat}"))
            for n, label in enumerate(labels):
                line = row(case, label, runs[n], runs[0][0]["hash"])
                text += line + "\n"
                print(line, flush=True)
    atomic_write_text(args.results, text)
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
