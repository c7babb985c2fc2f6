"""Global backend: one BA over all keyframes at the end, with extra proximity edges and fresh matches."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import torch

from slam_prior.slam.ba import BAOptions
from slam_prior.slam.graph import FactorGraph, proximity_pairs
from slam_prior.slam.window_ba import run_window_ba

logger = logging.getLogger(__name__)


@dataclass
class BackendOptions:
    proximity_window: int = 24  # keyframes back from each keyframe considered for proximity edges
    skip: int = 2  # closer keyframes are already joined by temporal edges
    max_flow: float = 32.0  # px at half the BA resolution (`graph.frame_distance`)
    max_pairs: int = 2  # per keyframe
    suppression: int = 1
    iterations: tuple[int, int] = (3, 3)  # before and after refreshing every correspondence


def global_ba(graph: FactorGraph, options: BackendOptions, ba: BAOptions) -> None:
    """Optimise all keyframe poses and depths; segment starts stay fixed."""
    b = graph.buffer
    n = b.count
    if n < 3:
        return
    graph.reactivate()
    ii, jj = graph.active.ii, graph.active.jj
    chosen: list[tuple[int, int]] = []
    for k in range(n):
        lo = max(0, k - options.proximity_window)
        candidates = list(range(lo, max(0, k - options.skip)))
        if not candidates:
            continue
        # only edges with both ends in [lo, k] (± suppression) can suppress a pair of k: a set of those,
        # not of every edge, keeps this loop linear in the number of keyframes
        near = (torch.minimum(ii, jj) >= lo - options.suppression) & (torch.maximum(ii, jj) <= k + options.suppression)
        existing = set(zip(ii[near].tolist(), jj[near].tolist(), strict=True))
        existing.update(p for p in chosen[-8 * options.max_pairs * options.proximity_window:]
                        if min(p) >= lo - options.suppression)
        chosen += proximity_pairs(b, graph.intrinsics, [k], candidates, options.max_flow, options.max_pairs,
                                  options.suppression, existing)
    graph.add(chosen)
    logger.info("global BA: %d keyframes, %d edges", n, len(graph.active))
    run_window_ba(graph, 0, n - 1, ba, options.iterations[0], margin=0)
    graph.refresh(graph.active.ii >= 0)
    run_window_ba(graph, 0, n - 1, ba, options.iterations[1], margin=0)
