"""Map quality: the keyframe map fused from the BA depth, from the depth prior corrected to the BA depth
and from that prior refined by the multi-view sweep where it is noisy (`--map-depth ba|prior|multiview`),
per scene and prior, on synthetic sequences with an exact ground-truth mesh.

    .venv/bin/python eval/bench_map.py --scenes driving:150:0 indoor:60:5 --priors gt noisy-gt tiny-synth \
        --out runs/bench_map --results eval/results/map_quality.md

Each scene is tracked once per prior; the three maps are fused from that one run. Reconstruction metrics are
the pipeline's own: the aligned map against the true mesh, distances in metres, precision / recall /
F-score at 2 map voxels, completeness and recall over the part of the true surface the keyframes saw.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from slam_prior.datasets import open_dataset
from slam_prior.evaluation.report import markdown_header, script_command
from slam_prior.evaluation.trajectory import alignment_for_prior
from slam_prior.io.atomic import atomic_write_text
from slam_prior.pipeline import evaluate_run, run_slam, write_map
from slam_prior.slam import SlamConfig
from slam_prior.synthetic import make_sequence, write_kitti_layout
from slam_prior.viz import NullVisualizer

SOURCES = ("ba", "prior", "multiview")


def scene_folder(spec: str, root: Path) -> Path:
    """Render `scene:frames:seed` once into root (KITTI layout); return its sequence folder."""
    scene, frames, seed = spec.split(":")
    folder = root / f"{scene}_{frames}_{seed}"
    sequence = folder / "sequences" / "00"
    if not (folder / "poses" / "00.txt").is_file():
        write_kitti_layout(make_sequence(scene, frames=int(frames), seed=int(seed)), folder, progress=False)
    return sequence


def measure(sequence: Path, prior: str, out: Path) -> list[dict]:
    frames = open_dataset(sequence, kind="kitti")
    summary = run_slam(frames, prior, SlamConfig(), out / "run", progress=False)
    rows = []
    try:
        for source in SOURCES:
            (out / source).mkdir(parents=True, exist_ok=True)
            written = write_map(summary, frames, None, out / source, NullVisualizer(), source)
            if written is None:
                continue
            size = (out / source / "map_mesh.ply").stat().st_size / 2**20
            metrics = evaluate_run(summary, alignment_for_prior(prior), written, frames.gt_mesh_path)
            rows.append({"source": source, "mesh_mib": size, **metrics["reconstruction"],
                         "ate": metrics["trajectory"]["ate_rmse"], "keyframes": len(summary.result.keyframe_indices)})
    finally:
        if summary.keyframe_priors is not None:
            summary.keyframe_priors.close()
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", nargs="+", default=["driving:150:0", "indoor:60:5"],
                        help="scene:frames:seed (the demo drive is driving:150:0)")
    parser.add_argument("--priors", nargs="+", default=["gt", "noisy-gt", "tiny-synth"])
    parser.add_argument("--out", type=Path, default=Path("runs/bench_map"))
    parser.add_argument("--results", type=Path, default=Path("eval/results/map_quality.md"))
    args = parser.parse_args(argv)
    text = markdown_header("Map quality: BA depth, the corrected depth prior and its multi-view refinement",
                           script_command("eval/bench_map.py", argv))
    text += ("| scene | prior | map from | keyframes | ATE m | accuracy m | completeness m | precision | recall | "
             "F-score | threshold m | mesh MiB |\n| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: "
             "| ---: | ---: |\n")
    for spec in args.scenes:
        sequence = scene_folder(spec, args.out / "data")
        for prior in args.priors:
            for row in measure(sequence, prior, args.out / spec.replace(":", "_") / prior):
                line = (f"| {spec} | {prior} | {row['source']} | {row['keyframes']} | {row['ate']:.3f} | "
                        f"{row['accuracy']:.3f} | {row['completeness']:.3f} | {row['precision']:.3f} | "
                        f"{row['recall']:.3f} | {row['fscore']:.3f} | {row['threshold']:.3f} | {row['mesh_mib']:.1f} |")
                text += line + "\n"
                print(line, flush=True)
    atomic_write_text(args.results, text)
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
