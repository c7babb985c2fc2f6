"""Place recognition (slam/places.py) on rendered drives against their ground truth: every `--stride`-th frame is a
keyframe; each is queried against the keyframes at least `--min-gap` keyframes older, and its most similar one is
called a revisit when the similarity passes a threshold; the filters of the loop closer (slam/loops.py) are added one
by one: consistency (one of the previous keyframe's most similar within 4 keyframes), then the drift bound (the two
within 1 m + 5 % of the path between them; here on the true poses, in a run on the estimate). A retrieval is true
when the two frames are truly within 5 m and 30°. Reports, per threshold, the retrievals made, their precision,
and the recall over the keyframes that truly have an older keyframe that close.

    .venv/bin/python eval/bench_places.py --drives runs/loop_1800_77_laps2 runs/loop_4541_77 \
        --results eval/results/place_recognition.md
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from slam_prior.evaluation.report import markdown_header, script_command
from slam_prior.geometry.rotation import rotation_angle_deg
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.trajectory import read_kitti
from slam_prior.pipeline import TRUE_LOOP_DEG, TRUE_LOOP_M
from slam_prior.slam.loops import LoopOptions
from slam_prior.slam.places import PlaceIndex

THRESHOLDS = (0.3, 0.4, 0.5)


def truly_close(A: np.ndarray, B: np.ndarray) -> bool:
    D = np.linalg.inv(A) @ B
    return bool(np.linalg.norm(D[:3, 3]) < TRUE_LOOP_M and rotation_angle_deg(D[:3, :3]) < TRUE_LOOP_DEG)


def drive_rows(root: Path, stride: int, o: LoopOptions) -> list[str]:
    images = sorted((root / "sequences" / "00" / "image_2").glob("*.png"))[::stride]
    poses = read_kitti(root / "poses" / "00.txt").poses[::stride]
    index = PlaceIndex()
    best: list[tuple[int, float, list[int]]] = []  # per keyframe: most similar older one, its similarity, top 3
    for k, path in enumerate(images):
        index.add(k, cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB))
        hits = index.query(k, 0, k - o.min_gap, o.similar)
        best.append((hits[0][0], hits[0][1], [j for j, _ in hits]) if hits else (-1, 0.0, []))
    centres = poses[:, :3, 3]
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(centres, axis=0), axis=1))])
    revisits = [k for k in range(len(poses)) if k > o.min_gap and any(
        truly_close(poses[j], poses[k]) for j in np.flatnonzero(np.linalg.norm(centres[: k - o.min_gap + 1]
                                                                               - centres[k], axis=1) < TRUE_LOOP_M))]
    rows = []
    for filters in ("none", "consistent", "consistent, drift bound"):
        for threshold in THRESHOLDS:
            made = true = found = 0
            for k, (j, score, _) in enumerate(best):
                if j < 0 or score < threshold:
                    continue
                if filters != "none" and (k == 0 or not any(abs(j - i) <= o.consistency for i in best[k - 1][2])):
                    continue
                bound = o.drift_floor_m + o.drift * (path[k] - path[j])
                if filters.endswith("bound") and np.linalg.norm(centres[k] - centres[j]) > bound:
                    continue
                made += 1
                hit = truly_close(poses[j], poses[k])
                true += hit
                found += hit and k in revisits
            precision = f"{100 * true / made:.1f} %" if made else "–"
            recall = f"{100 * found / len(revisits):.1f} %" if revisits else "–"
            rows.append(f"| {root.name} | {len(images)} | {len(revisits)} | {filters} | "
                        f"{threshold:.1f} | {made} | {precision} | {recall} |")
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--drives", nargs="+", type=Path, required=True, help="folders of `slam-prior synth`")
    parser.add_argument("--stride", type=int, default=3, help="frames per keyframe")
    parser.add_argument("--results", type=Path, default=Path("eval/results/place_recognition.md"))
    args = parser.parse_args(argv)
    o = LoopOptions()
    text = markdown_header("Place recognition on synthetic drives", script_command("eval/bench_places.py", argv))
    text += (f"One keyframe every {args.stride} frames; queries against keyframes at least {o.min_gap} back; true: "
             f"within {TRUE_LOOP_M:.0f} m and {TRUE_LOOP_DEG:.0f}° in the ground truth.\n\n"
             "| drive | keyframes | with a true revisit | filters | min similarity | retrievals | precision | "
             "recall |\n| --- | ---: | ---: | --- | ---: | ---: | ---: | ---: |\n")
    for root in args.drives:
        for row in drive_rows(root, args.stride, o):
            print(row, flush=True)
            text += row + "\n"
    atomic_write_text(args.results, text)
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
