"""PNG plots of a trajectory evaluation: top view of ground truth vs estimate, error vs segment length.

matplotlib is imported lazily and drawn through its Agg canvas (no display, no global backend change).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slam_prior.evaluation.kitti import KittiResult
from slam_prior.io.atomic import atomic_write
from slam_prior.types import Trajectory

AXIS_NAMES = "xyz"
DPI = 120


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(figure)
    return figure


def _save(figure, path: str | Path) -> Path:
    return atomic_write(path, lambda tmp: figure.savefig(tmp, format="png", bbox_inches="tight"))


def top_view_axes(positions: np.ndarray) -> tuple[int, int]:
    """The two world axes along which the ground truth spreads most (x–z for a KITTI camera frame)."""
    spread = np.ptp(positions, axis=0)
    first, second = sorted(np.argsort(spread)[-2:])
    return int(first), int(second)


def plot_top_view(gt: Trajectory, est: Trajectory, path: str | Path, title: str = "") -> Path:
    """Ground-truth and estimated camera positions (metres) seen from above, as a PNG."""
    a, b = top_view_axes(gt.positions)
    figure = _figure(6, 6)
    ax = figure.add_subplot(1, 1, 1)
    ax.plot(gt.positions[:, a], gt.positions[:, b], "k-", lw=1.5, label="ground truth")
    ax.plot(est.positions[:, a], est.positions[:, b], "r-", lw=1.0, label="estimate")
    ax.plot(gt.positions[:1, a], gt.positions[:1, b], "ks", label="start")
    ax.set_xlabel(f"{AXIS_NAMES[a]} [m]")
    ax.set_ylabel(f"{AXIS_NAMES[b]} [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    if title:
        ax.set_title(title)
    return _save(figure, path)


def plot_segment_errors(result: KittiResult, path: str | Path, title: str = "") -> Path:
    """Translation (%) and rotation (deg/100 m) error against segment length and speed, as a PNG."""
    figure = _figure(10, 7)
    panels = [
        (result.per_length, "t_rel", "path length [m]", "translation error [%]"),
        (result.per_length, "r_rel", "path length [m]", "rotation error [deg/100m]"),
        (result.per_speed, "t_rel", "speed [m/s]", "translation error [%]"),
        (result.per_speed, "r_rel", "speed [m/s]", "rotation error [deg/100m]"),
    ]
    for i, (bins, key, xlabel, ylabel) in enumerate(panels, start=1):
        ax = figure.add_subplot(2, 2, i)
        ax.plot([b.value for b in bins], [getattr(b, key) for b in bins], "bo-")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    if title:
        figure.suptitle(title)
    return _save(figure, path)


def plot_ground_heights(ground: dict, path: str | Path) -> Path:
    """The camera height (m) each keyframe's road plane ends with in the BA, against its frame index, with the
    given height, as a PNG (`ground`: the `ground` section of metrics.json)."""
    frames = np.array([int(k) for k in ground["heights"]])
    heights = np.array(list(ground["heights"].values()), dtype=np.float64)
    figure = _figure(8, 3.5)
    ax = figure.add_subplot(1, 1, 1)
    ax.plot(frames, heights, "bo-", ms=3, lw=0.8, label="road plane in the BA")
    ax.axhline(ground["camera_height"], color="k", ls="--", lw=1.0, label="given camera height")
    ax.set_xlabel("frame")
    ax.set_ylabel("camera height [m]")
    ax.set_title(f"road planes on {ground['keyframes_with_ground']} keyframes ({100 * ground['share']:.0f} %)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    return _save(figure, path)
