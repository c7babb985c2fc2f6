"""Training throughput of the depth-normal trainer: samples/s of whole training steps (data, network
forward + backward, losses, optimiser), for this tree and, side by side in the same run, another checkout.

    .venv/bin/python eval/bench_train.py --shards runs/tiny_synth/shards --compare /tmp/before \
        --threads 2 --runs 5 --out eval/results/train_throughput.md

Each variant runs in its own process (`worker` mode) with the same settings: tiny, crop 168×280,
batch 4, CSTM_label, the default losses. A timed step is `next(batch)` from the trainer's loader (no
loader workers, so data preparation is counted; one variant with the loader worker process that
scripts/train_tiny_synth.sh uses, one with the losses compiled, `--compile-losses`, whose compilation
falls in the warm-up steps) + `train_step`. Variants alternate, run by run, so a
change of machine load hits them alike; each figure is the median over runs of the mean step time of
`--steps` steps after 2 warm-up steps. The worker also prints a breakdown (data, network, losses) and
the top operators of one step under torch.profiler, for the report.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def worker(args: argparse.Namespace) -> None:
    import torch

    from slam_prior.train.trainer import Trainer, TrainSettings

    torch.set_num_threads(args.threads)
    fields = {f.name for f in dataclasses.fields(TrainSettings)}
    options = dict(shards=args.shards, out=tempfile.mkdtemp(), config="tiny", crop=(168, 280), batch_size=4,
                   cstm_mode="label", val_clips=1, workers=args.workers, seed=0)
    if "precision" in fields:
        options["precision"] = args.precision
    if args.compile_losses:
        options["compile_losses"] = True
    trainer = Trainer(TrainSettings(**options))
    loader = iter(trainer._loader())
    for _ in range(2):
        trainer.train_step(next(loader))
    times = []
    for _ in range(args.steps):
        start = time.perf_counter()
        trainer.train_step(next(loader))
        times.append(time.perf_counter() - start)
    result = {"step_s": statistics.mean(times), "samples_per_s": 4 / statistics.mean(times)}
    if args.profile:
        from torch.profiler import ProfilerActivity, profile

        start = time.perf_counter()
        batch = next(loader)
        result["data_s"] = time.perf_counter() - start
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            trainer.train_step(batch)
        result["top_ops"] = prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12,
                                                      max_name_column_width=40)
    print("RESULT " + json.dumps(result))


def run_variant(tree: Path, args: argparse.Namespace, precision: str, workers: int, compiled: bool,
                profile: bool) -> dict:
    command = [sys.executable, str(Path(__file__).resolve()), "worker", "--shards", args.shards,
               "--threads", str(args.threads), "--steps", str(args.steps), "--precision", precision,
               "--workers", str(workers)]
    if profile:
        command.append("--profile")
    if compiled:
        command.append("--compile-losses")
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS=str(args.threads))
    out = subprocess.run(command, cwd=tree, env=env, capture_output=True, text=True, check=True).stdout
    return json.loads(next(line for line in out.splitlines() if line.startswith("RESULT "))[7:])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("mode", nargs="?", default="compare", choices=("compare", "worker"))
    parser.add_argument("--shards", required=True)
    parser.add_argument("--compare", type=Path, nargs="*", default=[],
                        help="other checkouts to measure beside this tree, named by their folders")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--steps", type=int, default=4, help="timed steps per run")
    parser.add_argument("--precision", default="auto", help="(worker) precision of the trainer, if it has one")
    parser.add_argument("--workers", type=int, default=0, help="(worker) data loader processes")
    parser.add_argument("--profile", action="store_true", help="(worker) also profile one step")
    parser.add_argument("--compile-losses", action="store_true", help="(worker) losses through torch.compile")
    parser.add_argument("--out", type=Path, default=Path("eval/results/train_throughput.md"))
    args = parser.parse_args(argv)
    args.shards = str(Path(args.shards).resolve())  # the variants run in their own checkouts
    if args.mode == "worker":
        worker(args)
        return 0

    from slam_prior.evaluation.report import markdown_header, script_command
    from slam_prior.io.atomic import atomic_write_text

    # (name, tree, precision, loader worker processes, compiled losses); the training script runs one loader
    # worker
    variants = [("this tree, bf16 autocast", ROOT, "bf16", 0, False), ("this tree, fp32", ROOT, "fp32", 0, False),
                ("this tree, bf16 autocast, 1 loader worker", ROOT, "bf16", 1, False),
                ("this tree, bf16 autocast, compiled losses", ROOT, "bf16", 0, True)]
    for tree in reversed(args.compare):  # "auto" is bf16 where the checkout's trainer has a precision setting
        variants.insert(0, (f"{tree.name}", tree, "auto", 0, False))
    samples = {name: [] for name, *_ in variants}
    profiles = {}
    load = []
    for run in range(args.runs):
        for name, tree, precision, workers, compiled in variants:
            result = run_variant(tree, args, precision, workers, compiled, profile=run == 0 and workers == 0)
            samples[name].append(result["samples_per_s"])
            if "top_ops" in result:
                profiles[name] = result
            load.append(os.getloadavg()[0])
    base = statistics.median(samples[variants[0][0]])
    command = script_command("eval/bench_train.py", argv)
    text = markdown_header("Training throughput of the depth-normal trainer", command)
    text += (f"tiny, crop 168×280, batch 4, CSTM_label, default losses, {args.threads} threads; median over "
             f"{args.runs} runs of the mean of {args.steps} steps (data + step); 1-minute load average during "
             f"the runs {min(load):.1f}–{max(load):.1f}.\n\n")
    text += "| variant | samples/s (median) | runs | step s | × first row |\n| --- | ---: | --- | ---: | ---: |\n"
    for name, *_ in variants:
        median = statistics.median(samples[name])
        runs = " ".join(f"{v:.2f}" for v in samples[name])
        text += f"| {name} | {median:.2f} | {runs} | {4 / median:.2f} | {median / base:.2f} |\n"
    for name, result in profiles.items():
        text += (f"\n## One step of '{name}' under torch.profiler (data preparation of that batch "
                 f"{result['data_s']:.3f} s, not in the table)\n\n```\n{result['top_ops']}```\n")
    atomic_write_text(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
