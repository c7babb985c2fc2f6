"""Loop closure while tracking: when a new keyframe comes back to where an old one was, verify the pair and close
the loop with a pose graph; the pair joins the factor graph, so the final dense BA makes the depths and the map
agree across it.

Candidates come two ways. Geometric (the DROID-SLAM way, made reliable by a metric scale): keyframes at least
`min_gap` keyframes back whose camera centres lie within `radius` metres and whose viewing directions within
`max_angle`, closest first, kept if the current estimate makes their views overlap (`graph.frame_distance`).
Appearance, for a drift larger than that radius: the keyframes whose bags of words are most similar
(`places.PlaceIndex`), kept when similar enough and when the previous keyframe's most similar ones lie beside them
(a place seen again is seen again from the next keyframe too; one look-alike facade is not).
A candidate is accepted when the dense matches of the pair, both directions (seeded by the estimate, and by no
motion at all for a drift the estimate's seed cannot lead the matcher through), give one relative pose: a
motion-only fit on each keyframe's depth, the two fits agreeing (on where they put the matched pixels), a share of
the pixels consistent with them, and a correction of the current estimate no larger than the drift the path between
them can have built up (a false match on the repeated facades of a street asks for a jump; a loop is worth less
than a false loop costs). The keyframes' ORB features must agree too: of their mutual nearest descriptors, a share
must fit one pose of the new keyframe on the old one's depth (RANSAC PnP). Dense flow alone lets a street of
repeated facades and an identical road layout pass (the same texture at the same place in the image matches under
no motion); distinct features placed by their depth do not.

A run whose scale is metric (a depth prior or a camera height) closes loops in SE3. A monocular run drifts in
scale, so its loops are Sim3: the pair's scale ratio is measured from the two keyframes' depths at their matches, the
pose graph is Sim3 and its result goes back to the buffer as SE3 poses with each keyframe's depths rescaled; its
candidates come from appearance alone and its corrections are bounded in rotation only (its distances have no unit).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from slam_prior.geometry import lie
from slam_prior.geometry.projective import backproject, reproject
from slam_prior.geometry.rotation import rotation_angle_deg
from slam_prior.slam.ba import BAOptions
from slam_prior.slam.graph import FactorGraph, frame_distance
from slam_prior.slam.motion_filter import matched_pixels
from slam_prior.slam.places import PlaceIndex
from slam_prior.slam.pose_graph import RelativePoses, optimise_pose_graph, relative_poses, sim3_of
from slam_prior.slam.pose_only import refine_pose

logger = logging.getLogger(__name__)


@dataclass
class LoopOptions:
    min_gap: int = 30  # keyframes back at least (the proximity edges look back 16 / 24)
    radius: float = 10.0  # m between camera centres
    max_angle: float = 30.0  # degrees between viewing directions
    candidates: int = 2  # closest candidates verified per keyframe
    max_flow: float = 64.0  # frame distance (px at half the BA resolution) of a candidate under the estimate
    min_inliers: float = 0.2  # share of a keyframe's pixels matched within `inlier_px` of the fitted pose (the
    # end of the 1,800-frame drive meets its start at 20-23 %; a view that only the estimate overlaps: 3 %)
    inlier_px: float = 1.5  # BA px
    agreement_px: float = 0.5  # BA px: the two fits move the old keyframe's matched pixels to within this of each
    # other (median). In pixels, not metres: in a street seen far ahead a sideways shift and a turn move the view
    # alike, and two fits of one true loop can differ by 0.6 m there (0.3 px; the held-out drive's end, tiny-synth)
    agreement_deg: float = 2.0  # and their rotations by at most this
    drift: float = 0.05  # the correction of the estimate is at most this share of the path between the two
    drift_floor_m: float = 1.0  # (+ this) and at most `drift_deg` (+ 2°) per 100 m of that path
    drift_deg: float = 4.0  # tiny-synth + height returns to the held-out drive's start 16.7° off after 474 m
    # (3°: 16.2° allowed, a true loop lost); the features, inliers and the fits' agreement reject look-alikes
    cooldown: int = 10  # keyframes after an accepted loop before the next is looked for (a revisit offers one at
    # every keyframe; each verification costs two dense matches and two fits)
    retry: int = 3  # keyframes after a rejected candidate before the next is looked for
    appearance: bool = True  # candidates by appearance too (places.PlaceIndex)
    similar: int = 3  # most similar keyframes noted per keyframe; the first of them is the appearance candidate
    min_similarity: float = 0.4  # of two keyframes' bags of words (inner product of unit tf-idf vectors; on the
    # synthetic drives, eval/results/place_recognition.md: look-alike facades reach 0.3-0.5, revisits 0.4-0.9)
    consistency: int = 4  # keyframes: an appearance candidate needs one of the previous keyframe's within this
    feature_px: float = 0.5  # BA px: an ORB match fits a PnP pose within this (4 px at the working resolution)
    min_feature_share: float = 0.35  # of the pair's ORB matches that fit one pose (the synthetic drives' true
    # loops: 46-48 %; look-alike streets 60-250 m apart: 6-27 %, measured on their true depths at BA resolution)
    min_feature_inliers: int = 30
    odometry_sigma: tuple[float, float, float] = (0.05, 0.005, 0.01)  # m, rad, log scale: of the keyframe-to-
    # keyframe poses in the graph (the scale in Sim3 only)
    loop_weight: float = 10.0  # information of a loop edge relative to an odometry edge


@dataclass
class Loop:
    old: int  # buffer indices
    new: int
    relative: torch.Tensor  # (7,) measured G = T_new · T_old⁻¹, in the old keyframe's units
    scale: float | None = None  # the new keyframe's depth units per unit of the old one's (None: metric, SE3)


def camera_centres(poses: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """World positions (N, 3) and viewing directions (N, 3, unit) of world-to-camera poses (N, 7)."""
    M = lie.matrix(poses)
    R, t = M[:, :3, :3], M[:, :3, 3]
    centres = -(R.transpose(1, 2) @ t[..., None])[..., 0]
    return centres.numpy(), R[:, 2, :].numpy()  # the optical axis in the world is Rᵀ·e_z, the third row of R


class LoopCloser:
    """Looks for a loop at each new keyframe and closes the ones it verifies."""

    def __init__(self, graph: FactorGraph, options: LoopOptions, ba: BAOptions):
        self.graph = graph
        self.options = options
        self.ba = ba
        self.loops: list[Loop] = []
        self.rejected = 0
        self.corrections: list[tuple[np.ndarray, np.ndarray]] = []  # keyframe centres before / after each closure,
        # world frame (taken by a live view: SlamSystem.take_new_loops)
        self._cooldown_until = -1  # no loop is looked for before this keyframe: one was just closed
        self._retry_until = -1  # or a candidate was just rejected
        self._last_checked = -1
        self.places = PlaceIndex() if options.appearance else None
        self._image_scale = 1.0  # image pixels per BA pixel of the indexed keyframes
        self._similar: dict[int, list[tuple[int, float]]] = {}  # keyframe -> its most similar older keyframes

    def add_image(self, k: int, rgb: np.ndarray) -> None:
        """Index keyframe k's image (every keyframe, in buffer order) and note its most similar older keyframes."""
        if self.places is None:
            return
        o = self.options
        self.places.add(k, rgb)
        self._image_scale = rgb.shape[1] / self.graph.buffer.width
        self._similar[k] = self.places.query(k, self.graph.buffer.segment_start(k), k - o.min_gap, o.similar)
        self._similar.pop(k - 2, None)

    def check(self, k: int, last: bool = False) -> bool:
        """Look for a loop of keyframe k; close it and return True when one is accepted. The `last` keyframe of a
        run is looked at within the wait after a rejected candidate too: a drive that ends where it began comes
        back in its last keyframes, and no later one would look."""
        o, b = self.options, self.graph.buffer
        start = b.segment_start(k)
        if (k <= self._last_checked or k < self._cooldown_until or (k < self._retry_until and not last)
                or k - start <= o.min_gap):
            return False
        self._last_checked = k
        metric = b.constrains_scale(start, k)
        candidates = self._candidates(k, start, metric)
        for j in candidates:
            loop = self._verify(j, k, metric)
            if loop is None:
                self.rejected += 1
                continue
            self._close(loop, start)
            self._cooldown_until = k + o.cooldown
            return True
        if candidates:
            self._retry_until = k + o.retry
        return False

    def _candidates(self, k: int, start: int, metric: bool) -> list[int]:
        """Geometric candidates (metric runs), closest first, then the appearance candidate."""
        geometric = self._near(k, start) if metric else []
        return geometric + [j for j in self._look_alikes(k, metric) if j not in geometric]

    def _look_alikes(self, k: int, metric: bool = True) -> list[int]:
        """The most similar older keyframe when similar enough, beside one of the previous keyframe's most similar,
        and, in a metric run, no farther under the estimate than the path between them can have drifted."""
        o, b = self.options, self.graph.buffer
        hits = self._similar.get(k, [])
        if not hits or hits[0][1] < o.min_similarity:
            return []
        j = hits[0][0]
        if not any(abs(j - i) <= o.consistency for i, _ in self._similar.get(k - 1, [])):
            return []
        if not metric:
            return [j]
        centres, _ = camera_centres(b.poses[torch.tensor([j, k])])
        return [j] if np.linalg.norm(centres[1] - centres[0]) <= self._drift_bound(j, k)[0] else []

    def _drift_bound(self, j: int, k: int) -> tuple[float, float]:
        """The largest correction (pose units, degrees) a loop j-k may ask: what the path between can drift."""
        o = self.options
        path = _path_length(self.graph.buffer.poses[j : k + 1])
        return o.drift_floor_m + o.drift * path, 2.0 + o.drift_deg * path / 100.0

    def _near(self, k: int, start: int) -> list[int]:
        o, b = self.options, self.graph.buffer
        old = np.arange(start, k - o.min_gap + 1)
        centres, axes = camera_centres(b.poses[torch.from_numpy(np.append(old, k))])
        distance = np.linalg.norm(centres[:-1] - centres[-1], axis=1)
        angle = np.degrees(np.arccos(np.clip(axes[:-1] @ axes[-1], -1.0, 1.0)))
        near = np.flatnonzero((distance < o.radius) & (angle < o.max_angle))
        chosen = old[near[np.argsort(distance[near], kind="stable")]][: o.candidates]
        if not len(chosen):
            return []
        flow = frame_distance(b, self.graph.intrinsics, [k] * len(chosen), chosen.tolist()).numpy()
        return [int(j) for j, f in zip(chosen, flow, strict=True) if f < o.max_flow]

    def _matches(self, j: int, k: int, T_k: torch.Tensor, T_j: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Dense matches j -> k and k -> j (targets (2, h, w, 2), weights), the first seeded by keyframe j's depth
        seen from pose T_k, the second by k's depth seen from T_j (the estimate's poses; or the other keyframe's
        own pose: "the same place", for a drift the estimate's seed cannot lead the matcher through; or the fits)."""
        b = self.graph.buffer
        seeds = [self._seed(j, T_k), self._seed(k, T_j)]
        t_jk, w_jk, t_kj, w_kj = self.graph.source.match_both(b.features[j], b.features[k], *seeds)
        return (torch.from_numpy(np.stack([t_jk, t_kj]).astype(np.float32)),
                torch.from_numpy(np.stack([w_jk, w_kj]).astype(np.float32)))

    def _seed(self, a: int, T: torch.Tensor) -> np.ndarray:
        """Where keyframe a's pixels land in a camera at pose T (h, w, 2; NaN where its depth says nothing)."""
        b = self.graph.buffer
        rep = reproject(torch.stack([b.poses[a], T.to(b.poses.dtype)]), b.disps[a][None].expand(2, -1, -1),
                        self.graph.intrinsics, torch.tensor([0]), torch.tensor([1]))
        return torch.where(rep.valid[0, ..., None], rep.coords[0], float("nan")).numpy()

    def _fit(self, a: int, c: int, target: torch.Tensor, weight: torch.Tensor,
             guess: torch.Tensor) -> tuple[torch.Tensor, float, torch.Tensor]:
        """Pose of keyframe c fitted from `guess` to keyframe a's depth and its matches in c, the share of a's
        pixels matched within `inlier_px` of that pose, and those pixels (h, w) bool."""
        b, intr = self.graph.buffer, self.graph.intrinsics
        target, weight = target.double(), weight.double()
        pose = refine_pose(b.poses[a], b.disps[a], intr, guess, target, weight, iterations=8, robust=self.ba)
        rep = reproject(torch.stack([b.poses[a], pose]), b.disps[a][None].expand(2, -1, -1), intr,
                        torch.tensor([0]), torch.tensor([1]))
        close = (rep.coords[0] - target).norm(dim=-1) < self.options.inlier_px
        inliers = close & rep.valid[0] & torch.from_numpy(matched_pixels(weight.numpy()))
        return pose, float(inliers.double().mean()), inliers

    def _feature_inliers(self, j: int, k: int) -> tuple[int | None, float]:
        """ORB matches of keyframes j and k that one pose of k fits on j's depth (RANSAC PnP, OpenCV), and their
        share of the matches; (None, 0) when the keyframes were not indexed."""
        b = self.graph.buffer
        if self.places is None or max(j, k) >= len(self.places.keypoints):
            return None, 0.0
        p_j, p_k = ((p + 0.5) / self._image_scale - 0.5 for p in self.places.matches(j, k))  # pixel centres
        if len(p_j) < 6:
            return 0, 0.0
        fx, fy, cx, cy = self.graph.intrinsics.tolist()
        cells = np.clip(np.round(p_j).astype(int), 0, [b.width - 1, b.height - 1])
        disp = b.disps[j].numpy()[cells[:, 1], cells[:, 0]]
        near = disp > 0
        if near.sum() < 6:
            return 0, 0.0
        z = 1.0 / disp[near]
        X = np.stack([(p_j[near, 0] - cx) / fx * z, (p_j[near, 1] - cy) / fy * z, z], axis=1)
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        found, _, _, inliers = cv2.solvePnPRansac(X, p_k[near].astype(np.float64), K, None, iterationsCount=200,
                                                  reprojectionError=self.options.feature_px,
                                                  flags=cv2.SOLVEPNP_EPNP)
        count = len(inliers) if found and inliers is not None else 0
        return count, count / len(p_j)

    def _depth_ratio(self, a: int, c: int, pose: torch.Tensor, target: torch.Tensor, inliers: torch.Tensor) -> float:
        """Keyframe c's depth units per unit of a's: the median ratio of c's depth at the `inliers`' matches
        (`target`) to their depth under c's fitted `pose` (1 without inliers)."""
        b = self.graph.buffer
        if not inliers.any():
            return 1.0
        M = lie.matrix(torch.stack([b.poses[a], pose]))
        G = M[1] @ lie.invert_matrix(M[:1])[0]
        h, w = b.disps[a].shape
        v, u = torch.nonzero(inliers, as_tuple=True)
        points = backproject(b.disps[a].double(), self.graph.intrinsics)[v, u]  # (x, y, 1, inverse depth)
        z = (points[:, :3] / points[:, 3:] @ G[:3, :3].T + G[:3, 3])[:, 2]
        grid = target[v, u] / torch.tensor([(w - 1) / 2, (h - 1) / 2], dtype=target.dtype) - 1  # to [-1, 1]
        disp_c = torch.nn.functional.grid_sample(b.disps[c][None, None].double(), grid[None, None].double(),
                                                 align_corners=True)[0, 0, 0]
        keep = (disp_c > 0) & (z > 0)
        return float(torch.median(1.0 / (disp_c[keep] * z[keep]))) if keep.any() else 1.0

    def _verify(self, j: int, k: int, metric: bool = True) -> Loop | None:
        o, b = self.options, self.graph.buffer
        frames = b.frame_index[j], b.frame_index[k]
        # the features first: a few milliseconds, where the dense check costs three matches and six fits
        features, feature_share = self._feature_inliers(j, k)
        if features is not None and (feature_share < o.min_feature_share or features < o.min_feature_inliers):
            logger.debug("loop candidate frames %d-%d rejected: %d ORB matches (%.0f %%) fit one pose", *frames,
                         features, 100 * feature_share)
            return None
        best = None
        # the estimate's guess, then "the same place"; the better of the two matched again under its fits
        for guess in ("estimate", "same place", "fits"):
            T_k, T_j = {"estimate": (b.poses[k], b.poses[j]), "same place": (b.poses[j], b.poses[k])}.get(
                guess) or (best[0], best[2])
            targets, weights = self._matches(j, k, T_k, T_j)
            pose_k, share_jk, inliers_jk = self._fit(j, k, targets[0], weights[0], T_k)
            pose_j, share_kj, _ = self._fit(k, j, targets[1], weights[1], T_j)
            if best is None or min(share_jk, share_kj) > min(best[1], best[3]):
                best = pose_k, share_jk, pose_j, share_kj, targets[0], inliers_jk
        pose_k, share_jk, pose_j, share_kj, target_jk, inliers_jk = best
        scale = None if metric else self._depth_ratio(j, k, pose_k, target_jk, inliers_jk)
        fitted = relative_poses(torch.stack([b.poses[j], pose_k]), torch.tensor([0]), torch.tensor([1]))[0]
        reverse = relative_poses(torch.stack([pose_j, b.poses[k]]), torch.tensor([0]), torch.tensor([1]))[0]
        if not metric:
            reverse[:3] /= scale  # in the old keyframe's units, as `fitted`
        current = relative_poses(b.poses, torch.tensor([j]), torch.tensor([k]))[0]
        agree_px = _reprojection_gap(b.disps[j], self.graph.intrinsics, fitted, reverse, inliers_jk)
        agree_deg = _difference(fitted, reverse)[1]
        moved_m, moved_deg = _difference(fitted, current)
        path = _path_length(b.poses[j : k + 1])
        bound_m, bound_deg = self._drift_bound(j, k)
        reasons = []
        if min(share_jk, share_kj) < o.min_inliers:
            reasons.append(f"inliers {100 * share_jk:.0f} / {100 * share_kj:.0f} %")
        if not agree_px <= o.agreement_px or agree_deg > o.agreement_deg:
            reasons.append(f"the two fits differ by {agree_px:.2f} px, {agree_deg:.1f}°")
        if (metric and moved_m > bound_m) or moved_deg > bound_deg:
            reasons.append(f"a correction of {moved_m:.2f} m, {moved_deg:.1f}° after {path:.0f} m")
        if reasons:
            logger.debug("loop candidate frames %d-%d rejected: %s", *frames, "; ".join(reasons))
            return None
        orb = "" if features is None else f"; {features} ORB matches fit one pose, {100 * feature_share:.0f} %"
        logger.info("loop closed: frame %d back at frame %d (%.0f m of path; corrected by %.2f m, %.1f°%s; inliers "
                    "%.0f / %.0f %%%s)", frames[1], frames[0], path, moved_m, moved_deg,
                    "" if metric else f"; scale {scale:.3f}", 100 * share_jk, 100 * share_kj, orb)
        return Loop(j, k, fitted, scale)

    def _close(self, loop: Loop, start: int) -> None:
        """Pose graph over the segment's keyframes up to the loop (those up to its old end held; Sim3 when a loop
        of the segment measured a scale), then the pair's edges in the factor graph, matched again under the
        corrected poses."""
        o, b = self.options, self.graph.buffer
        self.loops.append(loop)
        idx = torch.arange(start, loop.new + 1)
        loops = [x for x in self.loops if x.old >= start]
        sim3 = any(x.scale is not None for x in loops)
        poses = sim3_of(b.poses[idx]) if sim3 else b.poses[idx]
        ii = torch.cat([torch.arange(len(idx) - step) for step in (1, 2)] + [torch.tensor([x.old for x in loops])])
        jj = torch.cat([torch.arange(step, len(idx)) for step in (1, 2)] + [torch.tensor([x.new for x in loops])])
        ii[len(ii) - len(loops):] -= start
        jj[len(jj) - len(loops):] -= start
        odometry = len(ii) - len(loops)
        closures = torch.stack([_loop_measurement(x, sim3) for x in loops])
        measured = torch.cat([relative_poses(poses, ii[:odometry], jj[:odometry]), closures])
        sigma_t, sigma_r, sigma_s = o.odometry_sigma
        sigmas = [sigma_t] * 3 + [sigma_r] * 3 + ([sigma_s] if sim3 else [])
        information = torch.diag(torch.tensor(sigmas, dtype=torch.float64) ** -2).expand(len(ii), -1, -1).clone()
        information[odometry:] *= o.loop_weight
        before = camera_centres(b.poses[idx])[0]
        closed = optimise_pose_graph(poses, RelativePoses(ii, jj, measured, information), idx <= loop.old)
        if sim3:  # X ↦ s·R·X + t: the pose (R, t / s) in the world's units, the depths divided by s
            scales = closed[:, 7]
            closed = torch.cat([closed[:, :3] / scales[:, None], closed[:, 3:7]], dim=1)
            b.disps[idx] *= scales[:, None, None].to(b.disps.dtype)
        b.poses[idx] = closed.to(b.poses.dtype)
        self.corrections.append((before, camera_centres(b.poses[idx])[0]))
        self.graph.add_retired([(loop.old, loop.new), (loop.new, loop.old)])

    def summary(self) -> dict:
        b = self.graph.buffer
        return {"accepted": len(self.loops), "rejected": self.rejected,
                "pairs": [[b.frame_index[x.old], b.frame_index[x.new]] for x in self.loops]}


def _loop_measurement(loop: Loop, sim3: bool) -> torch.Tensor:
    """A loop's measured G = T_new · T_old⁻¹ in SE3 (7,) or Sim3 (8,): s·(R·X + t) for a scale ratio s."""
    if not sim3:
        return loop.relative
    s = 1.0 if loop.scale is None else loop.scale
    scaled = loop.relative.clone()
    scaled[:3] *= s
    return sim3_of(scaled[None], torch.tensor([s]))[0]


def _reprojection_gap(disp: torch.Tensor, intrinsics: torch.Tensor, A: torch.Tensor, B: torch.Tensor,
                      pixels: torch.Tensor) -> float:
    """Median distance (px) between where relative poses A and B (7,) put a frame's `pixels` (h, w bool) at its
    inverse depth `disp` (h, w); NaN without pixels."""
    if not pixels.any():
        return float("nan")
    poses = torch.stack([lie.identity(1, dtype=torch.float64)[0], A.double(), B.double()])
    rep = reproject(poses, disp.double()[None].expand(3, -1, -1), intrinsics.double(), torch.tensor([0, 0]),
                    torch.tensor([1, 2]))
    return float((rep.coords[0][pixels] - rep.coords[1][pixels]).norm(dim=-1).median())


def _difference(A: torch.Tensor, B: torch.Tensor) -> tuple[float, float]:
    """Translation (pose units) and rotation (degrees) between two poses (7,)."""
    M = lie.matrix(torch.stack([A, B]))
    D = (M[0] @ lie.invert_matrix(M[1:])[0]).numpy()
    return float(np.linalg.norm(D[:3, 3])), float(rotation_angle_deg(D[:3, :3]))


def _path_length(poses: torch.Tensor) -> float:
    centres, _ = camera_centres(poses)
    return float(np.linalg.norm(np.diff(centres, axis=0), axis=1).sum())
