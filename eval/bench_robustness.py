"""Robustness of the tracking result to changes a user would not call different: each real sequence of
../shared/data/real (KITTI 06 and 01 heads monocular, TUM fr1/rpy head RGB-D and monocular) and the demo
drive (150 frames, seed 0; tiny-synth, monocular and ground-truth depth), and the `-height` cases with the
camera's height above the road (`--camera-height`: KITTI's 1.65 m, the drive's own from its synthetic.json),
each run as `slam-prior run` runs it, under

- `reference`: 2 torch threads, the default precision, the frames as read;
- `1 thread`: one torch thread (other reduction orders in the BA and the network);
- `fp32` (network priors only): the prior without bf16 autocast (on a CPU where `auto` means bf16);
- `noise S`: Gaussian noise of σ = 1 grey level on every frame (seed S), rounded back to 8 bits;
- `jpeg 95`: every frame re-encoded as JPEG at quality 95;
- `avx2 kernels` (CPUs with AVX-512 only): the same run with torch, oneDNN, MKL, OpenBLAS, NumPy and OpenCV
  held to their AVX2 code paths, the rounding of a CPU without AVX-512 as far as software can choose it.

Per case the median and the spread (max − min) of ATE (m; Sim3-aligned monocular, unaligned with a metric
prior, as the pipeline scores them) and, on the drive, of KITTI t_rel (%), against the targets of issue 28
(ATE spread ≤ 25 % of the median on the real sequences, t_rel spread ≤ 0.5 percentage points on the drive).
Each run is a subprocess of this script (its own threads and environment). `--slam NAME=VALUE` changes a
SlamConfig setting in every run (VALUE a Python literal, NAME dotted into nested options), e.g.
`--slam global_ba.iterations=(8,8) flow_preset='fast'`.

    .venv/bin/python eval/bench_robustness.py --results eval/results/robustness.md [--cases tum-none ...]
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import statistics
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from slam_prior.cpu import cpu_isa
from slam_prior.datasets.kitti_odometry import KITTI_CAMERA_HEIGHT
from slam_prior.evaluation.report import markdown_header, script_command
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.shared_data import shared_dir

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_ground import DEMO, HELD_OUT, HELD_OUT_SYNTH  # noqa: E402

REAL = shared_dir() / "data" / "real"
SYNTHETIC = "synthetic"  # the camera height the drive's synthetic.json records
# case -> (folder, loader options, prior, drive: scored by t_rel, camera height: m, SYNTHETIC or None)
CASES = {
    "kitti06-none": (REAL / "kitti_odometry_slices/sequences/06", {"kind": "kitti", "camera": 0}, "none", False, None),
    "kitti01-none": (REAL / "kitti_odometry_slices/sequences/01", {"kind": "kitti", "camera": 0}, "none", False, None),
    "kitti06-height": (REAL / "kitti_odometry_slices/sequences/06", {"kind": "kitti", "camera": 0}, "none", False,
                       KITTI_CAMERA_HEIGHT),
    "kitti01-height": (REAL / "kitti_odometry_slices/sequences/01", {"kind": "kitti", "camera": 0}, "none", False,
                       KITTI_CAMERA_HEIGHT),
    "tum-gt": (REAL / "tum_fr1_rpy_head", {"kind": "tum", "camera": "fr1"}, "gt", False, None),
    "tum-none": (REAL / "tum_fr1_rpy_head", {"kind": "tum", "camera": "fr1"}, "none", False, None),
    "tum-tiny-synth": (REAL / "tum_fr1_rpy_head", {"kind": "tum", "camera": "fr1"}, "tiny-synth", False, None),
    "demo-tiny-synth": (DEMO, {"kind": "kitti"}, "tiny-synth", True, None),
    "demo-none": (DEMO, {"kind": "kitti"}, "none", True, None),
    "demo-gt": (DEMO, {"kind": "kitti"}, "gt", True, None),
    "demo-none-height": (DEMO, {"kind": "kitti"}, "none", True, SYNTHETIC),
    "demo-tiny-synth-height": (DEMO, {"kind": "kitti"}, "tiny-synth", True, SYNTHETIC),
    "heldout-none-height": (HELD_OUT, {"kind": "kitti"}, "none", True, SYNTHETIC),
    "heldout-tiny-synth-height": (HELD_OUT, {"kind": "kitti"}, "tiny-synth", True, SYNTHETIC),
}
NETWORK_PRIORS = {"tiny-synth"}
NOISE_SEEDS = (0, 1, 2)
# environment variables that hold each library to its AVX2 kernels on a CPU that has AVX-512
AVX2_ENVIRONMENT = {
    "ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2",
    "OPENBLAS_CORETYPE": "Haswell",
    "NPY_DISABLE_CPU_FEATURES": "AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL AVX512_SPR",
    "OPENCV_CPU_DISABLE": "AVX512F,AVX512-COMMON,AVX512-SKX,AVX512-CLX,AVX_VNNI",
}


class PerturbedFrames(Sequence):
    """Frames of a sequence with their images changed as they are read: `noise` (σ = 1 grey level, seeded
    by the seed and the frame index) or `jpeg` (re-encoded at quality 95); other attributes of the base."""

    def __init__(self, base, kind: str, seed: int = 0):
        self.base, self.kind, self.seed = base, kind, seed

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, n):
        frame = self.base[n]
        rgb = frame.rgb
        if self.kind == "noise":
            rng = np.random.default_rng([self.seed, frame.index])
            rgb = np.clip(np.rint(rgb + rng.normal(0.0, 1.0, rgb.shape)), 0, 255).astype(np.uint8)
        else:
            ok, data = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
            rgb = np.ascontiguousarray(cv2.imdecode(data, cv2.IMREAD_COLOR)[..., ::-1])
        return replace(frame, rgb=rgb)

    def __getattr__(self, attr):
        if attr == "base":
            raise AttributeError(attr)
        return getattr(self.base, attr)


def perturbations(prior: str) -> list[str]:
    names = ["reference", "1 thread"]
    if prior in NETWORK_PRIORS:
        names.append("fp32")
    names += [f"noise {s}" for s in NOISE_SEEDS] + ["jpeg 95"]
    if "AVX-512" in cpu_isa():
        names.append("avx2 kernels")
    return names


def with_settings(config, settings: Sequence[str]):
    """`config` (a settings dataclass) with each NAME=VALUE of `settings` applied; NAME may be dotted
    (`frontend.window=8`)."""
    for item in settings:
        name, _, text = item.partition("=")
        config = _with(config, name.split("."), ast.literal_eval(text))
    return config


def _with(options, names: list[str], value):
    if not hasattr(options, names[0]):
        raise SystemExit(f"--slam: {type(options).__name__} has no setting {names[0]!r}")
    if len(names) > 1:
        value = _with(getattr(options, names[0]), names[1:], value)
    return replace(options, **{names[0]: value})


def run_case(case: str, perturbation: str, out: Path, settings: Sequence[str] = ()):
    """One run of `case` in this process, as `slam-prior run` runs it (threads, precision and frames as the
    perturbation says, the SlamConfig changed by `settings`): the pipeline's result."""
    import torch

    from slam_prior.datasets import open_dataset
    from slam_prior.pipeline import PipelineOptions, run_pipeline
    from slam_prior.slam import SlamConfig
    from slam_prior.synthetic.kitti_writer import synthetic_camera_height

    folder, options, prior, _, height = CASES[case]
    if height == SYNTHETIC:
        height = synthetic_camera_height(folder)
    torch.set_num_threads(1 if perturbation == "1 thread" else 2)
    frames = open_dataset(folder, **options)
    readout = frames.rolling_shutter_readout
    if perturbation.startswith("noise"):
        frames = PerturbedFrames(frames, "noise", int(perturbation.split()[1]))
    elif perturbation == "jpeg 95":
        frames = PerturbedFrames(frames, "jpeg")
    run = PipelineOptions(prior=prior, map=False, progress=False, rolling_shutter=readout,
                          precision="fp32" if perturbation == "fp32" else "auto",
                          slam=with_settings(SlamConfig(camera_height=height), settings))
    return run_pipeline(frames, run, out)


def run_one(case: str, perturbation: str, out: Path, settings: Sequence[str] = ()) -> dict:
    """`run_case`'s scores as a dict."""
    result = run_case(case, perturbation, out, settings)
    t = result.metrics["trajectory"]
    stats = result.summary.result.stats
    return {"ate": t["ate_rmse"], "t_rel": t["t_rel"], "keyframes": stats["keyframes"],
            "lost": stats["tracking_lost"]}


def run_subprocess(case: str, perturbation: str, out: Path, settings: Sequence[str]) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1" if perturbation == "1 thread" else "2")
    if perturbation == "avx2 kernels":
        env.update(AVX2_ENVIRONMENT)
    command = [sys.executable, __file__, "--one", case, perturbation, "--out", str(out), "--slam", *settings]
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{case} / {perturbation} failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def spread_row(case: str, rows: list[dict], drive: bool) -> str:
    ates = [r["ate"] for r in rows]
    ate_median, ate_spread = statistics.median(ates), max(ates) - min(ates)
    cells = [case, f"{ate_median:.4f}", f"{ate_spread:.4f}", f"{100 * ate_spread / ate_median:.0f} %"]
    if drive:
        t_rels = [r["t_rel"] for r in rows]
        t_spread = max(t_rels) - min(t_rels)
        cells += [f"{statistics.median(t_rels):.2f}", f"{t_spread:.2f}", "yes" if t_spread <= 0.5 else "no"]
    else:
        cells += ["–", "–", "yes" if ate_spread <= 0.25 * ate_median else "no"]
    return "| " + " | ".join(cells) + " |"


def ensure_drives(cases: list[str]) -> None:
    """Render the demo and held-out drives the cases need and this machine lacks."""
    for folder, synth in ((DEMO, ["--scene", "driving", "--frames", "150", "--seed", "0"]), (HELD_OUT, HELD_OUT_SYNTH)):
        if any(CASES[c][0] == folder for c in cases) and not (folder.parent.parent / "poses" / "00.txt").is_file():
            subprocess.run([sys.executable, "-m", "slam_prior.cli", "synth", *synth, "--out",
                            str(folder.parent.parent)], check=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    parser.add_argument("--out", type=Path, default=Path("runs/bench_robustness"))
    parser.add_argument("--results", type=Path, default=Path("eval/results/robustness.md"))
    parser.add_argument("--slam", nargs="*", default=[], metavar="NAME=VALUE",
                        help="SlamConfig settings changed in every run, e.g. global_ba.iterations=(8,8)")
    parser.add_argument("--one", nargs=2, metavar=("CASE", "PERTURBATION"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    from slam_prior.slam import SlamConfig

    with_settings(SlamConfig(), args.slam)  # a wrong name stops here, before any run
    if args.one:
        print(json.dumps(run_one(*args.one, args.out, args.slam)))
        return 0
    if any(CASES[c][0].is_relative_to(REAL) for c in args.cases) and not REAL.is_dir():
        print(f"no real data at {REAL}; set SLAM_PRIOR_SHARED or pick --cases demo-*", file=sys.stderr)
        return 2
    ensure_drives(args.cases)
    text = markdown_header("Robustness of the tracking result to perturbations that change nothing a user would "
                           "call different", script_command("eval/bench_robustness.py", argv))
    runs = "| case | perturbation | ATE m | t_rel % | keyframes | lost |\n| --- | --- | ---: | ---: | ---: | ---: |\n"
    summary = ("| case | ATE median m | ATE spread m | spread / median | t_rel median % | t_rel spread pp | "
               "within target |\n| --- | ---: | ---: | ---: | ---: | ---: | --- |\n")
    for case in args.cases:
        rows = []
        for perturbation in perturbations(CASES[case][2]):
            row = run_subprocess(case, perturbation, args.out / case / perturbation.replace(" ", "_"), args.slam)
            rows.append(row)
            t_rel = "–" if row["t_rel"] is None else f"{row['t_rel']:.2f}"
            line = f"| {case} | {perturbation} | {row['ate']:.4f} | {t_rel} | {row['keyframes']} | {row['lost']} |"
            runs += line + "\n"
            print(line, flush=True)
        summary += spread_row(case, rows, CASES[case][3]) + "\n"
    atomic_write_text(args.results, text + "## Spread\n\n" + summary + "\n## Runs\n\n" + runs)
    print(summary)
    print(f"wrote {args.results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
