"""The shared keyframe buffer: poses, inverse depths, depth priors and matcher features per keyframe."""

from __future__ import annotations

import torch

from slam_prior.geometry import lie


class KeyframeBuffer:
    """Growing storage for keyframes at the BA resolution (h × w).

    poses: world-to-camera [tx, ty, tz, qx, qy, qz, qw] float64; disps: inverse depth (1/m with a
    metric prior, scale-free without); prior: prior inverse depth, 0 where invalid; alpha: prior weight;
    ground / ground_alpha: the same for the road plane at the camera's height (slam/ground.py), kept apart
    from the depth prior so that the map and the monocular checks see only the latter; the BA takes both
    (`priors`); up: the world's up direction measured in each keyframe's image (camera frame, NaN where none;
    slam/verticals.py), held by the BA when `vertical_prior` is set.
    """

    def __init__(self, height: int, width: int, capacity: int = 64):
        self.height, self.width = height, width
        self.count = 0
        self.poses = lie.identity(capacity)
        self.disps = torch.ones(capacity, height, width, dtype=torch.float64)
        self.prior = torch.zeros(capacity, height, width, dtype=torch.float64)
        self.alpha = torch.zeros(capacity, height, width, dtype=torch.float64)
        self.ground = torch.zeros(capacity, height, width, dtype=torch.float64)
        self.ground_alpha = torch.zeros(capacity, height, width, dtype=torch.float64)
        self.up = torch.full((capacity, 3), float("nan"), dtype=torch.float64)
        self.vertical_prior = None  # VerticalPriorOptions: the BA holds keyframes to the measured up directions
        self.prior_trust = 1.0  # factor on every depth-prior weight the BA sees (the road's check, slam/ground.py)
        self.baselines: list[tuple[int, int, float]] = []  # (a, b, metric length of the pair's translation)
        self.frame_index: list[int] = []
        self.timestamp: list[float] = []
        self.segment: list[int] = []
        self.features: list[object] = []
        self._segment_first: list[int] = []  # buffer index of the first keyframe of each keyframe's segment

    def __len__(self) -> int:
        return self.count

    def _grow(self) -> None:
        extra = len(self.poses)
        self.poses = torch.cat([self.poses, lie.identity(extra)])
        self.up = torch.cat([self.up, torch.full_like(self.up, float("nan"))])
        for name in ("disps", "prior", "alpha", "ground", "ground_alpha"):
            old = getattr(self, name)
            setattr(self, name, torch.cat([old, torch.zeros_like(old)]))

    def append(self, frame_index, timestamp, segment, features, pose, disps, prior=None, alpha=None,
               up=None) -> int:
        """Add a keyframe and return its buffer index."""
        if self.count == len(self.poses):
            self._grow()
        k = self.count
        self.poses[k] = pose
        self.disps[k] = disps
        self.prior[k] = 0 if prior is None else prior
        self.alpha[k] = 0 if alpha is None else alpha
        self.up[k] = float("nan") if up is None else torch.as_tensor(up, dtype=torch.float64)
        self.frame_index.append(int(frame_index))
        self.timestamp.append(float(timestamp))
        same_segment = k > 0 and self.segment[-1] == int(segment)
        self._segment_first.append(self._segment_first[-1] if same_segment else k)
        self.segment.append(int(segment))
        self.features.append(features)
        self.count += 1
        return k

    def segment_start(self, k: int) -> int:
        """Buffer index of the first keyframe of keyframe k's segment."""
        return self._segment_first[k]

    def has_prior(self) -> bool:
        return bool((self.alpha[: self.count] > 0).any())

    def priors(self, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(prior inverse depth, weight) of keyframes `idx` for the BA: the depth prior and the ground prior as
        one term in the log, α₁(l − l₁)² + α₂(l − l₂)² = (α₁ + α₂)(l − l̄)² + const for l = log d, with l̄ their
        α-weighted mean; α₁ is the depth prior's weight × `prior_trust`."""
        a1, a2 = self.alpha[idx] * self.prior_trust, self.ground_alpha[idx]
        total = a1 + a2
        one = torch.ones_like(total)

        def log(p, a):
            return torch.where(a > 0, torch.log(torch.where(a > 0, p, one)), torch.zeros_like(p))

        mean = (a1 * log(self.prior[idx], a1) + a2 * log(self.ground[idx], a2)) / torch.where(total > 0, total, one)
        return torch.where(total > 0, torch.exp(mean), torch.zeros_like(mean)), total

    def has_depth_prior(self, first: int, last: int) -> bool:
        """Whether some pixel of keyframes first..last has a weighted depth prior."""
        return bool((self.alpha[first:last + 1] > 0).any())

    def constrains_scale(self, first: int, last: int) -> bool:
        """Whether a depth or ground prior fixes the metric scale of keyframes first..last."""
        return self.has_depth_prior(first, last) or bool((self.ground_alpha[first:last + 1] > 0).any())

    def vertical_constraints(self, first: int, last: int):
        """The measured up directions of keyframes first..last as `slam.verticals.Verticals` (indices from
        `first`), or None (not asked for, or none measured)."""
        if self.vertical_prior is None:
            return None
        from slam_prior.slam.verticals import vertical_constraints

        return vertical_constraints(self.poses[: last + 1], self.up[: last + 1], first, self.vertical_prior)

    def baseline_constraints(self, weight: float, first: int, last: int):
        """The metric baseline lengths of keyframes first..last as `slam.baseline.Baselines` (indices from
        `first`), or None. A depth prior the road found unbiased measures the same scale as the road's baselines,
        so where keyframes first..last have a depth prior the baselines weigh only what the road distrusts of it:
        weight × (1 − prior_trust)."""
        from slam_prior.slam.baseline import Baselines

        if self.has_depth_prior(first, last):
            weight *= 1.0 - self.prior_trust
        pairs = self.baselines
        if not pairs or weight <= 0:
            return None
        return Baselines(torch.tensor([a for a, _, _ in pairs], dtype=torch.long),
                         torch.tensor([b for _, b, _ in pairs], dtype=torch.long),
                         torch.tensor([length for _, _, length in pairs], dtype=torch.float64),
                         weight).select(first, last)
