"""The one rule every trajectory metric shares: one estimated pose per ground-truth pose, at least two."""

from __future__ import annotations

from slam_prior.errors import SlamPriorError


def check_pose_pairs(n_gt: int, n_est: int, metric: str, fix: str) -> None:
    """Raise SlamPriorError, naming `metric` and what to do (`fix`), unless both trajectories have the same
    n ≥ 2 poses."""
    if n_gt != n_est:
        raise SlamPriorError(f"{metric}: the ground truth has {n_gt} poses but the estimate has {n_est}; {fix}")
    if n_gt < 2:
        raise SlamPriorError(f"{metric}: need at least 2 poses, got {n_gt}")
