"""The training objective: the losses of losses.py over every refinement iteration, γ-weighted.

For N iterations, iteration i (0-based) is weighted γ^(N−1−i) (the RAFT sequence loss), so the final
prediction counts most. Depth terms: SILog, RPNL, VNL, and PWN between the normals fitted to the
predicted and to the true depth. Normal terms: the angular vMF NLL against labelled normals (pixels of
`normal_mask`), and the depth–normal consistency weighted by the detached depth confidence clamped
to [0, 1], which needs no labels. The confidence is supervised by `confidence_loss`. Random samples
(boxes, triplets, pairs) are drawn once per batch and shared by all iterations.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch

from slam_prior.geometry.depth_to_normal import depth_to_normal
from slam_prior.train import losses


@dataclass(frozen=True)
class LossSettings:
    """Weights of the terms, the sequence decay γ and the sample counts (per image)."""

    silog: float = 1.0
    rpnl: float = 1.0
    vnl: float = 1.0
    pwn: float = 1.0
    normal: float = 0.2  # vMF NLL; its values span roughly [−2 ln κ, π κ]
    consistency: float = 1.0
    confidence: float = 0.5
    gamma: float = 0.9
    variance_focus: float = 0.15
    num_boxes: int = 16
    rpnl_samples: int | None = 512  # pixels drawn per RPNL box; None: every pixel of the box
    num_triplets: int = 1000
    num_edge_pairs: int = 500
    num_plane_pairs: int = 500

    def as_dict(self) -> dict:
        return asdict(self)


TERMS = ("silog", "rpnl", "vnl", "pwn", "normal", "consistency", "confidence")


def sequence_loss(outputs: dict, batch: dict, settings: LossSettings = LossSettings(),
                  generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict[str, float]]:
    """(total loss, each weighted term summed over iterations as floats) for one batch.

    outputs: the network's training outputs ('depth_list', 'confidence_list', 'normal_list' B×4).
    batch: 'depth' (canonical), 'depth_mask', 'normal', 'normal_mask', 'intrinsics' B×4, as ShardDataset gives.
    """
    gt, mask, k = batch["depth"], batch["depth_mask"], batch["intrinsics"]
    b, _, h, w = gt.shape
    gt_fitted, gt_fitted_ok = depth_to_normal(torch.where(mask, gt, 0.0), k)
    boxes = losses.random_boxes(b, h, w, settings.num_boxes, generator=generator)
    rpnl_reference = losses.rpnl_reference(gt, mask, boxes, settings.rpnl_samples, generator)
    triplets = losses.sample_triplets(mask, settings.num_triplets, generator)
    pairs = losses.sample_normal_pairs(gt_fitted, gt_fitted_ok, settings.num_edge_pairs, settings.num_plane_pairs,
                                       generator=generator)
    n = len(outputs["depth_list"])
    sums = dict.fromkeys(TERMS, 0.0)
    total = gt.new_zeros(())
    for i, (depth, confidence, normal_kappa) in enumerate(
            zip(outputs["depth_list"], outputs["confidence_list"], outputs["normal_list"], strict=True)):
        normal, kappa = normal_kappa[:, :3], normal_kappa[:, 3:]
        fitted = depth_to_normal(depth, k)
        terms = {
            "silog": losses.silog_loss(depth, gt, mask, settings.variance_focus),
            "rpnl": losses.rpnl_loss(depth, gt, mask, reference=rpnl_reference),
            "vnl": losses.vnl_loss(depth, gt, k, mask, triplets=triplets),
            "pwn": losses.pwn_loss(fitted[0], gt_fitted, *pairs),
            "normal": losses.vmf_angular_nll(normal, kappa, batch["normal"], batch["normal_mask"]),
            "consistency": losses.depth_normal_consistency_loss(
                depth, normal, k, confidence.detach().clamp(0.0, 1.0), fitted=fitted),
            "confidence": losses.confidence_loss(confidence, depth, gt, mask),
        }
        decay = settings.gamma ** (n - 1 - i)
        for name, value in terms.items():
            weighted = decay * getattr(settings, name) * value
            total = total + weighted
            sums[name] += float(weighted.detach())
    return total, sums
