"""Loop closure on synthetic drives that come back: each drive tracked with and without `--loop-closure`, ATE
(unaligned with a metric prior), KITTI t_rel, the loops accepted / rejected, their precision against the ground
truth (frames truly within 5 m and 30°) and the share of the run's time spent looking for and closing them;
with `--vertical-lines on off`, each with and without the vertical held to the image's vertical lines. The ATE is
split along the ground truth's vertical (the normal of the plane its positions span: the drives are flat) and
across it.

The drives are rendered once into runs/loop_<frames>_<seed>[_laps<K>] (`slam-prior synth --laps K`).

    .venv/bin/python eval/bench_loops.py --results eval/results/loop_closure.md \
        --drives 1800:77:1 1800:77:2 --priors noisy-gt
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from slam_prior.evaluation.report import markdown_header, script_command
from slam_prior.evaluation.trajectory import align
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.trajectory import read_kitti

SP = str(Path(sys.executable).with_name("slam-prior"))


def drive_folder(frames: int, seed: int, laps: int) -> Path:
    root = Path("runs") / (f"loop_{frames}_{seed}" + (f"_laps{laps}" if laps > 1 else ""))
    if not (root / "poses" / "00.txt").is_file():
        subprocess.run([SP, "-q", "synth", "--scene", "driving", "--frames", str(frames), "--seed", str(seed),
                        "--laps", str(laps), "--out", str(root)], check=True)
    return root / "sequences" / "00"


def run(folder: Path, prior: str, loops: bool, vertical: bool, out: Path) -> dict:
    if not (out / "metrics.json").is_file():
        subprocess.run([SP, "-q", "run", str(folder), "--prior", prior, "--no-map", "--out", str(out),
                        "--loop-closure" if loops else "--no-loop-closure",
                        "--vertical-lines" if vertical else "--no-vertical-lines"], check=True)
    return json.loads((out / "metrics.json").read_text())


def vertical_split(gt_kitti: Path, est_kitti: Path, mode: str) -> tuple[float, float]:
    """RMSE (m) of the position error along the ground truth's vertical and across it, after the run's own
    alignment (`mode`: none for a metric run, sim3 for a monocular one)."""
    gt, est = read_kitti(gt_kitti), read_kitti(est_kitti)
    est = align(gt, est, mode)[0]
    truth, estimate = gt.poses[:, :3, 3], est.poses[:, :3, 3]
    up = np.linalg.svd(truth - truth.mean(0))[2][-1]
    error = estimate - truth
    along = error @ up
    across = error - along[:, None] * up
    return float(np.sqrt((along**2).mean())), float(np.sqrt((across**2).sum(1).mean()))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--drives", nargs="+", default=["1800:77:1", "1800:77:2"], metavar="FRAMES:SEED:LAPS")
    parser.add_argument("--priors", nargs="+", default=["noisy-gt"])
    parser.add_argument("--vertical-lines", nargs="+", choices=["on", "off"], default=["off"])
    parser.add_argument("--out", type=Path, default=Path("runs/bench_loops"))
    parser.add_argument("--results", type=Path, default=Path("eval/results/loop_closure.md"))
    args = parser.parse_args(argv)
    text = markdown_header("Loop closure on synthetic drives that come back",
                           script_command("eval/bench_loops.py", argv))
    text += ("| drive | prior | vertical lines | loop closure | ATE m | of it vertical / horizontal m | t_rel % | "
             "r_rel °/100m | loops accepted | rejected | precision | loop time share |\n"
             "| --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n")
    for spec in args.drives:
        frames, seed, laps = (int(v) for v in spec.split(":"))
        folder = drive_folder(frames, seed, laps)
        for prior, vertical, loops in [(p, v == "on", lc) for p in args.priors for v in args.vertical_lines
                                   for lc in (False, True)]:
            name = (f"{frames}_{seed}_laps{laps}_{prior}{'_vertical' if vertical else ''}_"
                    f"{'loops' if loops else 'none'}")
            m = run(folder, prior, loops, vertical, args.out / name)
            t, speed = m["trajectory"], m["speed"]
            along, across = vertical_split(folder.parent.parent / "poses" / "00.txt",
                                           args.out / name / "trajectory_kitti.txt", t["align"])
            found = m.get("loops", {})
            precision = found.get("precision")
            share = found.get("seconds", 0.0) / max(speed["frames"] / speed["overall_fps"], 1e-9)
            line = (f"| {frames} frames, seed {seed}, {laps} lap{'s' if laps > 1 else ''} | {prior} | "
                    f"{'on' if vertical else 'off'} | {'on' if loops else 'off'} | {t['ate_rmse']:.2f} | "
                    f"{along:.2f} / {across:.2f} | {t['t_rel']:.2f} | {t['r_rel']:.2f} | "
                    f"{found.get('accepted', '–')} | {found.get('rejected', '–')} | "
                    f"{'–' if precision is None else f'{100 * precision:.0f} %'} | "
                    f"{'–' if not loops else f'{100 * share:.1f} %'} |")
            text += line + "\n"
            print(line, flush=True)
    atomic_write_text(args.results, text)
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
