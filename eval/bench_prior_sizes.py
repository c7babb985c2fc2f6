"""Speed of the depth prior at smaller network inputs (`--prior-size`) and with int8 linear layers, in fp32 on
the CPU: ViT-S (random weights) and the shipped tiny-synth, `infer` on the 1242×375 KITTI frame.

Every configuration of a model is timed in turns in one process (bench_prior.median_seconds), so the ratios
hold while the machine's load changes. int8 is torch.ao dynamic quantisation of the nn.Linear layers (the ViT's
attention projections and MLPs; weights int8 per tensor, activations quantised per call); the attention
product itself and the decoder's convolutions stay fp32. The depth columns compare each output with the
model's own fp32 output at its default size (median / p99 of |d / d_ref − 1| over the frame): for tiny-synth,
whose weights are trained, that is the change a user sees; ViT-S's random weights say nothing of accuracy,
which needs the real checkpoint to judge.

    .venv/bin/python eval/bench_prior_sizes.py --out eval/results/prior_sizes.md
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
from bench_prior import KITTI_FRAME, KITTI_K, median_seconds  # eval/ is the script's folder

from slam_prior.evaluation.report import machine_description
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.images import read_rgb
from slam_prior.prior import DepthPrior, build_model
from slam_prior.prior.checkpoint import OFFICIAL_METADATA

SIZES = {"vit_small": [(616, 1064), (448, 784), (308, 532), (224, 392)],
         "tiny-synth": [(196, 644), (168, 560), (140, 476), (112, 364)]}


def load(model: str, size: tuple[int, int], int8: bool) -> DepthPrior:
    if model == "tiny-synth":
        prior = DepthPrior.load("tiny-synth", precision="fp32", input_size=size)
    else:
        torch.manual_seed(0)
        prior = DepthPrior(build_model(model), OFFICIAL_METADATA, precision="fp32", input_size=size)
    if int8:
        prior.model = torch.ao.quantization.quantize_dynamic(prior.model, {torch.nn.Linear}, dtype=torch.qint8)
    return prior


def deviation(depth: np.ndarray, reference: np.ndarray) -> str:
    good = (reference > 0) & (depth > 0)
    relative = np.abs(depth[good] / reference[good] - 1.0)
    return f"{100 * np.median(relative):.2f} % / {100 * np.quantile(relative, 0.99):.1f} %"


def bench(model: str, image: np.ndarray, runs: int) -> list[dict]:
    configs = [(size, int8) for size in SIZES[model] for int8 in (False, True)]
    priors = [load(model, size, int8) for size, int8 in configs]
    with torch.inference_mode():
        times = median_seconds([lambda p=p: p.infer(image, KITTI_K) for p in priors], 1, runs)
        reference = priors[0].infer(image, KITTI_K).depth
        rows = []
        for (size, int8), prior, (wall, cpu) in zip(configs, priors, times, strict=True):
            rows.append({"model": model, "size": size, "int8": int8, "infer_ms": 1000 * wall, "cpu_ms": 1000 * cpu,
                         "speed_up": times[0][0] / wall,
                         "deviation": deviation(prior.infer(image, KITTI_K).depth, reference)})
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", nargs="+", default=list(SIZES), choices=list(SIZES))
    parser.add_argument("--runs", type=int, default=5, help="timed calls of each configuration (tiny-synth: 4×)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    image = read_rgb(KITTI_FRAME)
    rows = []
    for model in args.models:
        rows += bench(model, image, 4 * args.runs if model == "tiny-synth" else args.runs)
    lines = ["# The depth prior at smaller network inputs and with int8 linear layers", "",
             f"Command: `.venv/bin/python eval/bench_prior_sizes.py {' '.join(sys.argv[1:])}`", "",
             f"Machine: {machine_description()}, torch {torch.__version__}, {args.threads} threads, fp32.", "",
             "`infer` on the 1242×375 KITTI frame 0000000005.png (resize into the input, network, upsampling to "
             "1242×375, normals): median of the timed calls, the configurations of a model in turns. Depth: the "
             "change from the model's fp32 output at its default size (median / p99 relative); ViT-S has random "
             "weights, so its change says nothing of accuracy (that needs the released checkpoint).", "",
             "| model | input H×W | linear layers | infer ms | frames/s | CPU ms | speed-up | depth change |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | --- |"]
    for r in rows:
        lines.append(f"| {r['model']} | {r['size'][0]}×{r['size'][1]} | {'int8' if r['int8'] else 'fp32'} | "
                     f"{r['infer_ms']:.0f} | {1000 / r['infer_ms']:.1f} | {r['cpu_ms']:.0f} | {r['speed_up']:.2f}× | "
                     f"{r['deviation']} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out is not None:
        atomic_write_text(args.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
