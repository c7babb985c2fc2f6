"""Speed of the depth-normal prior: the ViT presets (S, L, giant2) at 616×1064 (latency, peak memory) and
`tiny` at 196×644 (fps), in fp32 and under bf16 autocast, with the bf16 depth's deviation from the fp32
depth of the same weights.

Weights are random (speed does not depend on them) unless --tiny names trained tiny priors (shipped
names such as tiny-synth, or checkpoints; measured in turns in the same process, a call of each per round,
so that their ratios hold while the shared machine's load changes). Each figure is the median of --runs
timed calls after --warmup untimed ones; "network" times the forward pass on a
model-input tensor, "infer" the whole DepthPrior.infer recipe on a real KITTI frame (resize, pad, network,
un-pad, upsample), alone, in a batch, and resized to the model's width first.

    .venv/bin/python eval/bench_prior.py --threads 1 2 --out eval/results/prior_speed.md
    .venv/bin/python eval/bench_prior.py --models vit_large vit_giant2 --runs 2 --out eval/results/prior_speed_large.md
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from heldout_depth import labelled  # the same [LABEL=]PRIOR arguments (eval/ is the script's folder)

from slam_prior.evaluation.report import machine_description
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.images import read_rgb
from slam_prior.io.shared_data import shared_dir
from slam_prior.prior import DepthPrior, build_model
from slam_prior.prior.checkpoint import OFFICIAL_METADATA
from slam_prior.prior.device import autocast

KITTI_FRAME = shared_dir() / "data/real/kitti_demo/rgb/0000000005.png"
KITTI_K = (707.0493, 707.0493, 604.0814, 180.5066)


def median_seconds(calls: list, warmup: int, runs: int) -> list[tuple[float, float]]:
    """Median wall-clock and median process CPU time (all threads) of each call, seconds. The calls take
    turns, one run each per round, so that a change of the machine's load hits all of them alike."""
    for _ in range(warmup):
        for call in calls:
            call()
    wall, cpu = [[] for _ in calls], [[] for _ in calls]
    for _ in range(runs):
        for k, call in enumerate(calls):
            start, start_cpu = time.perf_counter(), time.process_time()
            call()
            wall[k].append(time.perf_counter() - start)
            cpu[k].append(time.process_time() - start_cpu)
    return [(statistics.median(w), statistics.median(c)) for w, c in zip(wall, cpu, strict=True)]


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux reports KiB


def load(name: str, precision: str, tiny: str | None) -> DepthPrior:
    if name == "tiny" and tiny:
        return DepthPrior.load(tiny, precision=precision)
    torch.manual_seed(0)
    return DepthPrior(build_model(name), OFFICIAL_METADATA, precision=precision)


def network_call(prior: DepthPrior, x: torch.Tensor):
    def call():
        with torch.inference_mode(), autocast(prior.device, prior.precision):
            prior.model(x, all_iterations=False)
    return call


def bench(name: str, image: np.ndarray, warmup: int, runs: int, precision: str, specs: list[tuple[str, str | None]],
          batch: int) -> list[dict]:
    """One row per (label, tiny checkpoint or None) of `specs`, all measured in turns (see median_seconds)."""
    priors = [load(name, precision, tiny) for _, tiny in specs]
    rss_loaded = peak_rss_mib()
    x = torch.randn(1, 3, *priors[0].config.input_size).contiguous(memory_format=torch.channels_last)
    network = median_seconds([network_call(prior, x) for prior in priors], warmup, runs)
    recipe = median_seconds([lambda prior=prior: prior.infer(image, KITTI_K) for prior in priors], warmup, runs)
    # the same frame at the model's own width (644×194 for tiny): no costly resampling before or after
    w_in = priors[0].config.input_size[1]
    scale = w_in / image.shape[1]
    small = cv2.resize(image, (w_in, round(image.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    small_k = tuple(scale * v for v in KITTI_K)
    model_size = median_seconds([lambda prior=prior: prior.infer(small, small_k) for prior in priors], warmup, runs)
    for prior in priors:
        prior.batch_size = batch
    batched = median_seconds([lambda prior=prior: prior.infer([image] * batch, KITTI_K) for prior in priors],
                             warmup, max(runs // batch, 2))
    rows = []
    for k, ((label, tiny), prior) in enumerate(zip(specs, priors, strict=True)):
        deviation = np.nan, np.nan
        if precision != "fp32":
            reference = load(name, "fp32", tiny).infer(image, KITTI_K).depth
            relative = np.abs(prior.infer(image, KITTI_K).depth / np.maximum(reference, 1e-6) - 1.0)
            deviation = float(np.median(relative)), float(np.quantile(relative, 0.99))
        rows.append({
            "name": f"{name} ({label})" if name == "tiny" and tiny else name, "precision": precision,
            "deviation": deviation, "input": "×".join(map(str, prior.config.input_size)),
            "iters": prior.config.iters, "params": sum(p.numel() for p in prior.model.parameters()) / 1e6,
            "network_ms": 1000 * network[k][0], "infer_ms": 1000 * recipe[k][0],
            "batch_ms": 1000 * batched[k][0] / batch, "model_size_ms": 1000 * model_size[k][0],
            "network_cpu_ms": 1000 * network[k][1], "infer_cpu_ms": 1000 * recipe[k][1],
            "rss_loaded": rss_loaded, "rss_peak": peak_rss_mib(),
        })
    return rows


def deviation_cell(deviation: tuple[float, float]) -> str:
    median, p99 = deviation
    return "–" if np.isnan(median) else f"{100 * median:.2f} % / {100 * p99:.2f} %"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, nargs="+", default=[2], help="intra-op thread counts to try")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None, help="write a markdown table here")
    parser.add_argument("--precisions", nargs="+", default=["fp32", "bf16"], choices=["fp32", "bf16"])
    parser.add_argument("--models", nargs="+", default=["tiny", "vit_small"],
                        choices=["tiny", "vit_small", "vit_large", "vit_giant2"])
    parser.add_argument("--tiny", nargs="+", default=[None], metavar="[LABEL=]PRIOR",
                        help="trained tiny priors (shipped names or checkpoints) instead of random weights, "
                             "measured side by side")
    parser.add_argument("--batch", type=int, default=4, help="images per forward pass of the batched infer column")
    args = parser.parse_args()
    image = read_rgb(KITTI_FRAME)
    load_before = os.getloadavg()[0]
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        for name in args.models:
            specs = [labelled(spec) if spec else ("", None) for spec in (args.tiny if name == "tiny" else [None])]
            for precision in args.precisions:
                runs = 4 * args.runs if name == "tiny" else args.runs
                rows += [row | {"threads": threads}
                         for row in bench(name, image, args.warmup, runs, precision, specs, args.batch)]
    load_after = os.getloadavg()[0]
    lines = [
        "# Depth prior speed (CPU, fp32 and bf16 autocast)",
        "",
        f"Command: `.venv/bin/python eval/bench_prior.py {' '.join(sys.argv[1:])}`",
        f"Machine: {machine_description()}, torch {torch.__version__}; "
        f"1-minute load average {load_before:.1f} before, {load_after:.1f} after (the machine is shared).",
        f"Medians of {4 * args.runs} (tiny) / {args.runs} (ViT) runs after {args.warmup} warm-up; random "
        "weights unless named; infer = full recipe on the 1242×375 KITTI frame 0000000005.png (network "
        f"input, output at 1242×375); batch {args.batch} = infer on a list of {args.batch} copies, per frame; "
        "model-size image = the frame resized to the model input width (644×194 for tiny) first.",
        "",
        "| model | precision | threads | input H×W | iters | params (M) | network ms | network fps | infer ms "
        f"| infer fps | infer fps, batch {args.batch} | infer fps, model-size image | network CPU ms | infer CPU ms "
        "| peak RSS MiB | depth vs fp32: median / p99 relative |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['name']} | {r['precision']} | {r['threads']} | {r['input']} | {r['iters']} | {r['params']:.1f} | "
            f"{r['network_ms']:.0f} | {1000 / r['network_ms']:.1f} | {r['infer_ms']:.0f} | "
            f"{1000 / r['infer_ms']:.1f} | {1000 / r['batch_ms']:.1f} | {1000 / r['model_size_ms']:.1f} | "
            f"{r['network_cpu_ms']:.0f} | {r['infer_cpu_ms']:.0f} | {r['rss_peak']:.0f} | "
            + deviation_cell(r["deviation"]) + " |"
        )
    lines += ["", "CPU ms is the process CPU time per call summed over threads: with one thread it is what the "
              "call takes on an otherwise idle core, a figure that other jobs on the machine disturb less.",
              "", "Peak RSS is the process maximum so far (the Python runtime and earlier rows included); "
              f"after loading the last model it was {rows[-1]['rss_loaded']:.0f} MiB."]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out is not None:
        atomic_write_text(args.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
