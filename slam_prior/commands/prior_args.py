"""The command-line option shared by the commands that run a depth network: `--prior-size HxW`."""

from __future__ import annotations

import argparse

PRIOR_SIZE_HELP = ("input of the depth network, HEIGHTxWIDTH pixels in multiples of 28 (e.g. 308x532 for ViT-S, "
                   "a quarter of its 616x1064 pixels: faster, less detailed); default: the model's own size")


def parse_prior_size(text: str) -> tuple[int, int]:
    """'308x532' -> (308, 532), (H, W); argparse turns the ValueError into a one-line usage error."""
    parts = text.lower().replace("×", "x").split("x")
    try:
        height, width = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give HEIGHTxWIDTH, e.g. 308x532") from None
    if height <= 0 or width <= 0 or height % 28 or width % 28:
        raise argparse.ArgumentTypeError(f"{text!r}: height and width must be positive multiples of 28 "
                                         "(e.g. 308x532)")
    return height, width


def add_prior_size_argument(parser) -> None:
    parser.add_argument("--prior-size", type=parse_prior_size, metavar="HxW", help=PRIOR_SIZE_HELP)
