"""Max errors of this implementation against the official Metric3D v2 golden outputs (../shared/metric3d).

For every float array: max |impl − ref| and that error relative to the reference range (acceptance
1e-4); for depth maps also the max error over pixels away from the clamps (0.1 and 200 canonical m).

    .venv/bin/python eval/golden_prior.py --variants vit_small --out eval/results/prior_golden.md
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

import numpy as np
import torch

from slam_prior.camera import Pinhole
from slam_prior.evaluation.report import machine_description
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.images import read_rgb
from slam_prior.io.shared_data import shared_dir
from slam_prior.prior import DepthPrior, recipe
from slam_prior.prior.checkpoint import model_from_official

METRIC3D = shared_dir() / "metric3d"
KITTI_RGB = METRIC3D.parent / "data" / "real" / "kitti_demo" / "rgb" / "0000000005.png"
KITTI_K = (707.0493, 707.0493, 604.0814, 180.5066)


def golden_state(variant: str) -> dict:
    spec = importlib.util.spec_from_file_location("golden_weights", METRIC3D / "golden_weights.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.golden_state_dict(str(METRIC3D / f"manifest_{variant}.json"))


def row(name: str, impl, ref: np.ndarray, low: float | None = None, high: float | None = None) -> str:
    impl = impl.detach().float().numpy() if torch.is_tensor(impl) else np.asarray(impl)
    error = np.abs(impl - ref)
    span = float(ref.max() - ref.min())
    away = ""
    if low is not None:
        mask = (ref > low * (1 + 1e-3)) & (ref < high * (1 - 1e-5))
        away = f"{error[mask].max():.3g} ({100 * mask.mean():.0f} % of pixels)"
    verdict = "pass" if error.max() <= 1e-4 * span else "FAIL"
    return f"| {name} | {error.max():.3g} | {error.max() / span:.2g} | {away} | {verdict} |"


def report(variant: str) -> list[str]:
    golden = np.load(METRIC3D / f"golden_{variant}.npz")
    model, metadata = model_from_official(golden_state(variant), variant, expected=variant)
    model.eval()
    rows = [f"## {variant}", "", "| array | max abs error | / range | away from clamps | |",
            "| --- | --- | --- | --- | --- |"]
    trace: dict = {}
    with torch.inference_mode():
        out = model(torch.from_numpy(golden["c_input"]), trace=trace)
    rows.append(row("c_encoder_features", torch.stack(trace["features"]), golden["c_encoder_features"]))
    for mine, theirs in (("x3", "c_t2f_x_read3"), ("x2", "c_t2f_x2_read2"), ("x1", "c_t2f_x1_read1"),
                         ("x0", "c_t2f_x0_read0"), ("fused", "c_ref_feat"), ("depth_logits", "c_depth_logits"),
                         ("state_init", "c_depth_init")):
        rows.append(row(theirs, trace[mine], golden[theirs]))
    for (hidden, context), scale in zip(trace["context_raw"], ("04", "08", "16"), strict=True):
        rows.append(row(f"c_cnet{scale}_hidden_raw", hidden, golden[f"c_cnet{scale}_hidden_raw"]))
        rows.append(row(f"c_cnet{scale}_context_raw", context, golden[f"c_cnet{scale}_context_raw"]))
    rows.append(row("c_delta_per_iter", torch.stack(trace["deltas"]), golden["c_delta_per_iter"]))
    rows.append(row("c_up_mask_iter0", trace["masks"][0], golden["c_up_mask_iter0"]))
    rows.append(row("c_predictions_list", torch.stack(out["depth_list"]), golden["c_predictions_list"], 0.1, 200))
    rows.append(row("c_confidence_list", torch.stack(out["confidence_list"]), golden["c_confidence_list"]))
    rows.append(row("c_normal_out_list", torch.stack(out["normal_list"]), golden["c_normal_out_list"]))
    trace = {}
    with torch.inference_mode():
        out = model(torch.from_numpy(golden["a_input"]), trace=trace)
    if "a_encoder_tokens" in golden.files:
        rows.append(row("a_encoder_tokens", trace["features"][3], golden["a_encoder_tokens"]))
    rows.append(row("a_depth_init", out["state_init"], golden["a_depth_init"]))
    rows.append(row("a_prediction", out["depth"], golden["a_prediction"], 0.1, 200))
    rows.append(row("a_confidence", out["confidence"], golden["a_confidence"]))
    rows.append(row("a_prediction_normal", out["normal_list"][-1], golden["a_prediction_normal"]))
    if "b_depth_metric" in golden.files:
        prior = DepthPrior(model, metadata, precision="fp32")
        rgb = read_rgb(KITTI_RGB)
        camera = Pinhole.coerce(KITTI_K, rgb.shape[1], rgb.shape[0])
        outputs, (layout,) = prior.predict_canonical([rgb], [camera])
        (pred,) = prior.restore(outputs, [layout], [camera])
        s = camera.fx * layout.scale / 1000.0
        rows.append(row("b_pred_depth_canonical", outputs["depth"], golden["b_pred_depth_canonical"], 0.1, 200))
        rows.append(row("b_normal", recipe.unpad(outputs["normal"], layout)[0], golden["b_normal"]))
        rows.append(row("b_normal_kappa", recipe.unpad(outputs["kappa"], layout)[0, 0], golden["b_normal_kappa"]))
        rows.append(row("b_depth_metric", pred.depth, golden["b_depth_metric"], 0.1 * s, 200 * s))
    return rows + [""]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variants", nargs="+", default=["vit_small"],
                        choices=["vit_small", "vit_large", "vit_giant2"])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    lines = ["# Golden-output agreement with the official Metric3D v2 implementation", "",
             f"Command: `.venv/bin/python eval/golden_prior.py {' '.join(sys.argv[1:])}` "
             f"({args.threads} threads, fp32, torch {torch.__version__}).", f"Machine: {machine_description()}.",
             "Acceptance: max |impl − ref| ≤ 1e-4 × (max(ref) − min(ref)).", ""]
    for variant in args.variants:
        lines += report(variant)
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        atomic_write_text(args.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
