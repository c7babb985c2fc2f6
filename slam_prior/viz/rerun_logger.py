"""Live view in rerun: camera with image / prior depth / normals, keyframe point clouds, trajectories,
the road pixels of the camera height's planes and the TSDF mesh. Entity tree: world/camera (pose, pinhole,
images), world/keyframes/<i>, world/trajectory/<name>, world/loop/before|after (the keyframes around the last
loop closed), world/map, ground/road (the last keyframe's road).
World frame as the SLAM's; camera frame OpenCV (RDF)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError
from slam_prior.types import DepthPrediction, Frame, Trajectory
from slam_prior.viz.base import Visualizer

INSTALL_HINT = "the live view needs rerun: pip install rerun-sdk"
KEYFRAME_POINT_STRIDE = 4  # log every 4th pixel of a keyframe depth map as a 3-D point


def _rerun():
    try:
        import rerun
    except ImportError:
        raise SlamPriorError(INSTALL_HINT) from None
    return rerun


def _normal_image(normal: np.ndarray) -> np.ndarray:
    """Unit normals (H×W×3) -> uint8 RGB, (n + 1) / 2 per channel; zeros stay black."""
    valid = np.any(normal != 0, axis=-1, keepdims=True)
    return np.where(valid, np.clip((normal + 1.0) * 127.5, 0, 255), 0).astype(np.uint8)


class RerunVisualizer(Visualizer):
    """Log to a rerun recording stream: a viewer it spawns, a server it connects to, or a .rrd file."""

    def __init__(self, recording=None, spawn: bool = False, save_path: str | None = None,
                 connect_url: str | None = None, application_id: str = "slam_prior"):
        rr = _rerun()
        self._rr = rr
        if recording is None:
            recording = rr.RecordingStream(application_id)
            if save_path is not None:  # streamed as it is logged, so an interrupted run keeps its recording
                Path(save_path).parent.mkdir(parents=True, exist_ok=True)
                recording.save(str(save_path))
            elif connect_url is not None:
                recording.connect_grpc(connect_url)
            elif spawn:
                recording.spawn()
        self.stream = recording
        self.stream.log("world", rr.ViewCoordinates.RDF, static=True)
        self.stream.log("ground", rr.AnnotationContext([(0, "not road", (0, 0, 0)), (1, "road", (255, 0, 255))]),
                        static=True)

    def _time(self, frame: Frame) -> None:
        self.stream.set_time("frame", sequence=int(frame.index))
        self.stream.set_time("time", duration=float(frame.timestamp))

    def _pinhole(self, intrinsics: Pinhole):
        return self._rr.Pinhole(image_from_camera=intrinsics.K, resolution=[intrinsics.width, intrinsics.height],
                                camera_xyz=self._rr.ViewCoordinates.RDF)

    def log_frame(self, frame: Frame, prediction: DepthPrediction | None = None) -> None:
        rr = self._rr
        self._time(frame)
        self.stream.log("world/camera/image", self._pinhole(frame.intrinsics))
        self.stream.log("world/camera/image/rgb", rr.Image(frame.rgb).compress(jpeg_quality=90))
        if prediction is not None:
            depth_mm = np.clip(np.nan_to_num(prediction.depth) * 1000.0, 0, 65535).astype(np.uint16)
            self.stream.log("world/camera/image/prior_depth", rr.DepthImage(depth_mm, meter=1000.0))
            if prediction.normal is not None:
                self.stream.log("world/camera/image/prior_normal", rr.Image(_normal_image(prediction.normal)))

    def log_pose(self, frame: Frame, T_wc: np.ndarray, is_keyframe: bool) -> None:
        self._time(frame)
        T_wc = np.asarray(T_wc, dtype=np.float64)
        self.stream.log("world/camera", self._rr.Transform3D(translation=T_wc[:3, 3], mat3x3=T_wc[:3, :3]))
        self.stream.log("tracking/keyframe", self._rr.Scalars(float(is_keyframe)))

    def log_keyframe_depth(self, index: int, depth: np.ndarray, rgb: np.ndarray | None, intrinsics: Pinhole,
                           T_wc: np.ndarray) -> None:
        s = KEYFRAME_POINT_STRIDE
        points_c = intrinsics.unproject_depth(depth)[::s, ::s].reshape(-1, 3)
        valid = points_c[:, 2] > 0
        T_wc = np.asarray(T_wc, dtype=np.float64)
        points_w = points_c[valid] @ T_wc[:3, :3].T + T_wc[:3, 3]
        colors = None if rgb is None else rgb[::s, ::s].reshape(-1, 3)[valid]
        self.stream.log(f"world/keyframes/{index}", self._rr.Points3D(points_w, colors=colors, radii=0.02))

    def log_ground(self, index: int, road: np.ndarray) -> None:
        self.stream.log("ground/road", self._rr.SegmentationImage(np.asarray(road, dtype=np.uint8)))
        self.stream.log("ground/keyframe", self._rr.Scalars(float(index)))

    def log_loop_correction(self, before: np.ndarray, after: np.ndarray) -> None:
        rr = self._rr
        self.stream.log("world/loop/before", rr.LineStrips3D([before], colors=[(160, 160, 160)]))
        self.stream.log("world/loop/after", rr.LineStrips3D([after], colors=[(0, 200, 255)]))

    def log_trajectory(self, name: str, trajectory: Trajectory) -> None:
        self.stream.log(f"world/trajectory/{name}", self._rr.LineStrips3D([trajectory.positions]), static=True)

    def log_mesh(self, mesh) -> None:
        vertices = np.asarray(mesh.vertices)
        if len(vertices) == 0:
            return
        colors = np.asarray(mesh.vertex_colors) if mesh.has_vertex_colors() else None
        normals = np.asarray(mesh.vertex_normals) if mesh.has_vertex_normals() else None
        self.stream.log("world/map", self._rr.Mesh3D(vertex_positions=vertices,
                                                     triangle_indices=np.asarray(mesh.triangles),
                                                     vertex_colors=colors, vertex_normals=normals), static=True)

    def close(self) -> None:
        self.stream.flush()
