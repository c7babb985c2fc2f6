"""KITTI odometry benchmark: run the pipeline on sequences 00–10 of a KITTI odometry folder and write the
table the paper reports (t_rel in %, r_rel in deg/100 m per sequence, and their mean pooled over all
segments as the devkit averages).

    python eval/kitti_odometry.py ROOT --prior NAME --out runs/kitti \\
        [--sequences 00 01 ...] [--align none|se3|sim3|scale] [--table eval/results/kitti_odometry.md] [--reuse]

ROOT is the KITTI odometry root (ROOT/sequences/XX with images and calib.txt, ROOT/poses/XX.txt the
ground truth). Each sequence is run through the command line, as a user would:
`slam-prior run ROOT/sequences/XX --dataset kitti --prior NAME --out OUT/XX`, which writes
OUT/XX/trajectory_kitti.txt. With --reuse, sequences whose trajectory file exists are not run again.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import time
from pathlib import Path

from slam_prior.errors import SlamPriorError
from slam_prior.evaluation.kitti import kitti_metric, kitti_metric_pooled
from slam_prior.evaluation.report import kitti_markdown_table, markdown_header, script_command
from slam_prior.evaluation.trajectory import ALIGN_MODES, align
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.trajectory import read_kitti

SEQUENCES = [f"{i:02d}" for i in range(11)]  # the sequences with public ground truth
TRAJECTORY_FILE = "trajectory_kitti.txt"


def pipeline_command(root: Path, sequence: str, prior: str, out: Path) -> list[str]:
    """The `slam-prior run` command line for one sequence."""
    return [
        sys.executable, "-m", "slam_prior.cli", "run", str(root / "sequences" / sequence),
        "--dataset", "kitti", "--prior", prior, "--out", str(out),
    ]  # fmt: skip


def run_pipeline(root: Path, sequence: str, prior: str, out: Path) -> None:
    """`slam-prior run` on one sequence, in a subprocess; raise SlamPriorError when it fails."""
    command = pipeline_command(root, sequence, prior, out)
    print(f"[{sequence}] {shlex.join(command)}", flush=True)
    started = time.perf_counter()
    completed = subprocess.run(command)
    if completed.returncode != 0:
        raise SlamPriorError(f"sequence {sequence}: `slam-prior run` failed with exit code {completed.returncode}")
    print(f"[{sequence}] done in {time.perf_counter() - started:.0f} s", flush=True)


def evaluate_sequence(root: Path, sequence: str, trajectory: Path, align_mode: str):
    """(ground truth, aligned estimate) of one sequence."""
    gt_path = root / "poses" / f"{sequence}.txt"
    if not gt_path.is_file():
        raise SlamPriorError(f"{gt_path}: no ground truth for sequence {sequence} (public only for 00–10)")
    if not trajectory.is_file():
        raise SlamPriorError(f"{trajectory}: the run wrote no trajectory for sequence {sequence}")
    gt = read_kitti(gt_path)
    est, _ = align(gt, read_kitti(trajectory), align_mode)
    return gt, est


def benchmark(root: Path, sequences: list[str], prior: str, out: Path, align_mode: str, reuse: bool):
    """Per-sequence and pooled KITTI results."""
    pairs, per_sequence = [], {}
    for sequence in sequences:
        trajectory = out / sequence / TRAJECTORY_FILE
        if not (reuse and trajectory.is_file()):
            run_pipeline(root, sequence, prior, out / sequence)
        gt, est = evaluate_sequence(root, sequence, trajectory, align_mode)
        pairs.append((gt, est))
        per_sequence[sequence] = r = kitti_metric(gt, est)
        print(f"[{sequence}] t_rel {r.t_rel:.2f} %  r_rel {r.r_rel:.2f} deg/100m  ({r.n_segments} segments)")
    return per_sequence, kitti_metric_pooled(pairs)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("root", type=Path, help="KITTI odometry root (sequences/, poses/)")
    parser.add_argument("--prior", required=True, help="depth prior name or checkpoint for `slam-prior run`")
    parser.add_argument("--out", type=Path, required=True, help="folder for the runs (one sub-folder a sequence)")
    parser.add_argument("--sequences", nargs="+", default=SEQUENCES, help="sequence ids (default 00–10)")
    parser.add_argument("--align", choices=ALIGN_MODES, default="none", help="alignment before scoring (default none)")
    parser.add_argument("--table", type=Path, default=Path("eval/results/kitti_odometry.md"), help="markdown output")
    parser.add_argument("--reuse", action="store_true", help="do not rerun sequences that have a trajectory")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    command = script_command("eval/kitti_odometry.py", argv)
    try:
        per_sequence, pooled = benchmark(args.root, args.sequences, args.prior, args.out, args.align, args.reuse)
    except SlamPriorError as exc:
        print(f"kitti_odometry: error: {exc}", file=sys.stderr)
        return 2
    text = markdown_header("KITTI odometry: t_rel / r_rel", command)
    text += f"Prior: `{args.prior}`; alignment: {args.align}; mean pooled over all segments (devkit).\n\n"
    text += kitti_markdown_table(per_sequence, pooled)
    atomic_write_text(args.table, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
