"""The paper's CSTM ablation at small scale: train `tiny` identically without CSTM, with CSTM_image and with
CSTM_label on mixed-focal clips, then test zero-shot on clips whose focal lengths lie outside the training
band (and whose scenes were never seen). Metric depth, no alignment.

    .venv/bin/python eval/cstm_ablation.py --shards runs/tiny_synth/shards --work runs/cstm_ablation \
        --steps 1000 --out eval/results/cstm_ablation.md

Training clips: focal 400–1100 px (the first --train-clips of them); test clips: focal < 400 or > 1100 px
(--test-clips of each side). The three runs train side by side, one thread each, same seed, data order,
schedule and losses; their split folders hold links to the shard files. A test frame goes through the same
canonical transform as in training (centred crop, no augmentation) and the metrics are computed on the
metric depth: AbsRel and δ1 are scale-equivariant, so the canonical-space values equal the metric ones.
Resumable: a finished run is not trained again.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

MODES = ("none", "image", "label")
FOCAL_BAND = (400.0, 1100.0)  # pixels


def split_folder(shards: Path, folder: Path, clips: list[dict], index: dict) -> Path:
    """A shard folder holding links to `clips` and their own index.json."""
    folder.mkdir(parents=True, exist_ok=True)
    for clip in clips:
        link = folder / clip["file"]
        if not link.exists():
            link.symlink_to((shards / clip["file"]).resolve())
    (folder / "index.json").write_text(json.dumps(dict(index, clips=clips), indent=1) + "\n")
    return folder


def train_all(train_dir: Path, work: Path, steps: int, init_encoder: Path | None, canonical_focal: float) -> None:
    procs = []
    for mode in MODES:
        out = work / f"run_{mode}"
        if (out / "history.json").is_file() and json.loads((out / "history.json").read_text())[-1]["step"] >= steps:
            continue
        command = [sys.executable, "-m", "slam_prior.cli", "train", "--config", "tiny", "--shards", str(train_dir),
                   "--out", str(out), "--steps", str(steps), "--batch-size", "4", "--crop", "112", "168",
                   "--cstm", mode, "--lr", "3e-4", "--warmup", "100", "--val-clips", "4", "--val-every",
                   str(steps), "--save-every", "200", "--log-every", "50", "--seed", "0"]
        if init_encoder is not None:
            command += ["--init-encoder", str(init_encoder)]
        command += ["--canonical-focal", str(canonical_focal)]
        env = dict(os.environ, OMP_NUM_THREADS="1")
        log = open(work / f"train_{mode}.log", "w")  # noqa: SIM115 (kept open while the process runs)
        procs.append(subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT))
    for proc in procs:
        if proc.wait() != 0:
            raise SystemExit(f"cstm_ablation: a training run failed; see {work}/train_*.log")


def evaluate(run: Path, test_clips: list[dict], mode: str) -> dict:
    import torch

    from slam_prior.prior.checkpoint import load_checkpoint
    from slam_prior.train.data import ShardDataset
    from slam_prior.train.trainer import depth_accuracy

    model, metadata = load_checkpoint(run / "model.pth", expected="tiny")
    data = ShardDataset(test_clips, (112, 168), mode=mode, canonical_focal=metadata["canonical_focal"],
                        input_size=model.config.input_size)
    return depth_accuracy(model, data, torch.device("cpu"), batch_size=1, precision="fp32")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--shards", type=Path, required=True)
    parser.add_argument("--work", type=Path, default=Path("runs/cstm_ablation"))
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--train-clips", type=int, default=400)
    parser.add_argument("--test-clips", type=int, default=30, help="per side of the training band")
    parser.add_argument("--test-shards", type=Path,
                        help="shards of other seeds to test on (default: the last clips of --shards)")
    parser.add_argument("--canonical-focal", type=float, default=1000.0,
                        help="pixels, for all three runs (CSTM_image resizes every image to it)")
    parser.add_argument("--init-encoder", type=Path, metavar="CKPT",
                        help="start all three runs from this checkpoint's encoder under the same fresh decoder")
    parser.add_argument("--out", type=Path, default=Path("eval/results/cstm_ablation.md"))
    args = parser.parse_args(argv)

    from slam_prior.evaluation.report import markdown_header, script_command
    from slam_prior.io.atomic import atomic_write_text
    from slam_prior.train.data import read_index

    command = script_command("eval/cstm_ablation.py", argv)

    index = json.loads((args.shards / "index.json").read_text())
    test_shards = args.test_shards or args.shards
    test_index = json.loads((test_shards / "index.json").read_text())
    low, high = FOCAL_BAND
    inside = [c for c in index["clips"] if low <= c["fx"] <= high][: args.train_clips]
    within = [c for c in test_index["clips"] if low <= c["fx"] <= high][-args.test_clips :]
    below = [c for c in test_index["clips"] if c["fx"] < low][-args.test_clips :]
    above = [c for c in test_index["clips"] if c["fx"] > high][-args.test_clips :]
    args.work.mkdir(parents=True, exist_ok=True)
    train_dir = split_folder(args.shards, args.work / "train", inside, index)
    train_all(train_dir, args.work, args.steps, args.init_encoder, args.canonical_focal)
    tests = {"focal < 400 px": below, "focal 400–1100 px": within, "focal > 1100 px": above}
    rows = []
    for mode in MODES:
        row = {"mode": mode}
        for name, clips in tests.items():
            folder = split_folder(test_shards, args.work / f"test_{len(rows)}_{name[6]}", clips, test_index)
            row[name] = evaluate(args.work / f"run_{mode}", read_index(folder), mode)
        rows.append(row)
    names = {"none": "without CSTM", "image": "CSTM_image", "label": "CSTM_label"}
    text = markdown_header("CSTM ablation (tiny, synthetic, zero-shot on unseen focal lengths)", command)
    start = (f"the ViT encoder of {args.init_encoder} under the same fresh decoder (as the paper starts every "
             "run from one pre-trained ViT)" if args.init_encoder else "the same fresh weights")
    text += (f"Training: {len(inside)} clips × {index['frames_per_clip']} frames with focal {low:.0f}–{high:.0f} px "
             f"(driving and indoor, three aspect ratios), {args.steps} steps, batch 4, crop 112×168, one thread per "
             f"run, the three runs side by side, each from {start}, canonical focal {args.canonical_focal:.0f} px. "
             f"Test: {len(below)} / {len(within)} / "
             f"{len(above)} clips of {'other seeds' if args.test_shards else 'other scenes'} with focal below / "
             "inside / above that band. Metric depth, no alignment, means over images. The paper (KITTI, full "
             "scale): AbsRel 0.568 without CSTM, 0.097 CSTM_image, 0.081 CSTM_label.\n\n")
    text += "| training | " + " | ".join(f"{n} AbsRel | {n} δ1" for n in tests) + " |\n"
    text += "| --- |" + " ---: | ---: |" * len(tests) + "\n"
    for row in rows:
        text += f"| {names[row['mode']]} | " + " | ".join(
            f"{row[n]['abs_rel']:.3f} | {row[n]['delta1']:.3f}" for n in tests) + " |\n"
    atomic_write_text(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
