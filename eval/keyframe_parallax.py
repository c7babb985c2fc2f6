"""The keyframe pairs' translation parallax (slam/parallax.py) that runs of the robustness cases measure, against
the true one where the sequence has depth (the TUM head's sensor, the synthetic drives' renders), beside the
run's ATE: whether a sequence lets a monocular run observe its translation at all.

The true parallax takes the run's own keyframes (so the same pairs), the ground-truth poses and the
ground-truth depth at the BA resolution (mean inverse depth over each BA pixel). Perturbations are those of
eval/bench_robustness.py (`noise S`, `jpeg 95`).

    .venv/bin/python eval/keyframe_parallax.py --cases tum-none tum-gt kitti06-none kitti01-none \
        --perturbations reference "noise 0" "noise 1" "noise 2" "jpeg 95" --results eval/results/keyframe_parallax.md
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np

from slam_prior.datasets import open_dataset
from slam_prior.evaluation.report import markdown_header, script_command
from slam_prior.geometry.resample import mean_inverse_depth
from slam_prior.io.atomic import atomic_write_text
from slam_prior.slam import SlamConfig
from slam_prior.slam.parallax import keyframe_parallax

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_robustness import CASES, run_case  # noqa: E402

PERTURBATIONS = re.compile(r"reference|noise \d+|jpeg 95")  # those that need no environment of their own


def true_parallax(frames, keyframes: np.ndarray, ba_camera, min_disp: float) -> np.ndarray | None:
    """Per consecutive keyframe pair: the parallax of the true poses and depths (None without depth)."""
    poses, disps = [], []
    for index in keyframes:
        frame = frames[int(index)]
        if frame.gt_depth is None or frame.gt_pose is None:
            return None
        disp, _ = mean_inverse_depth(frame.gt_depth, frame.gt_depth > 0, (ba_camera.width, ba_camera.height))
        poses.append(np.linalg.inv(frame.gt_pose))
        disps.append(disp)
    return keyframe_parallax(np.stack(poses), np.stack(disps), np.zeros(len(poses)), ba_camera, min_disp)


def measure(case: str, perturbation: str, out: Path) -> dict:
    result = run_case(case, perturbation, out / f"{case}-{perturbation.replace(' ', '')}")
    slam = result.summary.result
    config = SlamConfig()  # the BA grid and its smallest inverse depth, as the run had them
    camera = slam.intrinsics
    ba_camera = camera.resize(camera.width // config.ba_stride, camera.height // config.ba_stride)
    folder, options = CASES[case][:2]
    truth = true_parallax(open_dataset(folder, **options), slam.keyframe_indices, ba_camera, config.ba.min_disp)
    return {"ate": result.metrics["trajectory"]["ate_rmse"], "keyframes": len(slam.keyframe_indices),
            "estimated": slam.stats["keyframe_parallax"],
            "true": None if truth is None or not len(truth) else float(np.median(truth)),
            "true_max": None if truth is None or not len(truth) else float(truth.max())}


def cell(value: float | None, digits: int = 2) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", nargs="+", choices=sorted(CASES), default=["tum-none", "tum-gt", "kitti06-none",
                                                                          "kitti01-none"])
    parser.add_argument("--perturbations", nargs="+", default=["reference"])
    parser.add_argument("--out", type=Path, default=Path("runs/keyframe_parallax"))
    parser.add_argument("--results", type=Path)
    args = parser.parse_args(argv)
    for perturbation in args.perturbations:
        if not PERTURBATIONS.fullmatch(perturbation):
            parser.error(f"perturbation {perturbation!r}: use reference, 'noise S' or 'jpeg 95'")
    rows = ["| case | perturbation | keyframes | parallax BA px (median pair) | true: median pair | true: widest pair "
            "| ATE m |", "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for case in args.cases:
        for perturbation in args.perturbations:
            m = measure(case, perturbation, args.out)
            rows.append(f"| {case} | {perturbation} | {m['keyframes']} | {cell(m['estimated'])} | {cell(m['true'])} "
                        f"| {cell(m['true_max'])} | {m['ate']:.4f} |")
            print(rows[-1], flush=True)
    if args.results:
        text = markdown_header("Translation parallax of the keyframe pairs", script_command(
            "eval/keyframe_parallax.py", argv)) + "\n".join(rows) + "\n"
        atomic_write_text(args.results, text)


if __name__ == "__main__":
    main()
