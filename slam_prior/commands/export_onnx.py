"""`slam-prior export-onnx`: the depth network as an ONNX file, checked against torch with onnxruntime."""

from __future__ import annotations

import argparse

from slam_prior.errors import SlamPriorError

HELP = "export the depth network to ONNX (float32, dynamic batch, optional dynamic size), checked with onnxruntime"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--prior", required=True, help="tiny-synth, metric3d-vit-small|large|giant2 or a .pth file")
    parser.add_argument("--out", required=True, help="the .onnx file to write")
    parser.add_argument("--height", type=int, help="input height in pixels, a multiple of 28 (default: the model's)")
    parser.add_argument("--width", type=int, help="input width in pixels, a multiple of 28 (default: the model's)")
    parser.add_argument("--dynamic-size", action="store_true",
                        help="accept any input size of multiples of 28 (--height/--width: the recipe's default)")


def run(args: argparse.Namespace) -> int:
    from slam_prior.prior import DepthPrior
    from slam_prior.prior.onnx_export import TOLERANCE, check_tolerance, compare_onnx, export_onnx

    if not args.out.endswith(".onnx"):
        raise SlamPriorError(f"--out {args.out}: give a file name ending in .onnx")
    prior = DepthPrior.load(args.prior, precision="fp32")
    size = prior.config.input_size
    size = (args.height or size[0], args.width or size[1])
    path = export_onnx(prior.model, prior.metadata, args.out, size, dynamic_size=args.dynamic_size)
    if args.dynamic_size:
        print(f"wrote {path} (input 1…256 × 3 × H × W, multiples of 28; the recipe's default {size[0]} × {size[1]})")
    else:
        print(f"wrote {path} (input 1…256 × 3 × {size[0]} × {size[1]})")
    checked = [size] + ([second_size(size)] if args.dynamic_size else [])
    for at in checked:
        errors = compare_onnx(prior.model, path, input_size=at)
        print(f"onnxruntime vs torch at {at[0]}×{at[1]}, max |difference| / max |torch output|: "
              + ", ".join(f"{k} {v:.1e} (tolerance {TOLERANCE[k]:.0e})" for k, v in errors.items()))
        check_tolerance(errors, f"{path} at {at[0]}×{at[1]}")
    return 0


def second_size(size: tuple[int, int]) -> tuple[int, int]:
    """Another input size to check a dynamic-size export at: 28 pixels taller, half as wide again (the
    width rounded to a multiple of 28)."""
    return size[0] + 28, 28 * max(1, round(1.5 * size[1] / 28))
