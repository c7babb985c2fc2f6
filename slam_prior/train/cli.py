"""Command line of the trainer: `python -m slam_prior.train --config tiny --shards DIR --out DIR --steps N`.

Same shape as a `slam_prior/commands` module (HELP, add_arguments, run), so it can be registered there.
Under torchrun every process runs the same command: `torchrun --nproc_per_node 2 -m slam_prior.train ...`.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys

from slam_prior.errors import SlamPriorError
from slam_prior.prior.canonical import CSTM_MODES
from slam_prior.prior.config import CONFIGS
from slam_prior.prior.device import PRECISIONS
from slam_prior.train.objective import TERMS

HELP = "train the depth-normal network on synthetic shards (resumes when --out holds a run)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    # defaults are TrainSettings' own (None here means "not given"), so they live in one place
    parser.add_argument("--config", choices=sorted(CONFIGS), help="network size (default tiny)")
    parser.add_argument("--shards", required=True, help="folder of training shards (slam-prior synth --clips N)")
    parser.add_argument("--out", required=True, help="run folder: model.pth, train_state.pth, history.json")
    parser.add_argument("--steps", type=int, help="total optimisation steps (default 1000)")
    parser.add_argument("--batch-size", type=int, help="images per step and process (default 4)")
    parser.add_argument("--crop", type=int, nargs=2, metavar=("H", "W"),
                        help="network input in pixels, multiples of 28 (default: the config's input size)")
    parser.add_argument("--cstm", dest="cstm_mode", choices=CSTM_MODES,
                        help="canonical camera transform mode (default label; none only for the ablation)")
    parser.add_argument("--canonical-focal", type=float, help="pixels (default: the config's, 1000)")
    parser.add_argument("--lr", type=float, help="peak AdamW learning rate (default 2e-4)")
    parser.add_argument("--warmup", type=int, help="linear warm-up steps (default 50)")
    parser.add_argument("--val-clips", type=int, help="clips held out for validation (default 2)")
    parser.add_argument("--val-every", type=int, help="validate every N steps (default 100)")
    parser.add_argument("--log-every", type=int, help="log the mean losses every N steps (default 10)")
    parser.add_argument("--save-every", type=int, help="checkpoint every N steps (default 100)")
    parser.add_argument("--workers", type=int, help="data loader worker processes (default 0)")
    parser.add_argument("--precision", choices=PRECISIONS,
                        help="auto (bf16 autocast on CUDA and CPUs with native bf16; default), bf16 or fp32")
    parser.add_argument("--unlabelled-driving", type=float,
                        help="fraction of driving clips trained without their normal labels (default 0.5)")
    parser.add_argument("--loss-weight", action="append", default=[], metavar="TERM=W",
                        help=f"weight of one loss term, repeatable; terms: {', '.join(TERMS)} (defaults: LossSettings)")
    parser.add_argument("--compile-losses", action="store_true", default=None,
                        help="run the losses through torch.compile (needs a C++ compiler; slower first step)")
    parser.add_argument("--time-limit", type=float, help="stop (and save) after this many seconds")
    parser.add_argument("--init", metavar="CKPT", help="start from the weights of this checkpoint (fine-tuning)")
    parser.add_argument("--init-encoder", metavar="CKPT",
                        help="start from the ViT encoder of this checkpoint under a fresh decoder")
    parser.add_argument("--iters", type=int,
                        help="refinement iterations (default: the config's, or the --init checkpoint's)")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--device", help="auto (cuda:<local rank> if present, else cpu; default), cpu, cuda")


SETTINGS = ("config", "steps", "batch_size", "cstm_mode", "canonical_focal", "lr", "warmup", "val_clips",
            "val_every", "log_every", "save_every", "workers", "precision", "unlabelled_driving", "time_limit",
            "seed", "device", "init", "init_encoder", "compile_losses", "iters")


def loss_settings(weights: list[str]):
    """LossSettings with the given 'TERM=W' weights changed."""
    from dataclasses import replace

    from slam_prior.train.objective import LossSettings

    changes = {}
    for item in weights:
        term, _, value = item.partition("=")
        try:
            changes[term] = float(value)
        except ValueError:
            changes[term] = None
        if term not in TERMS or changes[term] is None or changes[term] < 0:
            raise SlamPriorError(f"--loss-weight {item!r}: give TERM=W with W ≥ 0 and TERM one of {', '.join(TERMS)}")
    return replace(LossSettings(), **changes)


def settings_from_args(args: argparse.Namespace):
    from slam_prior.train.trainer import TrainSettings

    for name in ("steps", "batch_size", "log_every", "val_every", "save_every", "iters"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            raise SlamPriorError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
    if args.crop is not None and (args.crop[0] % 28 or args.crop[1] % 28 or min(args.crop) < 28):
        raise SlamPriorError(f"--crop {args.crop[0]} {args.crop[1]}: both sides must be positive multiples of 28")
    given = {name: getattr(args, name) for name in SETTINGS if getattr(args, name) is not None}
    if args.loss_weight:
        given["losses"] = loss_settings(args.loss_weight)
    return TrainSettings(shards=args.shards, out=args.out, crop=tuple(args.crop) if args.crop else None, **given)


def run(args: argparse.Namespace) -> int:
    from slam_prior.train.trainer import train

    record = train(settings_from_args(args))
    print(json.dumps(record))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m slam_prior.train", description=HELP)
    add_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        return run(args)
    except SlamPriorError as exc:
        print(f"slam_prior.train: error: {exc}", file=sys.stderr)
        return 2
