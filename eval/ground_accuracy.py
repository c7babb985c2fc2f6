"""How far the road planes of slam/ground.py are from the truth, with the true relative poses (synthetic drives, and
real KITTI sequences against a given camera height).

For pairs of frames `spacing` frames apart on a synthetic drive (flat road at z = 0, so the true plane is at the
recorded camera height), the plane that `GroundTracker.fit` finds at the working resolution with the pair's true
relative pose, its height against the true camera height, with and without the photometric refinement. The
flow is seeded by the true road plane put `offset` too far below the camera (as a BA whose scale is off seeds
it): a fit that follows its seed leaves the BA's scale error where it is. A real KITTI sequence (no synthetic.json,
no ground-truth depth) is compared with `--camera-height` and seeded by a level road at that height. `--ahead 0 4 8`
adds, per pair, the height of the camera N frames on above the pair's plane (true poses): the road the plane was
fitted to lies ahead of the pair, so on a road whose slope changes it is the road a later camera stands on.

    python eval/ground_accuracy.py runs/demo/data/sequences/00 runs/heldout_400_5/sequences/00 \
        --results eval/results/ground_accuracy.md
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from slam_prior.datasets import open_dataset
from slam_prior.evaluation.report import markdown_header, script_command
from slam_prior.io.atomic import atomic_write_text
from slam_prior.slam.ground import GroundOptions, GroundPlane, GroundTracker, plane_in_other_frame, plane_seed
from slam_prior.slam.system import SlamConfig, working_camera
from slam_prior.synthetic.classes import CLASS_IDS
from slam_prior.synthetic.kitti_writer import synthetic_camera_height


def true_road_plane(frame, camera) -> tuple[np.ndarray, float]:
    """(unit normal, height) of the road in the frame's camera, fitted to its ground-truth depth on the road
    class below the principal point (1/z = (n / h)·x, exact for a flat road)."""
    road = (frame.gt_semantic == CLASS_IDS["road"]) & (frame.gt_depth > 0)
    road[: int(camera.cy) + 1] = False
    v, u = np.nonzero(road)
    rays = camera.unproject(np.stack([u, v], 1).astype(np.float64), np.ones(len(u)))
    m = np.linalg.lstsq(rays, 1.0 / frame.gt_depth[road].astype(np.float64), rcond=None)[0]
    return m / np.linalg.norm(m), 1.0 / float(np.linalg.norm(m))


def pair_heights(frames, spacing: int, options: GroundOptions, true_height: float, step: int,
                 offset: float, first: int = 0, last: int | None = None, synthetic: bool = True,
                 ahead: tuple[int, ...] = (), profile: bool = False) -> list[list[float]]:
    """Per pair (i, i + spacing), i = first, first + step, … up to `last` inclusive (None: the end): the relative
    height error h / h_true − 1 of its plane, then for each N of `ahead` the error of camera i + N's height above
    that plane (NaN: no plane, or no such frame), then with `profile` the error of camera i's height above the
    road under it as the run takes it (`GroundTracker.accept` under the true poses, slam/ground.py
    `height_under_camera`); the flow seeded by the true road plane of a `synthetic` drive's ground truth, else by
    a level road at `true_height`."""
    config = SlamConfig(camera_height=true_height)
    camera = working_camera(frames[0].intrinsics, config)
    ba_camera = camera.resize(camera.width // config.ba_stride, camera.height // config.ba_stride)
    tracker = GroundTracker(true_height, options, camera, ba_camera)
    nan_seed = np.full((ba_camera.height, ba_camera.width, 2), np.nan, np.float32)
    errors = []
    end = len(frames) - spacing if last is None else min(last + 1, len(frames) - spacing)
    for i in range(first, end, step):
        a, b = frames[i], frames[i + spacing]  # read on demand
        for k, frame in ((i, a), (i + spacing, b)):
            tracker.add_image(k, cv2.resize(frame.rgb, camera.size, interpolation=cv2.INTER_AREA))
        relative = np.linalg.inv(b.gt_pose) @ a.gt_pose  # X_b = R·X_a + t
        R, t = relative[:3, :3], relative[:3, 3]
        normal, height = true_road_plane(a, a.intrinsics) if synthetic else (np.array([0.0, 1.0, 0.0]), true_height)
        seed_plane = GroundPlane(normal, height * (1 + offset), np.zeros(1, bool), 1.0)
        seed_ab = plane_seed(seed_plane, R, t, ba_camera, nan_seed)
        seed_ba = plane_seed(plane_in_other_frame(seed_plane, R, t), R.T, -R.T @ t, ba_camera, nan_seed)
        plane = tracker.fit(tracker.features[i], tracker.features[i + spacing], R, t, seed_ab, seed_ba, None)
        row = [np.nan if plane is None else plane.height / true_height - 1]
        world_to_a = np.linalg.inv(a.gt_pose)
        for n in ahead:
            if plane is None or i + n >= len(frames):
                row.append(np.nan)
                continue
            centre = (world_to_a @ frames[i + n].gt_pose)[:3, 3]  # camera i + n in camera i
            row.append((plane.height - plane.normal @ centre) / true_height - 1)
        if profile and plane is not None and tracker.accept(i, plane, world_to_a[:3, :3], a.gt_pose[:3, 3], 0):
            tracker.place(i, world_to_a[:3, :3], a.gt_pose[:3, 3], 0)
        errors.append(row)
        tracker.features.clear()
    if profile:
        tracker.refreshed_heights()  # the first pairs, whose road no earlier pair saw, with the mount normal
        for i, row in zip(range(first, end, step), errors, strict=True):
            row.append(tracker.heights[i] / true_height - 1 if i in tracker.heights else np.nan)
    return errors


def percentiles(errors: np.ndarray) -> list[str]:
    """Median, p10 and p90 of the finite relative errors, as signed per cent; [] when none is finite."""
    finite = errors[np.isfinite(errors)]
    if not len(finite):
        return []
    return [f"{100 * v:+.1f} %" for v in (np.median(finite), *np.percentile(finite, [10, 90]))]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("drives", nargs="+", type=Path, help="sequence folders: synthetic drives or real KITTI")
    parser.add_argument("--spacings", nargs="+", type=int, default=[1, 2, 3, 4])
    parser.add_argument("--step", type=int, default=5, help="frames between the pairs' first frames")
    parser.add_argument("--offsets", nargs="+", type=float, default=[-0.1, 0.0, 0.1],
                        help="relative height errors of the seeding plane")
    parser.add_argument("--option", nargs="*", default=[], metavar="NAME=VALUE",
                        help="GroundOptions fields to change, e.g. top=0.2")
    parser.add_argument("--camera-height", type=float, help="m, for real sequences (KITTI: 1.65)")
    parser.add_argument("--frames", nargs="+", default=[":"], metavar="FIRST:LAST",
                        help="ranges of the pairs' first frames, both ends included, one table row each "
                             "(default: all)")
    parser.add_argument("--ahead", nargs="*", type=int, default=[], metavar="N",
                        help="also the height of the camera N frames on above each pair's plane")
    parser.add_argument("--profile", action="store_true",
                        help="also each camera's height above the road under it, as the runs take it")
    parser.add_argument("--results", type=Path)
    args = parser.parse_args(argv)
    text = markdown_header("Road planes against the truth (true relative poses)",
                           script_command("eval/ground_accuracy.py", argv))
    later = "".join(f" camera +{n}: median / p10 / p90 |" for n in args.ahead)
    later += " above the road under it: median / p10 / p90 |" if args.profile else ""
    columns = len(args.ahead) + args.profile
    text += ("| drive | frames | spacing (frames) | baseline m | seed h / h_true − 1 | photometric | pairs | "
             f"with a plane | median h / h_true − 1 | p10 | p90 |{later}\n"
             "| --- | --- | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: |" + " ---: |" * columns
             + "\n")
    changed = {}
    for item in args.option:
        name, value = item.split("=")
        changed[name] = type(getattr(GroundOptions(), name))(float(value) if "." in value else int(value))
    if any(r.count(":") != 1 for r in args.frames):
        parser.error("--frames: give each range as FIRST:LAST (either may be left out)")
    ranges = [(int(a or 0), int(b) if b else None) for a, b in (r.split(":") for r in args.frames)]
    for folder in args.drives:
        synthetic = (folder / "synthetic.json").is_file()
        if not synthetic and args.camera_height is None:
            parser.error(f"{folder}: not a synthetic drive: give its --camera-height")
        frames = open_dataset(folder, kind="kitti", camera=2 if synthetic else 0)  # the real heads: grey camera 0
        height = synthetic_camera_height(folder) if synthetic else args.camera_height
        poses = np.loadtxt(folder.parent.parent / "poses" / f"{folder.name}.txt").reshape(-1, 3, 4)
        for (first, last), spacing in [(r, s) for r in ranges for s in args.spacings]:
            steps = np.linalg.norm(poses[spacing:, :, 3] - poses[:-spacing, :, 3], axis=1)
            baseline = np.median(steps[first : None if last is None else last + 1 : args.step])
            for offset, photometric in [(o, p) for o in args.offsets for p in (False, True)]:
                options = GroundOptions(**{**changed, "photometric": photometric})
                rows = np.array(pair_heights(frames, spacing, options, height, args.step, offset, first, last,
                                             synthetic, tuple(args.ahead), args.profile)).reshape(-1, 1 + columns)
                e = rows[:, 0]
                ok = e[np.isfinite(e)]
                stats = percentiles(e) or ["-"] * 3
                stats += [" / ".join(percentiles(column)) or "-" for column in rows[:, 1:].T]
                span = "all" if (first, last) == (0, None) else f"{first}–{'' if last is None else last}"
                line = (f"| {folder} | {span} | {spacing} | {baseline:.2f} | {100 * offset:+.0f} % | "
                        f"{'yes' if photometric else 'no'}"
                        f" | {len(e)} | {len(ok)} | {' | '.join(stats)} |")
                print(line, flush=True)
                text += line + "\n"
    if args.results:
        atomic_write_text(args.results, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
