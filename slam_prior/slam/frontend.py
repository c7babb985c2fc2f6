"""Sliding-window frontend: connects each new keyframe to the graph and runs a local dense BA."""

from __future__ import annotations

import time
from dataclasses import dataclass

from slam_prior.slam.ba import BAOptions
from slam_prior.slam.graph import FactorGraph, proximity_pairs, temporal_pairs
from slam_prior.slam.window_ba import run_window_ba


@dataclass
class FrontendOptions:
    window: int = 6  # keyframes whose poses the local BA optimises
    temporal_radius: int = 2  # edges to this many preceding keyframes, both directions
    proximity_window: int = 16  # older keyframes considered for proximity edges
    proximity_max_flow: float = 24.0  # keyframes closer than this get proximity edges (px at half the BA
    # resolution, as `graph.frame_distance` measures)
    proximity_max_pairs: int = 1  # per new keyframe
    suppression: int = 1  # keyframes: near-duplicate edges are suppressed within this radius
    iterations: tuple[int, int] = (1, 1)  # BA iterations before and after refreshing correspondences; a
    # third one moved the poses by a median 8e-5 and left the gt t_rel of the 1089 m drive at 0.74-0.75 %
    init_iterations: int = 12  # extra BA iterations for the first pair of a monocular segment
    refresh_px: float = 0.5  # refresh an edge's matches only where the estimate misses them by more


class Frontend:
    """Adds the edges of a new keyframe, optimises the window, retires edges that fell out of it."""

    def __init__(self, graph: FactorGraph, options: FrontendOptions, ba: BAOptions):
        self.graph = graph
        self.options = options
        self.ba = ba
        self.seconds = 0.0  # wall time spent adding keyframes (matching and local BA)
        self.cpu_seconds = 0.0  # the same in process CPU time

    def add_keyframe(self, k: int) -> None:
        began, began_cpu = time.perf_counter(), time.process_time()
        self._add_keyframe(k)
        self.seconds += time.perf_counter() - began
        self.cpu_seconds += time.process_time() - began_cpu

    def _add_keyframe(self, k: int) -> None:
        o, b, g = self.options, self.graph.buffer, self.graph
        start = b.segment_start(k)
        if k == start:
            return
        pairs = temporal_pairs(k, start, o.temporal_radius)
        candidates = list(range(max(start, k - o.proximity_window), max(start, k - o.temporal_radius)))
        if candidates:
            existing = set(zip(g.active.ii.tolist(), g.active.jj.tolist(), strict=True)) | set(pairs)
            pairs += proximity_pairs(b, g.intrinsics, [k], candidates, o.proximity_max_flow,
                                     o.proximity_max_pairs, o.suppression, existing)
        g.add(pairs)
        lo = max(start + 1, k - o.window + 1)
        # a monocular segment's first pair starts from the two-view depth (or flat): give its BA time to converge
        first = o.init_iterations if k == start + 1 and not b.constrains_scale(start, k) else 0
        run_window_ba(g, lo, k, self.ba, o.iterations[0] + first, o.temporal_radius)
        g.refresh((g.active.ii == k) | (g.active.jj == k), o.refresh_px)
        run_window_ba(g, lo, k, self.ba, o.iterations[1], o.temporal_radius)
        g.retire(before=lo)
