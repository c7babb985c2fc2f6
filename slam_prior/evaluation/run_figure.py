"""A picture of a run: the map seen from above with the ground truth and the estimate, the two paths side
by side, and the map in perspective.

Everything is drawn in the frame of the first camera that has ground truth, as the evaluation scores it (a
monocular run after its Sim3 fit), turned so that "up" is the mean of the ground-truth cameras' up axes (−y in
the OpenCV frame): the first camera's own −y for a level drive (KITTI, the synthetic drive), a better guess than
it for a hand-held camera that rolls and pitches.
The point cloud is projected with numpy and drawn by matplotlib's Agg canvas: no display, no OpenGL.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from slam_prior.evaluation.plots import _figure, _save
from slam_prior.types import Trajectory

MAX_POINTS = 40_000  # drawn points per panel: enough for a map, small enough for a PNG of < 300 KB


@dataclass
class RunView:
    """What the figure shows, in metres, in the frame of the first ground-truth camera."""

    gt: Trajectory
    est: Trajectory  # aligned as the run was scored, pose for pose with `gt`
    points: np.ndarray  # (N, 3) map points (the mesh's vertices when there is a mesh)
    colours: np.ndarray  # (N, 3) RGB in [0, 1]
    title: str = ""
    triangles: np.ndarray | None = None  # (M, 3) vertex indices of the map mesh, if drawn as a surface


def subsample(view: RunView, limit: int = MAX_POINTS, seed: int = 0) -> RunView:
    """At most `limit` of the map points, picked at random (seeded); a mesh is kept whole."""
    if len(view.points) <= limit or view.triangles is not None:
        return view
    keep = np.sort(np.random.default_rng(seed).choice(len(view.points), limit, replace=False))
    return replace(view, points=view.points[keep], colours=view.colours[keep])


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector `a` onto unit vector `b` (Rodrigues)."""
    axis, cos = np.cross(a, b), float(np.dot(a, b))
    if np.linalg.norm(axis) < 1e-12:
        return np.eye(3) if cos > 0 else np.diag([1.0, -1.0, -1.0])  # a = ±b; for ±y: a half turn about x
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + k + k @ k / (1.0 + cos)


def levelled(view: RunView) -> RunView:
    """The view turned so that the mean up axis of the ground-truth cameras points along −y."""
    up = (view.gt.rotations @ np.array([0.0, -1.0, 0.0])).mean(axis=0)
    if np.linalg.norm(up) < 1e-9:
        return view
    turn = np.eye(4)
    turn[:3, :3] = _rotation_between(up / np.linalg.norm(up), np.array([0.0, -1.0, 0.0]))

    def moved(trajectory: Trajectory) -> Trajectory:
        return Trajectory(trajectory.timestamps, turn[None] @ trajectory.poses, dict(trajectory.meta))

    return replace(view, gt=moved(view.gt), est=moved(view.est), points=view.points @ turn[:3, :3].T)


def _ground_plane(points: np.ndarray) -> np.ndarray:
    """(x, z, height) of camera-frame points; height = −y (up)."""
    return np.stack([points[:, 0], points[:, 2], -points[:, 1]], axis=1)


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World-to-camera rotation (rows: camera x, y, z in the OpenCV frame) looking from `eye` at `target`,
    with the world's up (−y) up in the image."""
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, np.array([0.0, -1.0, 0.0]))
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward])


def perspective(points: np.ndarray, eye: np.ndarray, target: np.ndarray, focal: float = 1.0):
    """(u, v, depth) of `points` seen from `eye` looking at `target`, for points in front of the eye."""
    camera = (points - eye) @ _look_at(eye, target).T
    depth = camera[:, 2]
    safe = np.where(depth > 1e-6, depth, np.nan)
    return focal * camera[:, 0] / safe, focal * camera[:, 1] / safe, depth


def viewpoint(view: RunView) -> tuple[np.ndarray, np.ndarray]:
    """A camera behind the start and above it, looking at the middle of the map."""
    target = np.median(view.points, axis=0) if len(view.points) else view.gt.positions.mean(axis=0)
    spread = np.ptp(np.concatenate([view.points, view.gt.positions])[:, [0, 2]], axis=0).max()
    start = view.gt.positions[0]
    heading = target - start
    heading[1] = 0.0
    norm = np.linalg.norm(heading)
    heading = heading / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])
    eye = start - 0.3 * spread * heading + np.array([0.0, -0.25 * spread, 0.0])
    return eye, target


def _paths(ax, gt: np.ndarray, est: np.ndarray, start: bool = True) -> None:
    ax.plot(gt[:, 0], gt[:, 1], "-", color="black", lw=2.0, label="ground truth")
    ax.plot(est[:, 0], est[:, 1], "-", color="#e4002b", lw=1.4, label="estimate")
    if start:
        ax.plot(gt[:1, 0], gt[:1, 1], "s", color="black", ms=5, label="start")


def shaded_face_colours(view: RunView) -> np.ndarray:
    """Each triangle's mean vertex colour, darkened where the surface turns away from a light above."""
    corners = view.points[view.triangles]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    light = np.array([0.3, -1.0, -0.4]) / np.linalg.norm([0.3, -1.0, -0.4])
    shade = 0.45 + 0.55 * np.abs(normals @ light)
    return np.clip(view.colours[view.triangles].mean(axis=1) * shade[:, None], 0.0, 1.0)


def draw_surface(ax, view: RunView, uv: np.ndarray, distance: np.ndarray, size: float | np.ndarray = 0.6) -> None:
    """The map at image coordinates `uv` (N, 2) of its points, the farthest (`distance`) drawn first: the
    mesh's triangles where there is one, else the points."""
    from matplotlib.collections import PolyCollection

    if view.triangles is None:
        order = np.argsort(-distance)
        sizes = size[order] if np.ndim(size) else size
        ax.scatter(uv[order, 0], uv[order, 1], c=view.colours[order], s=sizes, marker=".", linewidths=0,
                   rasterized=True)
        return
    faces = view.triangles[np.isfinite(uv[view.triangles]).all(axis=(1, 2))]
    order = np.argsort(-distance[faces].mean(axis=1))
    colours = shaded_face_colours(replace(view, triangles=faces))[order]
    polygons = PolyCollection(uv[faces[order]], facecolors=colours, edgecolors=colours, linewidths=0.2,
                              rasterized=True)
    ax.add_collection(polygons)
    ax.autoscale_view()


def draw_top_view(ax, view: RunView) -> None:
    top = _ground_plane(view.points)
    draw_surface(ax, view, top[:, :2], -top[:, 2])  # the highest surface is nearest a viewer above
    _paths(ax, _ground_plane(view.gt.positions), _ground_plane(view.est.positions))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (right) [m]")
    ax.set_ylabel("z (forward) [m]")
    ax.set_title("map from above")


def draw_paths(ax, view: RunView) -> None:
    _paths(ax, _ground_plane(view.gt.positions), _ground_plane(view.est.positions))
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x (right) [m]")
    ax.set_ylabel("z (forward) [m]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title("camera path, from above")


def draw_perspective(ax, view: RunView) -> None:
    eye, target = viewpoint(view)
    u, v, depth = perspective(view.points, eye, target)
    outside = ~np.isfinite(u) | (np.abs(u) > 1.5) | (np.abs(v) > 1.0)
    uv = np.stack([u, -v], axis=1)
    uv[outside] = np.nan
    near = np.nanmedian(np.where(outside, np.nan, depth)) if (~outside).any() else 1.0
    draw_surface(ax, view, uv, np.where(outside, np.inf, depth),
                 size=np.clip(2.5 * near / np.maximum(depth, 1e-6), 0.3, 6.0))
    for trajectory, colour, width in ((view.gt, "black", 2.0), (view.est, "#e4002b", 1.4)):
        pu, pv, _ = perspective(trajectory.positions, eye, target)
        ax.plot(pu, -pv, "-", color=colour, lw=width)
    ax.set_aspect("equal")
    ax.set_axis_off()
    ax.set_title("map in perspective")


def draw_run_figure(view: RunView, path, dpi: int = 100):
    """Write the three panels (map from above, camera paths, map in perspective) as a PNG at `path`."""
    view = levelled(subsample(view))
    figure = _figure(15, 5)
    figure.set_dpi(dpi)
    for i, draw in enumerate((draw_top_view, draw_paths, draw_perspective), start=1):
        draw(figure.add_subplot(1, 3, i), view)
    if view.title:
        figure.suptitle(view.title)
    figure.tight_layout()
    return _save(figure, path)
