"""`slam-prior export-onnx`: the depth network as an ONNX file, checked against torch with onnxruntime."""

from __future__ import annotations

import argparse

from slam_prior.errors import SlamPriorError

HELP = "export the depth network to ONNX (float32, dynamic batch) and check it with onnxruntime"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--prior", required=True, help="tiny-synth, metric3d-vit-small|large|giant2 or a .pth file")
    parser.add_argument("--out", required=True, help="the .onnx file to write")
    parser.add_argument("--height", type=int, help="input height in pixels, a multiple of 28 (default: the model's)")
    parser.add_argument("--width", type=int, help="input width in pixels, a multiple of 28 (default: the model's)")


def run(args: argparse.Namespace) -> int:
    from slam_prior.prior import DepthPrior
    from slam_prior.prior.onnx_export import TOLERANCE, check_tolerance, compare_onnx, export_onnx

    if not args.out.endswith(".onnx"):
        raise SlamPriorError(f"--out {args.out}: give a file name ending in .onnx")
    prior = DepthPrior.load(args.prior, precision="fp32")
    size = prior.config.input_size
    size = (args.height or size[0], args.width or size[1])
    path = export_onnx(prior.model, prior.metadata, args.out, size)
    errors = compare_onnx(prior.model, path)
    print(f"wrote {path} (input 1…256 × 3 × {size[0]} × {size[1]})")
    print("onnxruntime vs torch, max |difference| / max |torch output|: "
          + ", ".join(f"{k} {v:.1e} (tolerance {TOLERANCE[k]:.0e})" for k, v in errors.items()))
    check_tolerance(errors, str(path))
    return 0
