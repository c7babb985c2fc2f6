"""Held-out accuracy of depth priors: synthetic scenes, seeds and cameras never used in training, and the
real KITTI / NYU frames of ../shared/data/real. Metric depth as predicted (no alignment), normals.

    python eval/heldout_depth.py --prior tiny-synth [--prior runs/x/model.pth ...] [--frames 12]
        [--out eval/results/tiny_synth_heldout.md] [--json OUT]

The synthetic test sequences are rendered on the fly (seeds 9001–9006, which the training shards'
seed-1 plan does not draw; focal lengths chosen between and beyond the KITTI / NYU-like defaults).
Every `--prior` is a shipped name or a checkpoint path, optionally `LABEL=` before it; one table row per
prior and test set.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from depth_benchmark import REAL_ROOT, REAL_SETS, benchmark, real_frames  # noqa: E402

from slam_prior.evaluation.depth import DEFAULT_CAPS  # noqa: E402
from slam_prior.evaluation.report import markdown_header, script_command, write_json  # noqa: E402
from slam_prior.io.atomic import atomic_write_text  # noqa: E402
from slam_prior.prior import DepthPrior  # noqa: E402

# (name, scene, seed, width, height, fx px)
SYNTHETIC_TESTS = (
    ("driving-f450", "driving", 9001, 640, 192, 450.0),
    ("driving-f720", "driving", 9002, 640, 192, 720.0),
    ("driving-f1400-16:9", "driving", 9003, 640, 360, 1400.0),
    ("indoor-f330", "indoor", 9004, 640, 480, 330.0),
    ("indoor-f520", "indoor", 9005, 640, 480, 520.0),
    ("indoor-f900-16:9", "indoor", 9006, 512, 288, 900.0),
)
COLUMNS = ("abs_rel", "delta1", "rmse", "silog")


def synthetic_frames(scene: str, seed: int, width: int, height: int, fx: float, count: int, stride: int = 7):
    from slam_prior.synthetic import make_sequence

    sequence = make_sequence(scene, frames=count * stride, seed=seed, width=width, height=height, fx=fx,
                             shadows=scene == "driving")
    return [sequence[i] for i in range(0, count * stride, stride)]


def labelled(prior: str) -> tuple[str, str]:
    """'LABEL=SPEC' -> (LABEL, SPEC); a bare SPEC is its own label."""
    label, _, spec = prior.rpartition("=")
    return (label or spec, spec)


def evaluate(priors: list[str], count: int, real_root: Path) -> list[dict]:
    rows = []
    loaded = {label: DepthPrior.load(spec) for label, spec in map(labelled, priors)}
    tests = [(name, lambda spec=spec: synthetic_frames(*spec, count), None, None) for name, *spec in SYNTHETIC_TESTS]
    if real_root.is_dir():
        tests += [(f"real-{name}", lambda n=name: real_frames(real_root, n), REAL_SETS[name][1], DEFAULT_CAPS[name])
                  for name in REAL_SETS]
    for name, frames_of, crop, cap in tests:
        frames = frames_of()
        for spec, prior in loaded.items():
            result = benchmark(prior, frames, crop, cap)
            rows.append({"test": name, "prior": spec, **result})
    return rows


def table(rows: list[dict]) -> str:
    head = ("| test | prior | images | " + " | ".join(f"metric {c}" for c in COLUMNS)
            + " | affine abs_rel | normal median ° | normal mean ° |")
    lines = [head, "| --- | --- |" + " ---: |" * (len(COLUMNS) + 4)]
    for r in rows:
        normal = r["normal"] or {}
        n_med = f"{normal['median']:.1f}" if normal else "–"
        n_mean = f"{normal['mean']:.1f}" if normal else "–"
        lines.append(f"| {r['test']} | {r['prior']} | {r['n_images']} | "
                     + " | ".join(f"{r['metric'][c]:.3f}" for c in COLUMNS)
                     + f" | {r['affine_invariant']['abs_rel']:.3f} | {n_med} | {n_mean} |")
    return "\n".join(lines) + "\n"


def synthetic_means(rows: list[dict]) -> str:
    lines = ["| prior | mean metric abs_rel | mean δ1 | mean normal median ° |", "| --- | ---: | ---: | ---: |"]
    for prior in dict.fromkeys(r["prior"] for r in rows):
        mine = [r for r in rows if r["prior"] == prior and not r["test"].startswith("real-")]
        n = len(mine)
        normals = [r["normal"]["median"] for r in mine if r["normal"]]
        lines.append(f"| {prior} | {sum(r['metric']['abs_rel'] for r in mine) / n:.3f} | "
                     f"{sum(r['metric']['delta1'] for r in mine) / n:.3f} | "
                     f"{sum(normals) / max(len(normals), 1):.1f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--prior", action="append", required=True,
                        help="[LABEL=]shipped name or checkpoint (repeatable); LABEL names its table rows")
    parser.add_argument("--frames", type=int, default=12, help="frames per synthetic test sequence (default 12)")
    parser.add_argument("--real-root", type=Path, default=REAL_ROOT)
    parser.add_argument("--out", type=Path, default=Path("eval/results/tiny_synth_heldout.md"))
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    command = script_command("eval/heldout_depth.py", argv)
    rows = evaluate(args.prior, args.frames, args.real_root)
    text = markdown_header("Held-out depth and normal accuracy", command)
    text += ("Synthetic: seeds, scenes and focal lengths not in the training shards; metric depth as predicted "
             "(no scale alignment), all valid pixels up to 200 m. Real: the KITTI (Garg crop, 80 m) and NYU "
             "(Eigen crop, 10 m) frames of ../shared/data/real. Means over images.\n\n")
    text += synthetic_means(rows) + "\n" + table(rows)
    atomic_write_text(args.out, text)
    if args.json:
        write_json(args.json, rows)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
