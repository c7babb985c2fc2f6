"""Dense BA over a window of the factor graph, writing the result back to the keyframe buffer.

Shared by the sliding-window front end and the global back end (which runs it over every keyframe).
"""

from __future__ import annotations

import logging

import torch

from slam_prior.slam.ba import BAOptions, dense_ba
from slam_prior.slam.graph import FactorGraph

logger = logging.getLogger(__name__)


def run_window_ba(graph: FactorGraph, lo: int, last: int, ba: BAOptions, iterations: int, margin: int) -> float:
    """BA over the keyframes the edges touch; poses before `lo` and segment starts stay fixed.

    Retired edges with both ends ≥ lo − margin still contribute their stored residuals.
    """
    b = graph.buffer
    edges = graph.edges_within(keep_retired_from=lo - margin)
    keep = (edges.ii <= last) & (edges.jj <= last)
    if not bool(keep.all()):
        edges = edges.select(keep)
    if len(edges) == 0:
        return 0.0
    first = int(torch.minimum(edges.ii.min(), edges.jj.min()))
    idx = torch.arange(first, last + 1)
    starts = torch.tensor([b.segment_start(int(k)) for k in idx])
    fixed = (idx < lo) | (starts == idx)
    if not b.constrains_scale(first, last):
        # monocular: nothing but the poses fixes the scale, so once a segment has more than two
        # keyframes its second one stays where the first BA put it (the baseline sets the scale)
        fixed |= (idx == starts + 1) & (last > starts + 1)
    options = BAOptions(**{**ba.__dict__, "iterations": iterations})
    prior, alpha = b.priors(idx)
    baselines = b.baseline_constraints(ba.baseline_weight, first, last)
    poses, disps, cost = dense_ba(
        b.poses[idx], b.disps[idx], graph.intrinsics, edges.ii - first, edges.jj - first, edges.target,
        edges.weight, fixed, prior=prior, alpha=alpha, options=options, baselines=baselines,
        verticals=b.vertical_constraints(first, last),
    )
    if not (torch.isfinite(poses).all() and torch.isfinite(disps).all()):
        logger.warning("local BA over keyframes %d-%d diverged; keeping the previous estimate", first, last)
        return float("nan")
    b.poses[idx] = poses
    b.disps[idx] = disps
    return cost
