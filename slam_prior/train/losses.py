"""Training losses of the Metric3D v2 depth-normal network, each for one batch of maps.

Shapes: depth B×1×H×W (canonical metres; 0 or non-finite = invalid), normals B×3×H×W (unit, camera
frame), kappa and confidence B×1×H×W, masks B×1×H×W bool, intrinsics B×4 or 4 (fx, fy, cx, cy, pixels
of these maps). Every loss is a dimensionless scalar tensor averaged over the valid elements of the
images that have any (0, still attached to the graph, when none has). Random samples come from an
optional `torch.Generator` so that a seeded run is reproducible.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from slam_prior.geometry.depth_to_normal import depth_to_normal, depth_to_points, valid_depth

EPS = 1e-6


def _zero(like: torch.Tensor) -> torch.Tensor:
    return like.sum() * 0.0


def _unit(vectors: torch.Tensor, dim: int) -> torch.Tensor:
    """Unit vectors along `dim` (zero stays zero); F.normalize's vector_norm is several times slower on CPU."""
    return vectors / vectors.square().sum(dim=dim, keepdim=True).clamp_min(EPS * EPS).sqrt()


def _masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of `values` over `mask` (same shape), 0 attached to the graph when the mask is empty."""
    mask = mask.to(values.dtype)
    return (values * mask).sum() / mask.sum().clamp_min(1.0)


def depth_mask(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Pixels where both depths are usable: positive and finite, and inside `mask` when given."""
    ok = valid_depth(gt) & valid_depth(pred)
    return ok if mask is None else ok & mask


# ---------------------------------------------------------------------------------------------- depth
def silog_loss(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor | None = None,
               variance_focus: float = 0.15) -> torch.Tensor:
    """Scale-invariant log loss per image, sqrt(mean(d²) − λ·mean(d)²) with d = ln pred − ln gt.

    λ = variance_focus: 1 gives the fully scale-invariant std of the log error, 0 the RMS log error.
    """
    mask = depth_mask(pred, gt, mask)
    d = torch.where(mask, torch.log(pred.clamp_min(EPS)) - torch.log(gt.clamp_min(EPS)), 0.0)
    n = mask.sum(dim=(1, 2, 3)).to(d.dtype)
    used = n > 0
    if not used.any():
        return _zero(pred)
    n = n[used]
    mean = d[used].sum(dim=(1, 2, 3)) / n
    mean_sq = (d[used] ** 2).sum(dim=(1, 2, 3)) / n
    return torch.sqrt((mean_sq - variance_focus * mean**2).clamp_min(0.0) + 1e-12).mean()


def random_boxes(batch: int, height: int, width: int, num: int, min_frac: float = 0.125, max_frac: float = 0.5,
                 generator: torch.Generator | None = None) -> torch.Tensor:
    """B×num×4 int64 boxes (top, left, box height, box width), sides a uniform fraction of the image's."""
    frac = torch.rand(batch, num, 2, generator=generator) * (max_frac - min_frac) + min_frac
    bh = (frac[..., 0] * height).long().clamp(1, height)
    bw = (frac[..., 1] * width).long().clamp(1, width)
    top = (torch.rand(batch, num, generator=generator) * (height - bh + 1)).long()
    left = (torch.rand(batch, num, generator=generator) * (width - bw + 1)).long()
    return torch.stack([top, left, bh, bw], dim=-1)


def _box_masks(boxes: torch.Tensor, height: int, width: int, device) -> torch.Tensor:
    """B×M×H×W bool masks of boxes B×M×4 (top, left, h, w)."""
    boxes = boxes.to(device)
    rows = torch.arange(height, device=device)[None, None, :, None]
    cols = torch.arange(width, device=device)[None, None, None, :]
    top, left, bh, bw = (boxes[..., i, None, None] for i in range(4))
    return (rows >= top) & (rows < top + bh) & (cols >= left) & (cols < left + bw)


def _median_mad_normalise(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(x − median) / mean|x − median| along the last axis over `mask` (torch's median: lower middle)."""
    median = torch.where(mask, values, torch.nan).nanmedian(dim=-1, keepdim=True).values
    median = torch.nan_to_num(median)
    centred = values - median
    n = mask.sum(dim=-1, keepdim=True).clamp_min(1)
    mad = (centred.abs() * mask).sum(dim=-1, keepdim=True) / n
    return centred / (mad + EPS)


def box_samples(boxes: torch.Tensor, width: int, samples: int,
                generator: torch.Generator | None = None) -> torch.Tensor:
    """B×M×K flat pixel indices drawn uniformly (with replacement) inside each box of B×M×4 boxes."""
    top, left, bh, bw = boxes.unbind(-1)
    shape = (*boxes.shape[:2], samples)
    rows = top[..., None] + (torch.rand(shape, generator=generator) * bh[..., None]).long()
    cols = left[..., None] + (torch.rand(shape, generator=generator) * bw[..., None]).long()
    return rows * width + cols


def rpnl_reference(gt: torch.Tensor, mask: torch.Tensor | None, boxes: torch.Tensor,
                   samples: int | None = None, generator: torch.Generator | None = None):
    """What RPNL needs of the labels, computed once per batch and shared by the iterations of a sequence loss.

    samples: None uses every pixel of each box; K draws K pixels per box (uniform, with replacement), an
    unbiased estimate of the per-box mean that costs K instead of H·W values per box (the full version
    is most of a training step on a CPU). Returns (B×M×K flat indices or None, B×M×K|HW bool valid labels
    in the box, the labels median/MAD-normalised in each box).
    """
    b, _, h, w = gt.shape
    valid = (valid_depth(gt) if mask is None else valid_depth(gt) & mask).flatten(1)
    if samples is None:
        index = None
        inside = _box_masks(boxes, h, w, gt.device).flatten(2) & valid[:, None]
        values = gt.flatten(1)[:, None].expand(inside.shape)
    else:
        index = box_samples(boxes, w, samples, generator).to(gt.device).flatten(1)
        inside = torch.gather(valid, 1, index).view(b, -1, samples)
        values = torch.gather(gt.flatten(1), 1, index).view(inside.shape)
        index = index.view(inside.shape)
    return index, inside, _median_mad_normalise(values, inside)


def rpnl_loss(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor | None = None,
              boxes: torch.Tensor | None = None, num_boxes: int = 32, min_pixels: int = 16,
              generator: torch.Generator | None = None, reference=None) -> torch.Tensor:
    """Random proposal normalisation loss: in each box, L1 between the median/MAD-normalised depths.

    boxes: B×M×4 (top, left, height, width) pixels, or None to draw `num_boxes` with `random_boxes`.
    Boxes with fewer than `min_pixels` valid pixels (or samples) are skipped. Invariant to any positive
    affine change of the prediction within a box. reference: `rpnl_reference(gt, mask, boxes, ...)` when
    the caller has it (the prediction must then be valid wherever the label is, as the network's clamped
    depth is).
    """
    b, _, h, w = pred.shape
    if reference is None:
        if boxes is None:
            boxes = random_boxes(b, h, w, num_boxes, generator=generator)
        reference = rpnl_reference(gt, depth_mask(pred, gt, mask), boxes)
    index, inside, g = reference
    if index is None:
        values = pred.flatten(1)[:, None].expand(inside.shape)
    else:
        values = torch.gather(pred.flatten(1), 1, index.flatten(1)).view(inside.shape)
    p = _median_mad_normalise(values, inside)
    n = inside.sum(dim=-1)
    per_box = ((p - g).abs() * inside).sum(dim=-1) / n.clamp_min(1)
    used = n >= min_pixels
    return per_box[used].mean() if used.any() else _zero(pred)


def sample_triplets(mask: torch.Tensor, num: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """B×num×3 flat pixel indices drawn uniformly (with replacement) from each image's valid pixels."""
    weights = mask.flatten(1).float()
    weights = torch.where(weights.sum(dim=1, keepdim=True) > 0, weights, torch.ones_like(weights))
    return torch.multinomial(weights.cpu(), 3 * num, replacement=True, generator=generator).view(-1, num, 3).to(
        mask.device)


def _gather_points(points: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Points B×3×H×W at flat indices B×N×K → B×N×K×3."""
    b, n, k = index.shape
    flat = points.flatten(2).transpose(1, 2)  # B×HW×3
    return torch.gather(flat, 1, index.reshape(b, n * k, 1).expand(-1, -1, 3)).view(b, n, k, 3)


def vnl_loss(pred: torch.Tensor, gt: torch.Tensor, intrinsics, mask: torch.Tensor | None = None,
             triplets: torch.Tensor | None = None, num_triplets: int = 1000, max_cos: float = 0.867,
             min_edge: float = 0.01, generator: torch.Generator | None = None) -> torch.Tensor:
    """Virtual normal loss: mean L1 distance between the unit normals of triangles of three pixels,
    reprojected with the predicted and with the true depth.

    Triangles whose true edges are nearly parallel (|cos| ≥ `max_cos`, i.e. an angle under ~30°) or
    shorter than `min_edge` (units of the depth) are left out. triplets: B×N×3 flat pixel indices, or None
    to draw `num_triplets` valid ones. Invariant to a global scale of the prediction.
    """
    valid = depth_mask(pred, gt, mask)
    if triplets is None:
        triplets = sample_triplets(valid, num_triplets, generator)
    ok = torch.gather(valid.flatten(1), 1, triplets.flatten(1)).view(triplets.shape).all(dim=-1)
    pp = _gather_points(depth_to_points(torch.where(valid, pred, 1.0), intrinsics), triplets)
    pg = _gather_points(depth_to_points(torch.where(valid, gt, 1.0), intrinsics), triplets)
    edges_g = torch.stack([pg[:, :, 1] - pg[:, :, 0], pg[:, :, 2] - pg[:, :, 0], pg[:, :, 2] - pg[:, :, 1]], dim=2)
    length = torch.linalg.vector_norm(edges_g, dim=-1)
    unit = edges_g / length.clamp_min(EPS)[..., None]
    cos = torch.stack([(unit[:, :, i] * unit[:, :, j]).sum(-1) for i, j in ((0, 1), (0, 2), (1, 2))], dim=-1)
    ok = ok & (cos.abs() < max_cos).all(dim=-1) & (length > min_edge).all(dim=-1)
    n_pred = _unit(torch.cross(pp[:, :, 1] - pp[:, :, 0], pp[:, :, 2] - pp[:, :, 0], dim=-1), dim=-1)
    n_gt = _unit(torch.cross(pg[:, :, 1] - pg[:, :, 0], pg[:, :, 2] - pg[:, :, 0], dim=-1), dim=-1)
    return _masked_mean((n_pred - n_gt).abs().sum(dim=-1), ok)


# --------------------------------------------------------------------------------------------- normal
def normal_edges(normal: torch.Tensor, valid: torch.Tensor, max_angle_deg: float = 10.0) -> torch.Tensor:
    """B×1×H×W bool: the normals of the left/right or the upper/lower neighbours differ by more than
    `max_angle_deg` (a crease or an occlusion boundary); pairs with an invalid neighbour do not count."""
    n = F.pad(normal * valid, (1, 1, 1, 1))
    ok = F.pad(valid, (1, 1, 1, 1))
    threshold = math.cos(math.radians(max_angle_deg))
    across_x = (n[:, :, 1:-1, :-2] * n[:, :, 1:-1, 2:]).sum(dim=1, keepdim=True) < threshold
    across_y = (n[:, :, :-2, 1:-1] * n[:, :, 2:, 1:-1]).sum(dim=1, keepdim=True) < threshold
    across_x &= ok[:, :, 1:-1, :-2] & ok[:, :, 1:-1, 2:]
    across_y &= ok[:, :, :-2, 1:-1] & ok[:, :, 2:, 1:-1]
    return valid & (across_x | across_y)


def sample_normal_pairs(normal: torch.Tensor, valid: torch.Tensor, num_edge: int = 500, num_plane: int = 500,
                        edge_radius: int = 2, plane_radius: int = 10,
                        generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Pixel pairs for the pair-wise normal loss: (index_a, index_b, pair_valid), each B×P, flat indices.

    Edge pairs straddle pixels of `normal_edges` at ±r (r ≤ edge_radius) along both image axes; plane
    pairs join a non-edge pixel to a random pixel within ±plane_radius. A pair counts when both ends
    are valid.
    """
    b, _, h, w = valid.shape
    edges = normal_edges(normal, valid)
    centres = []
    for region, num in ((edges, num_edge), (valid & ~edges, num_plane)):
        weights = region.flatten(1).float().cpu()
        weights = torch.where(weights.sum(dim=1, keepdim=True) > 0, weights, torch.ones_like(weights))
        centres.append(torch.multinomial(weights, num, replacement=True, generator=generator))
    rows, cols = centres[0] // w, centres[0] % w
    r = torch.randint(1, edge_radius + 1, (b, num_edge), generator=generator)
    ends_a = [(rows, cols - r), (rows - r, cols)]
    ends_b = [(rows, cols + r), (rows + r, cols)]
    prow, pcol = centres[1] // w, centres[1] % w
    offset = torch.randint(-plane_radius, plane_radius + 1, (2, b, num_plane), generator=generator)
    ends_a.append((prow, pcol))
    ends_b.append((prow + offset[0], pcol + offset[1]))
    ra, ca = (torch.cat(x, dim=1) for x in zip(*ends_a, strict=True))
    rb, cb = (torch.cat(x, dim=1) for x in zip(*ends_b, strict=True))
    inside = (ra >= 0) & (ra < h) & (ca >= 0) & (ca < w) & (rb >= 0) & (rb < h) & (cb >= 0) & (cb < w)
    index_a = (ra.clamp(0, h - 1) * w + ca.clamp(0, w - 1)).to(valid.device)
    index_b = (rb.clamp(0, h - 1) * w + cb.clamp(0, w - 1)).to(valid.device)
    flat = valid.flatten(1)
    ok = inside.to(valid.device) & torch.gather(flat, 1, index_a) & torch.gather(flat, 1, index_b)
    return index_a, index_b, ok


def pwn_loss(pred_normal: torch.Tensor, gt_normal: torch.Tensor, index_a: torch.Tensor, index_b: torch.Tensor,
             pair_valid: torch.Tensor) -> torch.Tensor:
    """Pair-wise normal loss: mean |n̂_a · n̂_b − n_a · n_b| over the valid pairs (B×P flat indices).

    Invariant to a common rotation of all predicted normals.
    """
    def cos(normal):
        flat = normal.flatten(2)
        a = _unit(torch.gather(flat, 2, index_a[:, None].expand(-1, 3, -1)), dim=1)
        b = _unit(torch.gather(flat, 2, index_b[:, None].expand(-1, 3, -1)), dim=1)
        return (a * b).sum(dim=1)

    return _masked_mean((cos(pred_normal) - cos(gt_normal)).abs(), pair_valid)


def vmf_angular_nll(pred_normal: torch.Tensor, kappa: torch.Tensor, gt_normal: torch.Tensor,
                    mask: torch.Tensor) -> torch.Tensor:
    """Negative log-likelihood of the angular vMF model (Bae et al. 2021):
    −ln(κ² + 1) + κ·θ + ln(1 + e^(−κπ)), θ = angle (radians) between predicted and true normal.

    For a fixed θ it is smallest where 2κ/(κ² + 1) + π/(1 + e^(κπ)) = θ (κ ≈ 2/θ for small θ).
    """
    cos = (_unit(pred_normal, dim=1) * gt_normal).sum(dim=1, keepdim=True)
    theta = torch.acos(cos.clamp(-1 + 1e-6, 1 - 1e-6))
    nll = -torch.log(kappa**2 + 1) + kappa * theta + F.softplus(-kappa * math.pi)
    return _masked_mean(nll, mask & (kappa > 0))


def depth_normal_consistency_loss(depth: torch.Tensor, normal: torch.Tensor, intrinsics,
                                  weight: torch.Tensor, mask: torch.Tensor | None = None,
                                  fitted: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
    """Σ w·(1 − n_d · n̂) / Σ w: normals n_d fitted to the predicted depth against the predicted normals n̂.

    weight: B×1×H×W non-negative per-pixel weights (the trainer passes the detached depth confidence).
    fitted: `depth_to_normal(depth, intrinsics)` when the caller has it already.
    Zero when the depth and the normals describe the same surface; needs no normal labels.
    """
    from_depth, valid = fitted if fitted is not None else depth_to_normal(depth, intrinsics)
    if mask is not None:
        valid = valid & mask
    w = weight.clamp_min(0.0) * valid
    disagreement = 1.0 - (from_depth * _unit(normal, dim=1)).sum(dim=1, keepdim=True)
    return (w * disagreement).sum() / w.sum().clamp_min(EPS)


def confidence_target(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Depth confidence the network should report: 1 − min(|pred − gt| / gt, 1), in [0, 1], no gradient."""
    return 1.0 - ((pred.detach() - gt).abs() / gt.clamp_min(EPS)).clamp(max=1.0)


def confidence_loss(confidence: torch.Tensor, pred: torch.Tensor, gt: torch.Tensor,
                    mask: torch.Tensor | None = None) -> torch.Tensor:
    """L1 between the predicted confidence and `confidence_target` over the valid pixels."""
    valid = depth_mask(pred, gt, mask)
    return _masked_mean((confidence - confidence_target(pred, gt)).abs(), valid)
