import numpy as np
import open3d as o3d
import pytest
import rerun as rr

from slam_prior import SlamPriorError
from slam_prior.camera import Pinhole
from slam_prior.types import DepthPrediction, Frame, Trajectory
from slam_prior.viz import NullVisualizer, make_visualizer
from slam_prior.viz.rerun_logger import RerunVisualizer

K = Pinhole(50.0, 50.0, 15.5, 11.5, 32, 24)


class SpyStream:
    """Records what the visualiser logs, in place of a rerun RecordingStream."""

    def __init__(self):
        self.logged, self.times = {}, {}

    def log(self, path, archetype, static=False):
        self.logged[path] = archetype

    def set_time(self, timeline, **value):
        self.times[timeline] = value

    def flush(self):
        self.flushed = True


def arrow_values(batch) -> np.ndarray:
    return np.asarray(batch.as_arrow_array().to_pylist(), dtype=np.float64)


def frame(index=3):
    rgb = np.zeros((24, 32, 3), np.uint8)
    rgb[..., 0] = 200
    return Frame(index=index, timestamp=0.3, rgb=rgb, intrinsics=K)


def test_rerun_logger_maps_poses_cameras_and_points():
    spy = SpyStream()
    viz = RerunVisualizer(recording=spy)
    normal = np.zeros((24, 32, 3), np.float32)
    normal[..., 2] = -1.0
    viz.log_frame(frame(), DepthPrediction(depth=np.full((24, 32), 4.0, np.float32), normal=normal))
    assert spy.times["frame"] == {"sequence": 3} and spy.times["time"] == {"duration": 0.3}
    pinhole = spy.logged["world/camera/image"]
    assert isinstance(pinhole, rr.Pinhole)
    assert isinstance(spy.logged["world/camera/image/prior_depth"], rr.DepthImage)
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    viz.log_pose(frame(), T, is_keyframe=True)
    transform = spy.logged["world/camera"]
    assert isinstance(transform, rr.Transform3D)
    np.testing.assert_allclose(arrow_values(transform.translation), [[1.0, 2.0, 3.0]])
    depth = np.full((24, 32), 2.0, np.float32)
    depth[0, 0] = 0.0
    viz.log_keyframe_depth(7, depth, frame().rgb, K, T)
    points = spy.logged["world/keyframes/7"]
    positions = arrow_values(points.positions)
    assert len(positions) == 8 * 6 - 1  # every 4th pixel, one invalid
    np.testing.assert_allclose(positions[:, 2], 5.0)  # z = 2 m in front, camera at z = 3
    road = np.zeros((3, 4), bool)
    road[2:] = True
    viz.log_ground(7, road)
    assert isinstance(spy.logged["ground/road"], rr.SegmentationImage)
    viz.log_loop_correction(np.zeros((3, 3)), np.ones((3, 3)))
    assert isinstance(spy.logged["world/loop/after"], rr.LineStrips3D)
    viz.log_trajectory("estimate", Trajectory(np.arange(3.0), np.tile(np.eye(4), (3, 1, 1))))
    assert "world/trajectory/estimate" in spy.logged
    viz.log_mesh(o3d.geometry.TriangleMesh.create_box())
    assert isinstance(spy.logged["world/map"], rr.Mesh3D)
    viz.close()
    assert spy.flushed


def test_rerun_recording_is_written_to_a_file(tmp_path):
    path = tmp_path / "new_folder" / "run.rrd"
    viz = make_visualizer(f"rerun:{path}")
    viz.log_frame(frame(0), DepthPrediction(depth=np.ones((24, 32), np.float32)))
    viz.log_pose(frame(0), np.eye(4), is_keyframe=False)
    viz.close()
    assert path.stat().st_size > 1000


def test_factory():
    assert isinstance(make_visualizer(None), NullVisualizer)
    assert isinstance(make_visualizer("none"), NullVisualizer)
    with pytest.raises(SlamPriorError, match="unknown viewer"):
        make_visualizer("matplotlib")
    NullVisualizer().log_frame(frame())  # does nothing, raises nothing
