"""Depth and normal benchmark of a depth prior on frames with ground truth.

    python eval/depth_benchmark.py (--pretrained NAME | --checkpoint PATH)
        (--real kitti|nyu [--real-root DIR] | --dataset PATH [--kind KIND])
        [--crop garg|eigen|none] [--max-depth M] [--limit N] [--out eval/results/depth_<set>.md] [--json OUT]

Data: the real KITTI / NYU frames in ../shared/data/real (read through their test_annotations.json:
intrinsics, depth PNG scale), or any sequence `slam_prior.datasets.open_dataset` reads whose frames carry
`gt_depth` (and `gt_normal` for the normal metrics), e.g. a synthetic test set. Reports, as means over
images: metric depth (the prior's metric output as is) and affine-invariant depth (after a least-squares
scale and shift per image), and normal errors where ground-truth normals exist.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable
from pathlib import Path

from tqdm import tqdm

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError
from slam_prior.evaluation.averaging import average_metrics
from slam_prior.evaluation.depth import CROPS, DEFAULT_CAPS, depth_metrics
from slam_prior.evaluation.normal import normal_metrics
from slam_prior.evaluation.report import markdown_header, script_command, write_json
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.images import read_depth_png, read_rgb
from slam_prior.io.shared_data import shared_dir
from slam_prior.types import Frame

REAL_ROOT = shared_dir() / "data" / "real"
REAL_SETS = {"kitti": ("kitti_demo", "garg"), "nyu": ("nyu_demo", "eigen")}  # folder, usual crop

DEPTH_COLUMNS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "log10", "delta1", "delta2", "delta3", "silog")
NORMAL_COLUMNS = ("mean", "median", "rmse", "a1", "a2", "a3")


def real_frames(root: Path, name: str) -> list[Frame]:
    """The real frames of one set, with intrinsics and depth scale from its annotation file."""
    folder = root / REAL_SETS[name][0]
    annotations = folder / "test_annotations.json"
    if not annotations.is_file():
        raise SlamPriorError(f"{annotations}: annotation file not found; pass --real-root (the shared data/real)")
    frames = []
    for index, entry in enumerate(json.loads(annotations.read_text())["files"]):
        # paths in the file start with data/<set>/ (relative to the original repository root)
        rgb_path = root / entry["rgb"].split("/", 1)[1]
        rgb = read_rgb(rgb_path)
        h, w = rgb.shape[:2]
        frames.append(
            Frame(
                index=index,
                timestamp=float(index),
                rgb=rgb,
                intrinsics=Pinhole(*entry["cam_in"], width=w, height=h),
                gt_depth=read_depth_png(root / entry["depth"].split("/", 1)[1], entry["depth_scale"]),
                source=str(rgb_path),
            )
        )
    return frames


def dataset_frames(path: Path, kind: str, limit: int | None) -> Iterable[Frame]:
    from slam_prior.datasets import open_dataset

    return open_dataset(path, kind=kind, end=limit)


def load_prior(pretrained: str | None, checkpoint: Path | None):
    try:
        from slam_prior.prior import DepthPrior
    except ImportError as exc:
        raise SlamPriorError(f"the depth prior is not available in this installation ({exc})") from None
    return DepthPrior.from_checkpoint(checkpoint) if checkpoint else DepthPrior.from_pretrained(pretrained)


def benchmark(prior, frames: Iterable[Frame], crop: str | None, max_depth: float | None) -> dict:
    """Mean metric / affine-invariant depth metrics and, where available, normal metrics over the frames."""
    metric, affine, normals = [], [], []
    for frame in tqdm(frames, desc="depth benchmark", unit="frame"):
        if frame.gt_depth is None:
            raise SlamPriorError(f"{frame.source or frame.index}: frame has no ground-truth depth")
        prediction = prior.infer(frame.rgb, frame.intrinsics)
        metric.append(depth_metrics(prediction.depth, frame.gt_depth, max_depth=max_depth, crop=crop))
        affine.append(depth_metrics(prediction.depth, frame.gt_depth, max_depth=max_depth, crop=crop, affine=True))
        if frame.gt_normal is not None and prediction.normal is not None:
            normals.append(normal_metrics(prediction.normal, frame.gt_normal, mask=frame.gt_depth > 0))
    if not metric:
        raise SlamPriorError("depth benchmark: no frames")
    return {
        "n_images": len(metric),
        "metric": average_metrics(metric).as_dict(),
        "affine_invariant": average_metrics(affine).as_dict(),
        "normal": average_metrics(normals).as_dict() if normals else None,
    }


def markdown_tables(results: dict) -> str:
    lines = ["| depth | " + " | ".join(DEPTH_COLUMNS) + " |", "| --- |" + " ---: |" * len(DEPTH_COLUMNS)]
    for name in ("metric", "affine_invariant"):
        lines.append(f"| {name} | " + " | ".join(f"{results[name][c]:.4f}" for c in DEPTH_COLUMNS) + " |")
    if results["normal"]:
        lines += [
            "",
            "| normal [deg, %] | " + " | ".join(NORMAL_COLUMNS) + " |",
            "| --- |" + " ---: |" * len(NORMAL_COLUMNS),
            "| prior | " + " | ".join(f"{results['normal'][c]:.2f}" for c in NORMAL_COLUMNS) + " |",
        ]
    return "\n".join(lines) + "\n"


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--pretrained", help="name of a shipped prior (DepthPrior.from_pretrained)")
    which.add_argument("--checkpoint", type=Path, help="checkpoint file (DepthPrior.from_checkpoint)")
    data = parser.add_mutually_exclusive_group(required=True)
    data.add_argument("--real", choices=sorted(REAL_SETS), help="the real KITTI or NYU frames")
    data.add_argument("--dataset", type=Path, help="a sequence with ground-truth depth (e.g. a synthetic test set)")
    parser.add_argument("--real-root", type=Path, default=REAL_ROOT, help=f"folder of the real frames ({REAL_ROOT})")
    parser.add_argument("--kind", default="auto", help="dataset kind for --dataset (default: detect)")
    parser.add_argument("--crop", choices=[*CROPS, "none"], help="evaluation crop (default: garg KITTI, eigen NYU)")
    parser.add_argument("--max-depth", type=float, help="depth cap in metres (default: 80 KITTI, 10 NYU, none)")
    parser.add_argument("--limit", type=int, help="use only the first N frames")
    parser.add_argument("--out", type=Path, help="markdown output (default eval/results/depth_<set>.md)")
    parser.add_argument("--json", type=Path, help="also write the results as JSON")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    command = script_command("eval/depth_benchmark.py", argv)
    set_name = args.real or args.dataset.name
    crop = args.crop if args.crop else (REAL_SETS[args.real][1] if args.real else None)
    crop = None if crop == "none" else crop
    max_depth = args.max_depth if args.max_depth else DEFAULT_CAPS.get(args.real)
    try:
        if args.real:
            frames = real_frames(args.real_root, args.real)[: args.limit]
        else:
            frames = dataset_frames(args.dataset, args.kind, args.limit)
        results = benchmark(load_prior(args.pretrained, args.checkpoint), frames, crop, max_depth)
    except SlamPriorError as exc:
        print(f"depth_benchmark: error: {exc}", file=sys.stderr)
        return 2
    results.update(prior=str(args.checkpoint or args.pretrained), data=set_name, crop=crop, max_depth=max_depth)
    text = markdown_header(f"Depth / normal benchmark on {set_name}", command)
    text += (
        f"Prior: `{results['prior']}`; {results['n_images']} images; crop: {crop or 'none'}; "
        f"depth cap: {max_depth or 'none'} m; means over images.\n\n"
    )
    text += markdown_tables(results)
    atomic_write_text(args.out or Path(f"eval/results/depth_{set_name}.md"), text)
    if args.json:
        write_json(args.json, results)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
