"""The picture of a run (slam_prior/evaluation/run_figure.py, eval/plot_run_figure.py): levelling, the
perspective projection, and a figure drawn from a small run folder end to end."""

import importlib.util
import json
import sys
from pathlib import Path

import cv2
import numpy as np
import open3d as o3d
import yaml

from slam_prior.evaluation.run_figure import RunView, draw_run_figure, levelled, perspective
from slam_prior.io.trajectory import write_kitti, write_tum
from slam_prior.types import Trajectory

EVAL = Path(__file__).resolve().parents[1] / "eval"


def straight_drive(n: int, tilt: float = 0.0) -> Trajectory:
    """Cameras moving 1 m a frame along z, all rolled by `tilt` radians about z."""
    c, s = np.cos(tilt), np.sin(tilt)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    poses[:, 2, 3] = np.arange(n, dtype=float)
    return Trajectory(np.arange(n) * 0.1, poses)


def test_levelled_turns_the_mean_camera_up_onto_minus_y():
    drive = straight_drive(5, tilt=0.3)
    view = levelled(RunView(drive, drive, np.zeros((1, 3)), np.zeros((1, 3))))
    up = (view.gt.rotations @ np.array([0.0, -1.0, 0.0])).mean(axis=0)
    np.testing.assert_allclose(up, [0.0, -1.0, 0.0], atol=1e-9)


def test_perspective_puts_the_target_at_the_centre_and_up_upwards():
    eye, target = np.array([0.0, -5.0, -10.0]), np.zeros(3)
    u, v, depth = perspective(np.array([[0.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), eye, target)
    np.testing.assert_allclose([u[0], v[0]], [0.0, 0.0], atol=1e-12)
    assert depth[0] > 0 and v[1] < 0  # a point above the target is higher in the image (v down)


def test_draw_run_figure_writes_a_small_png(tmp_path):
    drive = straight_drive(20)
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(-5, 5, 5000), rng.uniform(-2, 1.5, 5000), rng.uniform(0, 20, 5000)])
    view = RunView(drive, drive, points, rng.uniform(0, 1, (5000, 3)), "test")
    path = draw_run_figure(view, tmp_path / "figure.png", dpi=50)
    image = cv2.imread(str(path))
    assert image is not None and image.shape[1] > image.shape[0] > 100
    assert path.stat().st_size < 300_000


def load_script(name: str):
    spec = importlib.util.spec_from_file_location(name, EVAL / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def fake_run(tmp_path: Path) -> Path:
    """An image folder with ground-truth poses and a run folder of it: trajectory, metrics, config and a mesh."""
    images, run = tmp_path / "images", tmp_path / "run"
    images.mkdir()
    run.mkdir()
    drive = straight_drive(4)
    for i in range(len(drive)):
        cv2.imwrite(str(images / f"{i:06d}.png"), np.full((24, 32, 3), 40 * i, np.uint8))
    write_kitti(images / "poses.txt", drive)
    write_tum(run / "trajectory_tum.txt", Trajectory(np.arange(4) * 0.1, drive.poses))
    (run / "metrics.json").write_text(json.dumps({"trajectory": {"align": "none", "ate_rmse": 0.0, "t_rel": None}}))
    dataset = {"path": str(images), "dataset": "folder", "fx": 30.0, "start": 0, "stride": 1}
    (run / "config.yaml").write_text(yaml.safe_dump({"prior": "gt", "dataset": dataset}))
    mesh = o3d.geometry.TriangleMesh.create_box(4.0, 1.0, 4.0).translate((-2.0, 0.5, 1.0))
    mesh.vertex_colors = o3d.utility.Vector3dVector(np.full((len(mesh.vertices), 3), 0.5))
    o3d.io.write_triangle_mesh(str(run / "map_mesh.ply"), mesh)
    return run


def test_plot_run_figure_draws_a_run_folder(tmp_path):
    script = load_script("plot_run_figure")
    run = fake_run(tmp_path)
    view = script.load_run(run)
    np.testing.assert_allclose(view.gt.positions, straight_drive(4).positions, atol=1e-9)
    assert view.triangles is not None and len(view.points) == 8
    assert script.main([str(run), "--out", str(tmp_path / "figure.png"), "--dpi", "40"]) == 0
    assert (tmp_path / "figure.png").stat().st_size > 1000
