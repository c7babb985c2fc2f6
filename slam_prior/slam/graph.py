"""Factor graph over keyframes: temporal and proximity edges, their correspondence targets, retirement.

Edges are directed (i -> j: pixels of i matched in j). Proximity is the frame distance of DROID-SLAM:
the mean flow induced between two keyframes by the current estimate. Chosen pairs suppress their
near duplicates (both ends within `suppression` keyframes).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from slam_prior.geometry.projective import induced_flow, reproject
from slam_prior.slam.correspondence import CorrespondenceSource
from slam_prior.slam.keyframes import KeyframeBuffer


@dataclass
class Edges:
    """A set of directed edges with their correspondence targets (E, h, w, 2) and weights (float32)."""

    ii: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.long))
    jj: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.long))
    target: torch.Tensor | None = None
    weight: torch.Tensor | None = None

    def __len__(self) -> int:
        return len(self.ii)

    def select(self, mask: torch.Tensor) -> Edges:
        if self.target is None:
            return Edges()
        return Edges(self.ii[mask], self.jj[mask], self.target[mask], self.weight[mask])

    @staticmethod
    def concat(parts: list[Edges]) -> Edges:
        """All edges of `parts` in order, copied once (appending one by one would copy the targets again
        for every part)."""
        parts = [p for p in parts if len(p)]
        if len(parts) <= 1:
            return parts[0] if parts else Edges()
        return Edges(*(torch.cat([getattr(p, name) for p in parts]) for name in ("ii", "jj", "target", "weight")))


def frame_distance(buffer: KeyframeBuffer, intrinsics: torch.Tensor, ii, jj, step: int = 2) -> torch.Tensor:
    """Mean induced flow magnitude of i -> j and j -> i, in pixels of the BA grid subsampled by `step` (BA px
    / step); inf where mostly out of view."""
    ii, jj = torch.as_tensor(ii), torch.as_tensor(jj)
    n = buffer.count
    disps = buffer.disps[:n, ::step, ::step]
    intr = intrinsics / step  # [::step] keeps the pixels u = 0, step, 2·step…: u' = u / step (Pinhole.subsample)
    out = []
    for a, b in ((ii, jj), (jj, ii)):
        flow, valid = induced_flow(buffer.poses[:n], disps, intr, a, b)
        mag = flow.norm(dim=-1)
        good = valid.double().mean(dim=(1, 2))
        mean = (mag * valid).sum(dim=(1, 2)) / valid.sum(dim=(1, 2)).clamp(min=1)
        out.append(torch.where(good > 0.5, mean, torch.full_like(mean, float("inf"))))
    return 0.5 * (out[0] + out[1])


class FactorGraph:
    """Active edges of the sliding window plus retired edges that keep their targets.

    Retired edges are kept in batches, one per `retire` call with its `before` bound (every edge of a
    batch has an end below it), so the window BA looks only at recent batches instead of concatenating
    the whole history at every keyframe.
    """

    def __init__(self, buffer: KeyframeBuffer, source: CorrespondenceSource, intrinsics: torch.Tensor):
        self.buffer = buffer
        self.source = source
        self.intrinsics = intrinsics  # [fx, fy, cx, cy] at the BA resolution, float64
        self.active = Edges()
        self._retired: list[tuple[int, Edges]] = []  # (bound, edges) in retirement order; every edge of a batch
        # has an end below its bound and the bounds never decrease
        self._pairs: set[tuple[int, int]] = set()  # every edge, active or retired (edges are never dropped)

    @property
    def retired(self) -> Edges:
        """All retired edges."""
        return Edges.concat([edges for _, edges in self._retired])

    def has_edge(self, i: int, j: int) -> bool:
        return (i, j) in self._pairs

    def reactivate(self) -> None:
        """Make every retired edge active again (for the global BA)."""
        self.active = Edges.concat([self.active, *(edges for _, edges in self._retired)])
        self._retired = []

    def add(self, pairs: list[tuple[int, int]], chunk: int = 256) -> None:
        """Add directed edges that do not exist yet, with fresh correspondences (matched in chunks)."""
        pairs = [(i, j) for i, j in dict.fromkeys(pairs) if i != j and not self.has_edge(i, j)]
        if not pairs:
            return
        ii = torch.tensor([p[0] for p in pairs])
        jj = torch.tensor([p[1] for p in pairs])
        parts = [Edges(ii[c], jj[c], *self.correspondences(ii[c], jj[c])) for c in pair_chunks(ii, jj, chunk)]
        self.active = Edges.concat([self.active, *parts])
        self._pairs.update(pairs)

    def add_retired(self, pairs: list[tuple[int, int]]) -> None:
        """Add directed edges between keyframes far apart in time (a loop) straight to the retired edges, matched
        under the current estimate: the window BA, which holds the old end fixed, leaves them to the global BA."""
        pairs = [(i, j) for i, j in dict.fromkeys(pairs) if i != j and not self.has_edge(i, j)]
        if not pairs:
            return
        ii = torch.tensor([p[0] for p in pairs])
        jj = torch.tensor([p[1] for p in pairs])
        bound = max([int(torch.minimum(ii, jj).max()) + 1] + [b for b, _ in self._retired[-1:]])
        self._retired.append((bound, Edges(ii, jj, *self.correspondences(ii, jj))))
        self._pairs.update(pairs)

    def correspondences(self, ii: torch.Tensor, jj: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Match each edge, seeded with the coordinates induced by the current estimate; an edge whose
        reverse is in the same call is matched together with it."""
        b = self.buffer
        rep = reproject(b.poses[: b.count], b.disps[: b.count], self.intrinsics, ii, jj)
        seeds = torch.where(rep.valid[..., None], rep.coords, torch.full_like(rep.coords, float("nan"))).numpy()
        pairs = {(int(i), int(j)): e for e, (i, j) in enumerate(zip(ii, jj, strict=True))}
        out: list = [None] * len(ii)
        for (i, j), e in pairs.items():
            if out[e] is not None:
                continue
            r = pairs.get((j, i))
            if r is not None:
                t, w, t_r, w_r = self.source.match_both(b.features[i], b.features[j], seeds[e], seeds[r])
                out[r] = (t_r, w_r)
            else:
                t, w = self.source.match(b.features[i], b.features[j], seeds[e])
            out[e] = (t, w)
        # float32 as the matcher gives them (the BA linearises in float32): half the memory of the edges
        targets = torch.stack([torch.from_numpy(np.asarray(t, np.float32)) for t, _ in out])
        weights = torch.stack([torch.from_numpy(np.asarray(w, np.float32)) for _, w in out])
        return targets, weights

    def refresh(self, mask: torch.Tensor, tolerance_px: float = 0.0, chunk: int = 256) -> None:
        """Recompute the correspondences of the active edges in `mask` from the current estimate, skipping
        edges whose matches the estimate already reproduces within `tolerance_px` (weighted mean)."""
        if tolerance_px > 0 and int(mask.sum()):
            b = self.buffer
            ii, jj = self.active.ii[mask], self.active.jj[mask]
            rep = reproject(b.poses[: b.count], b.disps[: b.count], self.intrinsics, ii, jj)
            w = self.active.weight[mask].min(dim=-1).values * rep.valid
            gap = (rep.coords - self.active.target[mask]).norm(dim=-1)
            mean = (w * gap).sum(dim=(1, 2)) / w.sum(dim=(1, 2)).clamp(min=1e-9)
            chosen = torch.nonzero(mask).flatten()[mean > tolerance_px]
            mask = torch.zeros_like(mask)
            mask[chosen] = True
        chosen = torch.nonzero(mask).flatten()
        for c in pair_chunks(self.active.ii[chosen], self.active.jj[chosen], chunk):
            part = chosen[c]
            target, weight = self.correspondences(self.active.ii[part], self.active.jj[part])
            self.active.target[part] = target
            self.active.weight[part] = weight

    def retire(self, before: int) -> None:
        """Move active edges with an end before keyframe `before` to the retired set."""
        old = (self.active.ii < before) | (self.active.jj < before)
        if int(old.sum()):
            bound = max([before] + [b for b, _ in self._retired[-1:]])  # kept non-decreasing
            self._retired.append((bound, self.active.select(old)))
            self.active = self.active.select(~old)

    def matched(self, count: int, threshold: float) -> np.ndarray:
        """(count, h, w) bool: the pixels of each of the first `count` keyframes that some edge from it matches
        (weight above `threshold` on both axes), active or retired."""
        hits = torch.zeros((count, *self.buffer.disps.shape[1:]))
        for edges in [self.active, *(edges for _, edges in self._retired)]:
            if edges.weight is not None:
                keep = edges.ii < count
                hits.index_add_(0, edges.ii[keep], (edges.weight[keep].min(dim=-1).values > threshold).float())
        return (hits > 0).numpy()

    def edges_within(self, keep_retired_from: int) -> Edges:
        """Active edges plus retired edges whose ends are both ≥ `keep_retired_from`."""
        recent = []
        for before, edges in reversed(self._retired):
            if before <= keep_retired_from:
                break  # the bounds only grow: this batch and all earlier ones have an end below
            recent.append(edges.select((edges.ii >= keep_retired_from) & (edges.jj >= keep_retired_from)))
        return Edges.concat([self.active, *reversed(recent)])


def pair_chunks(ii: torch.Tensor, jj: torch.Tensor, chunk: int) -> list[torch.Tensor]:
    """Index sets of about `chunk` edges each, an edge in the same set as its reverse (the two are matched
    together): the reprojection of thousands of edges at once would take gigabytes. Up to `chunk` edges
    stay one set in their order."""
    if len(ii) <= chunk:
        return [torch.arange(len(ii))] if len(ii) else []
    n = int(torch.maximum(ii, jj).max()) + 1
    key = torch.minimum(ii, jj) * n + torch.maximum(ii, jj)
    order = torch.argsort(key, stable=True)
    key = key[order]
    out, start = [], 0
    while start < len(order):
        stop = min(start + chunk, len(order))
        while stop < len(order) and key[stop] == key[stop - 1]:
            stop += 1
        out.append(order[start:stop])
        start = stop
    return out


def temporal_pairs(k: int, first: int, radius: int) -> list[tuple[int, int]]:
    """Both directions between keyframe k and its `radius` predecessors (not before `first`)."""
    pairs = []
    for i in range(max(first, k - radius), k):
        pairs += [(i, k), (k, i)]
    return pairs


def proximity_pairs(
    buffer: KeyframeBuffer,
    intrinsics: torch.Tensor,
    new: list[int],
    candidates: list[int],
    max_distance: float,
    max_pairs: int,
    suppression: int,
    existing: set[tuple[int, int]],
) -> list[tuple[int, int]]:
    """Closest (new, candidate) pairs by frame distance, both directions, with duplicate suppression."""
    pairs = [(i, j) for i in new for j in candidates if i != j and buffer.segment[i] == buffer.segment[j]]
    if not pairs:
        return []
    d = frame_distance(buffer, intrinsics, [p[0] for p in pairs], [p[1] for p in pairs]).numpy()
    chosen: list[tuple[int, int]] = []
    taken = {tuple(sorted(e)) for e in existing}
    for idx in np.argsort(d, kind="stable"):
        if d[idx] > max_distance or len(chosen) >= 2 * max_pairs:
            break
        i, j = pairs[idx]
        lo, hi = min(i, j), max(i, j)
        if any(abs(lo - a) <= suppression and abs(hi - b) <= suppression for a, b in taken):
            continue
        taken.add((lo, hi))
        chosen += [(i, j), (j, i)]
    return chosen
