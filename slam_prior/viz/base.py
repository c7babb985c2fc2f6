"""The visualiser interface the pipeline calls at each stage; the default does nothing."""

from __future__ import annotations

import numpy as np

from slam_prior.types import DepthPrediction, Frame, Trajectory


class Visualizer:
    """Hooks called by the pipeline. Every method is optional to override; the base does nothing."""

    def log_frame(self, frame: Frame, prediction: DepthPrediction | None = None) -> None:
        """A new input frame and the prior's prediction for it."""

    def log_pose(self, frame: Frame, T_wc: np.ndarray, is_keyframe: bool) -> None:
        """The tracked camera-to-world pose of `frame` (metres)."""

    def log_keyframe_depth(self, index: int, depth: np.ndarray, rgb: np.ndarray | None, intrinsics,
                           T_wc: np.ndarray) -> None:
        """A BA-refined keyframe depth map (z-depth metres) at its pose."""

    def log_ground(self, index: int, road: np.ndarray) -> None:
        """The pixels of keyframe `index` (frame index) an accepted road plane took as road (`--camera-height`):
        (h, w) bool at the BA resolution, logged when the next keyframe has confirmed the plane."""

    def log_loop_correction(self, before: np.ndarray, after: np.ndarray) -> None:
        """A loop was closed: the keyframe camera centres (K, 3) of the tracked segment before and after the pose
        graph moved them (the SLAM's world frame)."""

    def log_trajectory(self, name: str, trajectory: Trajectory) -> None:
        """A whole trajectory, e.g. 'estimate' or 'ground_truth'."""

    def log_mesh(self, mesh) -> None:
        """The fused map (Open3D TriangleMesh, world frame)."""

    def close(self) -> None:
        """Flush and release resources."""


class NullVisualizer(Visualizer):
    """The default: sees every stage and does nothing."""
