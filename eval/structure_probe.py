"""How much local depth structure has a trained prior learned, and can it learn more?

    python eval/structure_probe.py --shards runs/tiny_synth/shards_fine --prior tiny-synth [--fit-steps 100]
        [--out eval/results/tiny_synth_structure.md]

1. Probe: the depth loss terms of the final refinement iteration (SILog, RPNL, VNL; same sampled boxes and
   triplets for every row) on un-augmented training frames and on the held-out validation clips, beside
   predictions made from the truth itself: exact, ×2, box-blurred by 5 / 15 / 31 px, and one constant
   depth (the median). RPNL normalises depth by median and mean absolute deviation inside random boxes,
   so a constant prediction scores 1.0 whatever its level: a prior near 1.0 has learned no structure
   inside its boxes, however good its global depth layout (log-depth correlation with the truth).
2. Fit (--fit-steps N > 0): N AdamW steps of the training loss from the prior's weights on (a) one fixed
   batch of un-augmented frames, (b) the frames of a few clips with the training augmentation, (c) the
   whole training set with augmentation; after each, RPNL and SILog on the fixed batch and on the
   validation frames. (a) ≪ (b) ≪ (c) in gain separates memorising images from learning structure.
"""

from __future__ import annotations

import argparse
import copy
import sys
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader, default_collate

from slam_prior.evaluation.report import markdown_header, script_command
from slam_prior.io.atomic import atomic_write_text
from slam_prior.prior import DepthPrior
from slam_prior.prior.device import autocast
from slam_prior.train import losses
from slam_prior.train.data import Augmentation, ShardDataset, read_index, split_clips
from slam_prior.train.objective import LossSettings
from slam_prior.train.trainer import training_loss

CROP = (168, 280)  # the training crop of the shipped recipe
LOSSES = LossSettings()  # the default weights and sample counts of training


@dataclass
class Probe:
    """A fixed batch with the samples its RPNL and VNL are scored on (drawn once, shared by every row)."""

    batch: dict
    reference: tuple
    triplets: torch.Tensor

    @classmethod
    def of(cls, batch: dict, seed: int = 1) -> Probe:
        gt, mask = batch["depth"], batch["depth_mask"]
        generator = torch.Generator().manual_seed(seed)
        boxes = losses.random_boxes(gt.shape[0], gt.shape[2], gt.shape[3], LOSSES.num_boxes, generator=generator)
        reference = losses.rpnl_reference(gt, mask, boxes, LOSSES.rpnl_samples, generator)
        return cls(batch, reference, losses.sample_triplets(mask, LOSSES.num_triplets, generator))

    def terms(self, depth: torch.Tensor) -> dict[str, float]:
        gt, mask, k = self.batch["depth"], self.batch["depth_mask"], self.batch["intrinsics"]
        depth = depth.clamp_min(0.1)
        return {
            "silog": float(losses.silog_loss(depth, gt, mask, LOSSES.variance_focus)),
            "rpnl": float(losses.rpnl_loss(depth, gt, mask, reference=self.reference)),
            "vnl": float(losses.vnl_loss(depth, gt, k, mask, triplets=self.triplets)),
            "log_corr": log_correlation(depth, gt, mask),
        }


def log_correlation(depth: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> float:
    """Mean over images of the correlation of log predicted and log true depth on valid pixels."""
    values = []
    for d, g, m in zip(depth, gt, mask, strict=True):
        pair = torch.stack([d[m].log(), g[m].log()])
        values.append(float(torch.corrcoef(pair)[0, 1]) if m.sum() > 2 else float("nan"))
    return sum(values) / len(values)


def truth_based(batch: dict) -> dict[str, torch.Tensor]:
    """Reference predictions made from the labels (invalid pixels filled with the median label)."""
    gt, mask = batch["depth"], batch["depth_mask"]
    filled = torch.where(mask, gt, gt[mask].median())

    def blurred(size: int) -> torch.Tensor:
        return F.avg_pool2d(F.pad(filled, (size // 2,) * 4, mode="replicate"), size, stride=1)

    return {"truth": gt, "truth × 2": 2 * gt, "truth, 5 px box blur": blurred(5),
            "truth, 15 px box blur": blurred(15), "truth, 31 px box blur": blurred(31),
            "constant (median)": torch.full_like(gt, float(gt[mask].median()))}


def predict(model: torch.nn.Module, batch: dict, precision: str) -> torch.Tensor:
    model.eval()
    with torch.inference_mode(), autocast(torch.device("cpu"), precision):
        return model(batch["image"].contiguous(memory_format=torch.channels_last), all_iterations=False)["depth"]


def fit(model: torch.nn.Module, batches, steps: int, lr: float, precision: str) -> torch.nn.Module:
    """A copy of `model` after `steps` AdamW steps of the default training loss on `batches` (an iterator)."""
    model = copy.deepcopy(model).train()
    optimizer = torch.optim.AdamW(model.parameters(), lr, weight_decay=0.01)
    generator = torch.Generator().manual_seed(0)
    for _ in range(steps):
        loss, _ = training_loss(model, next(batches), LOSSES, generator, torch.device("cpu"), precision)
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
    return model


def forever(dataset: ShardDataset, batch_size: int, seed: int):
    """Shuffled batches without end, a new augmentation draw each epoch."""
    epoch = 0
    while True:
        dataset.set_epoch(epoch)
        loader = DataLoader(dataset, batch_size=batch_size, shuffle=True, drop_last=True,
                            generator=torch.Generator().manual_seed(seed + epoch))
        yield from loader
        epoch += 1


def fixed(batch: dict):
    while True:
        yield batch


def table(rows: list[tuple[str, dict, dict]]) -> str:
    head = ("| prediction | train SILog | train RPNL | train VNL | train log-corr | val SILog | val RPNL | val VNL "
            "| val log-corr |\n| --- |" + " ---: |" * 8 + "\n")
    cells = ("silog", "rpnl", "vnl", "log_corr")
    return head + "".join(f"| {name} | " + " | ".join(f"{a[c]:.3f}" for c in cells) + " | "
                          + " | ".join(f"{b[c]:.3f}" for c in cells) + " |\n" for name, a, b in rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--shards", required=True, help="training shards of the prior (slam-prior synth --clips)")
    parser.add_argument("--prior", default="tiny-synth", help="shipped name or checkpoint of a tiny-input prior")
    parser.add_argument("--val-clips", type=int, default=8, help="clips held out at the end, as in training")
    parser.add_argument("--images", type=int, default=8, help="frames in each probe batch")
    parser.add_argument("--fit-steps", type=int, default=0, help="steps of each fit experiment (0: probe only)")
    parser.add_argument("--fit-clips", type=int, default=3, help="clips of fit experiment (b)")
    parser.add_argument("--lr", type=float, default=2e-4)
    parser.add_argument("--precision", default="bf16", choices=["bf16", "fp32"])
    parser.add_argument("--out", type=Path, default=Path("eval/results/tiny_synth_structure.md"))
    args = parser.parse_args(argv)
    command = script_command("eval/structure_probe.py", argv)
    torch.manual_seed(0)
    prior = DepthPrior.load(args.prior, precision=args.precision)
    model = prior.model
    train_clips, val_clips = split_clips(read_index(args.shards), args.val_clips)
    common = {"crop": CROP, "mode": prior.metadata["cstm_mode"], "input_size": prior.config.input_size,
              "canonical_focal": float(prior.metadata["canonical_focal"])}
    step = max(len(train_clips) // args.images, 1)
    plain = ShardDataset(train_clips[::step][: args.images], **common)
    train_probe = Probe.of(default_collate([plain[plain.clips[c]["frames"] * c] for c in range(len(plain.clips))]))
    val = ShardDataset(val_clips, **common)
    val_probe = Probe.of(default_collate([val[i] for i in range(0, len(val), max(len(val) // args.images, 1))]))

    rows = [(args.prior, train_probe.terms(predict(model, train_probe.batch, args.precision)),
             val_probe.terms(predict(model, val_probe.batch, args.precision)))]
    train_refs, val_refs = truth_based(train_probe.batch), truth_based(val_probe.batch)
    rows += [(name, train_probe.terms(train_refs[name]), val_probe.terms(val_refs[name])) for name in train_refs]
    text = markdown_header("Local depth structure of a trained prior", command)
    text += (f"Probe batches: {len(train_probe.batch['depth'])} un-augmented training frames (one per "
             f"{step}th clip) and {len(val_probe.batch['depth'])} validation frames, crop {CROP[0]}×{CROP[1]} "
             f"of the {prior.config.input_size[0]}×{prior.config.input_size[1]} input, canonical depth; "
             f"the prior's final iteration under {args.precision}.\n\n" + table(rows))
    if args.fit_steps > 0:
        augmented = Augmentation()
        few = ShardDataset(train_clips[: args.fit_clips], augmentation=augmented, seed=0, **common)
        full = ShardDataset(train_clips, augmentation=augmented, seed=0, **common)
        experiments = [
            ("(a) the fixed train probe batch, un-augmented", fixed(train_probe.batch)),
            (f"(b) {len(few)} frames of {args.fit_clips} clips, augmented", forever(few, 4, 0)),
            (f"(c) all {len(full)} training frames, augmented", forever(full, 4, 0)),
        ]
        fit_rows = []
        for name, batches in experiments:
            fitted = fit(model, batches, args.fit_steps, args.lr, args.precision)
            fit_rows.append((f"{name}, {args.fit_steps} steps",
                             train_probe.terms(predict(fitted, train_probe.batch, args.precision)),
                             val_probe.terms(predict(fitted, val_probe.batch, args.precision))))
        text += (f"\n## Fitting from the prior's weights ({args.fit_steps} AdamW steps at lr {args.lr}, batch 4 "
                 f"(8 for (a)), the default training loss, {args.precision})\n\n" + table(rows[:1] + fit_rows))
    atomic_write_text(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
