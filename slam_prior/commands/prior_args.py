"""The command-line option shared by the commands that run a depth network: `--prior-size HxW`."""

from __future__ import annotations

import argparse

from slam_prior.errors import SlamPriorError
from slam_prior.prior.config import check_input_size

PRIOR_SIZE_HELP = ("input of the depth network, HEIGHTxWIDTH pixels in multiples of 28 (e.g. 308x532 for ViT-S, "
                   "a quarter of its 616x1064 pixels: faster, less detailed); default: the model's own size")


def parse_prior_size(text: str) -> tuple[int, int]:
    """'308x532' -> (308, 532), (H, W), checked as the network checks it; argparse turns the errors into a one-line
    usage error."""
    parts = text.lower().replace("×", "x").split("x")
    try:
        return check_input_size(tuple(int(p) for p in parts), f"{text!r}:")
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give HEIGHTxWIDTH, e.g. 308x532") from None
    except SlamPriorError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_prior_size_argument(parser) -> None:
    parser.add_argument("--prior-size", type=parse_prior_size, metavar="HxW", help=PRIOR_SIZE_HELP)
