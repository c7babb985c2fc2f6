"""Train the `tiny` depth-normal network on synthetic shards; compare the ViT encoder with a small
convolutional encoder feeding the same RAFT-DPT decoder, for equal wall-clock time.

    OMP_NUM_THREADS=1 .venv/bin/python eval/train_tiny.py train --encoder vit --shards S --out O --seconds 200
    .venv/bin/python eval/train_tiny.py report --runs O/vit O/conv --command "..." --out eval/results/train_tiny.md

`train` runs one encoder through slam_prior.train.Trainer (same data, losses, schedule and seed) and
stops after `--seconds`; `report` writes the markdown table from the runs' history.json files;
`overfit` fits one fixed batch of un-augmented frames with each depth state and loss weighting and writes
the final AbsRel and predicted / true median depths: a check that the network can learn per-image metric
scale at all.
scripts/train_tiny.sh runs both encoders side by side (one thread each, so they share the machine alike).

The convolutional encoder exists only for this comparison: the network config has no encoder choice,
so its weights do not load as a `tiny` checkpoint.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from slam_prior.io.atomic import atomic_write_text
from slam_prior.prior import build_model
from slam_prior.prior.config import ModelConfig, get_config


class ConvBlock(nn.Module):
    """x + conv(relu(gn(conv(relu(gn(x))))))."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.GroupNorm(8, dim), nn.ReLU(), nn.Conv2d(dim, dim, 3, padding=1),
            nn.GroupNorm(8, dim), nn.ReLU(), nn.Conv2d(dim, dim, 3, padding=1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


class ConvTokenEncoder(nn.Module):
    """A small CNN with the ViT encoder's interface: ([4 token tensors B×(1 + R + h·w)×D], (h, w)).

    Stride-2 stem to 1/8, area resampling to the 1/14 patch grid, residual blocks there; the class and
    register tokens are linear maps of the global mean feature.
    """

    def __init__(self, config: ModelConfig, blocks: int = 3) -> None:
        super().__init__()
        d, p = config.embed_dim, config.patch_size
        self.patch_size, self.num_learn = p, 1 + config.num_registers
        self.stem = nn.Sequential(
            nn.Conv2d(3, d // 4, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(d // 4, d // 2, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(d // 2, d, 3, stride=2, padding=1),
        )
        self.blocks = nn.Sequential(*(ConvBlock(d) for _ in range(blocks)))
        self.learn = nn.Linear(d, self.num_learn * d)
        self.norm = nn.LayerNorm(d, eps=1e-6)

    def forward(self, image: torch.Tensor) -> tuple[list[torch.Tensor], tuple[int, int]]:
        h, w = -(-image.shape[-2] // self.patch_size), -(-image.shape[-1] // self.patch_size)
        x = self.blocks(F.interpolate(self.stem(image), size=(h, w), mode="area"))
        learn = self.learn(x.mean(dim=(2, 3))).view(x.shape[0], self.num_learn, -1)
        tokens = self.norm(torch.cat([learn, x.flatten(2).transpose(1, 2)], dim=1))
        return [tokens] * 4, (h, w)


def build(encoder: str, depth_state: str | None = None):
    config = get_config("tiny") if depth_state is None else replace(get_config("tiny"), depth_state=depth_state)
    model = build_model(config)
    if encoder == "conv":
        model.encoder = ConvTokenEncoder(model.config)
    return model


def train_one(args: argparse.Namespace) -> None:
    from slam_prior.train.trainer import TrainSettings, train

    torch.manual_seed(args.seed)
    settings = TrainSettings(
        shards=args.shards, out=str(Path(args.out) / args.encoder), config="tiny", steps=args.steps,
        batch_size=args.batch_size, crop=tuple(args.crop), lr=args.lr, warmup=args.warmup, val_clips=args.val_clips,
        val_every=args.val_every, log_every=args.log_every, save_every=args.val_every, seed=args.seed,
        time_limit=args.seconds, device="cpu",
    )
    model = build(args.encoder)
    params = sum(p.numel() for p in model.encoder.parameters())
    record = train(settings, model)
    record["encoder_parameters"] = params
    atomic_write_text(Path(settings.out) / "summary.json", json.dumps(record, indent=1) + "\n")
    print(json.dumps(record))


OVERFIT_VARIANTS = (  # (depth state, SILog weight, only SILog)
    ("linear", 1.0, False), ("linear", 1.0, True), ("linear", 10.0, False),
    ("log", 1.0, False), ("log", 1.0, True), ("log", 10.0, False),
)


def overfit_one(batch: dict, depth_state: str, silog: float, silog_only: bool, args: argparse.Namespace) -> dict:
    """Fit `batch` for args.steps AdamW steps (bf16 autocast as the trainer); final AbsRel and median ratios."""
    from dataclasses import replace

    from slam_prior.train.objective import TERMS, LossSettings, sequence_loss

    torch.manual_seed(args.seed)
    model = build(args.encoder, depth_state).train()
    weights = {t: 0.0 for t in TERMS if t != "silog"} if silog_only else {}
    settings = replace(LossSettings(), silog=silog, **weights)
    optimizer = torch.optim.AdamW(model.parameters(), args.lr, weight_decay=0.01)
    mask, truth = batch["depth_mask"], batch["depth"]
    for step in range(args.steps):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            outputs = model(batch["image"])
        outputs = {k: [v.float() for v in val] if isinstance(val, list) else val.float() for k, val in outputs.items()}
        loss, _ = sequence_loss(outputs, batch, settings, torch.Generator().manual_seed(step))
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
    depth = outputs["depth"].detach()
    abs_rel = float(((depth - truth).abs() / truth)[mask].mean())
    ratios = [float((depth[i] / truth[i])[mask[i]].median()) for i in range(len(depth))]
    return {"depth_state": depth_state, "silog": silog, "silog_only": silog_only, "abs_rel": abs_rel,
            "ratios": ratios}


def overfit(args: argparse.Namespace) -> None:
    """The learnability check: can the network fit per-image metric scale on one fixed batch? One row per
    variant of the depth state and the loss weights, written as a markdown table."""
    from slam_prior.evaluation.report import markdown_header
    from slam_prior.train.data import ShardDataset, read_index

    clips = read_index(args.shards)[: args.frames * args.clip_stride : args.clip_stride]
    data = ShardDataset(clips, tuple(args.crop), input_size=tuple(args.input_size))
    items = [data[i * clips[0]["frames"]] for i in range(len(clips))]  # the first frame of each clip
    batch = {k: torch.stack([item[k] for item in items]) for k in items[0]}
    truth = ", ".join(f"{batch['depth'][i][batch['depth_mask'][i]].median():.1f}" for i in range(len(items)))
    rows = []
    for depth_state, silog, silog_only in OVERFIT_VARIANTS:
        row = overfit_one(batch, depth_state, silog, silog_only, args)
        rows.append(row)
        print(json.dumps(row), flush=True)
    text = markdown_header("Learnability of metric scale: the tiny network fitting one fixed batch", args.command)
    text += (f"One batch of {len(items)} un-augmented frames (first frame of every {args.clip_stride}th clip; true "
             f"median canonical depths {truth} m), crop {args.crop[0]}×{args.crop[1]} in "
             f"{args.input_size[0]}×{args.input_size[1]}, {args.steps} AdamW steps at lr {args.lr:g}, bf16 autocast, "
             "grad-norm clip 1, all refinement iterations in the loss, as the trainer does. A network that "
             "cannot fit four images cannot learn metric depth from thousands.\n\n")
    text += "| depth state | SILog weight | other terms | final AbsRel | predicted / true median per image |\n"
    text += "| --- | ---: | --- | ---: | --- |\n"
    for r in rows:
        ratios = ", ".join(f"{v:.2f}" for v in r["ratios"])
        text += (f"| {r['depth_state']} | {r['silog']:g} | {'none' if r['silog_only'] else 'paper weights'} | "
                 f"{r['abs_rel']:.3f} | {ratios} |\n")
    text += "\n" + args.note + "\n" if args.note else ""
    atomic_write_text(args.out, text)
    print(text)


def report(args: argparse.Namespace) -> None:
    from slam_prior.evaluation.report import markdown_header

    text = markdown_header("Training the tiny depth-normal network on synthetic shards", args.command)
    text += args.note + "\n\n" if args.note else ""
    for run in args.runs:
        run = Path(run)
        summary = json.loads((run / "summary.json").read_text())
        history = json.loads((run / "history.json").read_text())
        text += (f"## encoder: {run.name} ({summary['encoder_parameters'] / 1e6:.2f} M encoder parameters, "
                 f"{summary['step']} steps in {summary['seconds']:.0f} s)\n\n")
        text += "| step | seconds | loss | silog | vnl | normal (vMF) | consistency | val AbsRel | val δ1 |\n"
        text += "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n"
        for h in history:
            if "abs_rel" in h:
                text += (f"| {h['step']} | {h['seconds']:.0f} | {h['loss']:.3f} | {h['silog']:.3f} | {h['vnl']:.3f} | "
                         f"{h['normal']:.3f} | {h['consistency']:.3f} | {h['abs_rel']:.3f} | {h['delta1']:.3f} |\n")
        text += "\n"
    atomic_write_text(args.out, text)
    print(text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="action", required=True)
    t = sub.add_parser("train", help="train one encoder variant")
    t.add_argument("--encoder", choices=["vit", "conv"], required=True)
    t.add_argument("--shards", required=True)
    t.add_argument("--out", required=True, help="parent folder; the run goes to OUT/<encoder>")
    t.add_argument("--seconds", type=float, default=200.0, help="wall-clock budget of the run")
    t.add_argument("--steps", type=int, default=400, help="nominal steps (the LR decay horizon)")
    t.add_argument("--batch-size", type=int, default=2)
    t.add_argument("--crop", type=int, nargs=2, default=[112, 168])
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--warmup", type=int, default=20)
    t.add_argument("--val-clips", type=int, default=2)
    t.add_argument("--val-every", type=int, default=50)
    t.add_argument("--log-every", type=int, default=10)
    t.add_argument("--seed", type=int, default=0)
    o = sub.add_parser("overfit", help="fit one fixed batch (a learnability check)")
    o.add_argument("--encoder", choices=["vit", "conv"], default="vit")
    o.add_argument("--shards", required=True)
    o.add_argument("--frames", type=int, default=4, help="first frames of this many clips")
    o.add_argument("--clip-stride", type=int, default=10, help="take every Nth clip (driving and indoor alternate)")
    o.add_argument("--steps", type=int, default=60)
    o.add_argument("--crop", type=int, nargs=2, default=[168, 280])
    o.add_argument("--input-size", type=int, nargs=2, default=[196, 644])
    o.add_argument("--lr", type=float, default=6e-4)
    o.add_argument("--seed", type=int, default=0)
    o.add_argument("--command", default="", help="the command, for the header")
    o.add_argument("--note", default="")
    o.add_argument("--out", required=True, help="markdown table")
    r = sub.add_parser("report", help="write the markdown table of finished runs")
    r.add_argument("--runs", nargs="+", required=True)
    r.add_argument("--command", required=True, help="the command that made the runs, for the header")
    r.add_argument("--note", default="")
    r.add_argument("--out", required=True)
    args = parser.parse_args()
    {"train": train_one, "overfit": overfit, "report": report}[args.action](args)


if __name__ == "__main__":
    main()
