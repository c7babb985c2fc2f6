"""Run a sequence through the pipeline and write the run folder.

The recipe (`run_pipeline`): frame -> depth prior -> SlamSystem.track -> terminate -> trajectory files
-> TSDF map of the keyframes -> metrics against the ground truth when the dataset has it.
DIR/trajectory_kitti.txt holds one row per input frame, camera-to-first-camera; DIR/trajectory_tum.txt
the same poses with timestamps; DIR/config.yaml the settings used; DIR/map_mesh.ply and
DIR/map_points.ply the map (first camera's frame); DIR/metrics.json and DIR/plots/ the evaluation.
All written atomically; an interrupted run (Ctrl-C) still writes what it tracked.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Sequence
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d
import torch
import yaml

from slam_prior.errors import SlamPriorError
from slam_prior.evaluation.odometry import evaluate_odometry
from slam_prior.evaluation.plots import plot_ground_heights, plot_segment_errors, plot_top_view
from slam_prior.evaluation.reconstruction import Views, reconstruction_metrics
from slam_prior.evaluation.report import odometry_summary, write_json
from slam_prior.evaluation.trajectory import alignment_for_prior
from slam_prior.geometry.rolling_shutter import UnrolledFrames, angular_velocities
from slam_prior.geometry.rotation import rotation_angle_deg
from slam_prior.io.atomic import atomic_write_text
from slam_prior.io.trajectory import write_kitti, write_tum
from slam_prior.map_size import DEFAULT_MAP_SIZE, FULL
from slam_prior.mapping import TSDFMap, fuse_keyframes, write_mesh, write_point_cloud
from slam_prior.mapping.export import simplify_mesh, thin_point_cloud
from slam_prior.mapping.multiview import KeyframeSweep
from slam_prior.mapping.prior_depth import CorrectedPriorDepths, KeyframePriors
from slam_prior.prefetch import PendingPrediction, frames_with_predictions
from slam_prior.priors import Prior, make_prior
from slam_prior.progress import Progress
from slam_prior.reused_prior import PredictionStore, RecordingPrior, ReusingPrior
from slam_prior.slam import SlamConfig, SlamResult, SlamSystem
from slam_prior.threads import TRACKING_THREADS, on_threads, torch_threads
from slam_prior.types import DepthPrediction, Frame, Trajectory
from slam_prior.viz import NullVisualizer, Visualizer, make_visualizer

logger = logging.getLogger(__name__)

RECONSTRUCTION_THRESHOLD_VOXELS = 2.0  # F-score threshold, in map resolutions
PRIOR_FRAMES = ("keyframes", "all")  # the frames the depth prior runs on


@dataclass
class RunSummary:
    """What a run produced. Rates are frames per second of wall time."""

    out_dir: Path | None
    result: SlamResult
    trajectory: Trajectory  # camera-to-first-camera, one pose per input frame
    tracking_fps: float  # SlamSystem.track only (depth prior excluded)
    prior_seconds: float  # wall time tracking waited for frames and their depth prior
    terminate_seconds: float
    ground_truth: Trajectory | None = None  # of the frames with a gt_pose (at least 2), relative to the first
    # of them; loaders pair ground truth with frames by timestamp, so it may cover only some frames
    positions: dict[int, int] = dataclasses.field(default_factory=dict)  # Frame.index -> position in frames
    interrupted: bool = False
    gt_frames: np.ndarray | None = None  # positions in `trajectory` of the ground truth's poses
    keyframe_priors: KeyframePriors | None = None  # the depth prior of the keyframes (for the map)
    prior_frames: int = 0  # frames the depth prior ran on

    def keyframe_positions(self) -> np.ndarray:
        """Positions in the input sequence (and in `trajectory`) of the keyframes, in keyframe order. The map
        re-reads their images from the sequence rather than keeping them: memory stays bounded on long runs."""
        return np.array([self.positions[int(i)] for i in self.result.keyframe_indices], dtype=np.int64)

    def estimate_at_ground_truth(self) -> Trajectory:
        """The estimate at the frames with ground truth, relative to the first of them (the ground truth's
        frame): all frames when every frame has ground truth."""
        return self.trajectory.at(self.gt_frames).relative_to_first()


def config_dict(config: SlamConfig) -> dict:
    """The config as plain YAML-friendly values."""

    def plain(value):
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [plain(v) for v in value]
        if isinstance(value, bool | int | float | str) or value is None:
            return value
        return str(value)

    return plain(dataclasses.asdict(config))


def write_run(out_dir: str | Path, trajectory: Trajectory, settings: dict) -> Path:
    """Write trajectory_kitti.txt, trajectory_tum.txt and config.yaml into `out_dir`."""
    out = Path(out_dir)
    write_kitti(out / "trajectory_kitti.txt", trajectory)
    write_tum(out / "trajectory_tum.txt", trajectory)
    atomic_write_text(out / "config.yaml", yaml.safe_dump(settings, sort_keys=False))
    return out


def run_slam(
    frames: Sequence[Frame],
    prior: str | Prior | None = "none",
    config: SlamConfig | None = None,
    out_dir: str | Path | None = None,
    seed: int = 0,
    progress: bool = True,
    extra_settings: dict | None = None,
    visualizer: Visualizer | None = None,
    device: str = "cpu",
    prefetch: bool = True,
    precision: str = "auto",
    prior_frames: str = "keyframes",
    prior_size: tuple[int, int] | None = None,
) -> RunSummary:
    """Track every frame of `frames` (a sized, indexable sequence) and write the run folder if given.

    `prior`: "none", "gt", "noisy-gt", a DepthPrior checkpoint path or shipped name, or a callable
    Frame -> DepthPrediction. `seed` seeds the noisy-gt prior; `device`, `precision` (auto, bf16, fp32) and
    `prior_size` (its input H, W; None: the model's own) are those of a network prior. prior_frames:
    "keyframes" runs the prior only on the frames that become keyframes (the ones the BA and the map use),
    when the tracker asks for it; "all" on every frame, in batches ahead of the tracker (the live view then
    shows every frame's depth). prefetch: load the next frames (and, for "all", predict their depth) in a
    background thread while the current one is tracked (`prior_seconds`: the time tracking waited for frames
    and the prior, and that of on-demand predictions). A KeyboardInterrupt stops tracking; the frames
    tracked so far are finished and written, and the summary says `interrupted`.
    """
    config = config or SlamConfig()
    viz = visualizer or NullVisualizer()
    prior_name = prior if isinstance(prior, str) or prior is None else getattr(prior, "__name__", "custom")
    predict = (make_prior(prior, seed=seed, device=device, precision=precision, input_size=prior_size)
               if isinstance(prior, str) else prior)
    system = SlamSystem(config)
    prior_seconds = 0.0
    gt_poses, positions, interrupted = [], {}, False
    keyframe_priors = None
    batch = getattr(predict, "batch_size", 1)  # network priors predict several frames per forward pass
    if prior_frames not in PRIOR_FRAMES:
        raise SlamPriorError(f"prior frames {prior_frames!r}: use one of {', '.join(PRIOR_FRAMES)}")
    on_demand = prior_frames == "keyframes"
    predicted = 0
    # the tracking on one torch thread, a prediction it asks for and the final BA on the caller's count; with
    # "all" the prior runs beside the tracking in the prefetch worker, and both keep the caller's count (one setting
    # per process)
    network_threads = torch.get_num_threads()
    if on_demand and predict is not None:
        predict = on_threads(predict, network_threads)
    tracking_threads = TRACKING_THREADS if on_demand else network_threads
    stream = frames_with_predictions(frames, predict, prefetch, batch, on_demand)

    def keep_prior(frame: Frame, prediction: DepthPrediction, T_wc: np.ndarray) -> None:
        """A keyframe's prior, kept for the map; the live map grows by its depth at its tracked pose."""
        nonlocal keyframe_priors
        keyframe_priors = keyframe_priors or KeyframePriors(system.camera.size)
        keyframe_priors.put(frame.index, prediction)
        viz.log_keyframe_depth(frame.index, prediction.depth, frame.rgb, frame.intrinsics, T_wc)

    with (closing(stream),  # closing stops the worker
          torch_threads(tracking_threads),
          Progress(total=len(frames), unit="frame", desc="slam", enabled=progress) as bar):
        try:
            previous = None  # (frame, prediction as given) of the frame before
            for n, (frame, given, waited) in enumerate(stream):
                prior_seconds += waited
                system.track(frame, given)
                for _, promoted_pose in system.take_promoted():  # the frame before became a keyframe
                    before, before_prediction = previous
                    if isinstance(before_prediction, PendingPrediction):  # asked for one step late: counted now
                        prior_seconds += before_prediction.seconds
                        before_prediction = before_prediction() if before_prediction.made else None
                        predicted += before_prediction is not None
                    if before_prediction is not None:
                        keep_prior(before, before_prediction, promoted_pose)
                previous = (frame, given)
                prediction = given
                if isinstance(prediction, PendingPrediction):
                    prior_seconds += prediction.seconds
                    prediction = prediction() if prediction.made else None
                predicted += prediction is not None
                positions[frame.index] = n
                gt_poses.append(frame.gt_pose)
                pose, is_keyframe = system.live_pose()
                if is_keyframe and prediction is not None:
                    keep_prior(frame, prediction, pose)
                viz.log_frame(frame, prediction)
                viz.log_pose(frame, pose, is_keyframe)
                for index, road in system.take_new_road():
                    viz.log_ground(index, road)
                for before, after in system.take_new_loops():
                    viz.log_loop_correction(before, after)
                bar.update(1)
                bar.set_postfix_str(f"track {system.stats['frames'] / max(system.stats['track_seconds'], 1e-9):.1f} "
                                    "frames/s")
        except KeyboardInterrupt:
            if not positions:
                raise
            interrupted = True
            logger.warning("interrupted after %d of %d frames: finishing those", len(positions), len(frames))
    result = system.terminate()  # the final BA's larger solves gain from the caller's threads
    for index, road in system.take_new_road():  # the last road plane is taken by terminate()
        viz.log_ground(index, road)
    trajectory = result.trajectory.relative_to_first()
    ground_truth, gt_frames = ground_truth_at(trajectory, gt_poses)
    fps = len(positions) / max(result.stats["track_seconds"], 1e-9)
    prior_note = f", depth prior on {predicted} frames in {prior_seconds:.1f} s" if predicted else ""
    logger.info("%d frames, %d keyframes, tracking %.1f frames/s (depth prior excluded)%s, final BA %.1f s",
                len(positions), len(result.keyframe_indices), fps, prior_note, result.stats["terminate_seconds"])
    out = None
    if out_dir is not None:
        settings = {"prior": prior_name, "seed": seed, "frames": len(positions), "interrupted": interrupted,
                    "slam": config_dict(config)}
        settings.update(extra_settings or {})
        out = write_run(out_dir, trajectory, settings)
    return RunSummary(out, result, trajectory, fps, prior_seconds, result.stats["terminate_seconds"],
                      ground_truth, positions, interrupted, gt_frames, keyframe_priors, predicted)


def ground_truth_at(trajectory: Trajectory, gt_poses: Sequence[np.ndarray | None]) -> tuple[Trajectory | None,
                                                                                           np.ndarray]:
    """(ground truth relative to its first pose, or None with fewer than 2 poses; positions in `trajectory`
    of the frames that have one) from the per-frame ground-truth poses (None where a frame has none)."""
    gt_frames = np.flatnonzero([pose is not None for pose in gt_poses])
    if len(gt_frames) < 2:
        return None, gt_frames
    if len(gt_frames) < len(gt_poses):
        logger.info("ground truth at %d of %d frames: the evaluation uses those", len(gt_frames), len(gt_poses))
    return Trajectory(trajectory.timestamps[gt_frames],
                      np.stack([gt_poses[i] for i in gt_frames])).relative_to_first(), gt_frames


MAP_SOURCES = ("prior", "multiview", "ba")


def map_depths(summary: RunSummary, source: str = "prior",
               rgb_of: Callable[[int], np.ndarray] | None = None) -> Sequence[np.ndarray]:
    """The keyframe depth maps the map fuses (working resolution): source 'prior' — the depth prior of
    every keyframe corrected to the BA depth, when the run has a prior for all of them; the BA depth where
    a keyframe's prior is too noisy for that — 'multiview' — the same, but a noisy keyframe's corrected
    prior refined by a photometric sweep against its neighbours (`rgb_of(k)`: the k-th keyframe's image;
    slower: about 0.5 s a noisy keyframe on two cores) — or 'ba', the BA depth itself (always so without a
    prior, as in monocular mode)."""
    if source not in MAP_SOURCES:
        raise SlamPriorError(f"map depth source {source!r}: use one of {', '.join(MAP_SOURCES)}")
    result = summary.result
    depths = result.keyframe_depths
    priors = summary.keyframe_priors
    if source == "ba" or priors is None or not priors.covers(result.keyframe_indices):
        return depths
    refine = None
    if source == "multiview":
        if rgb_of is None:
            raise SlamPriorError("map depth 'multiview' needs the keyframe images (rgb_of)")
        refine = KeyframeSweep(rgb_of, result.keyframe_poses, result.segments, result.intrinsics)
    return CorrectedPriorDepths(priors, result.keyframe_indices, depths, refine=refine)


def min_observations(depths: Sequence[np.ndarray]) -> int:
    """Keyframes that must see a voxel for the map to keep it: one when every map is the corrected prior
    (dense, with the prior's own depth edges) or its multi-view refinement (each pixel confirmed by a
    neighbouring keyframe), else two. A BA depth map is 1/8-resolution inverse depth
    interpolated across depth edges, and where a single keyframe saw a surface it holds little more than
    that keyframe's prior: a second view rejects both. (Synthetic room, `eval/bench_map.py`: with the gt
    prior one view lifts the F-score from 0.93 to 0.98; with the BA depth of a noisy prior it lowers it
    from 0.65 to 0.61.)"""
    return 1 if isinstance(depths, CorrectedPriorDepths) and not depths.from_ba else 2


def keyframe_map(summary: RunSummary, frames: Sequence[Frame], voxel_size: float | None = None,
                 source: str = "prior") -> TSDFMap:
    """TSDF of the run's keyframes in the first camera's frame (the frame of the trajectory files), fused
    from `map_depths(summary, source)`."""
    result = summary.result
    first_inv = np.linalg.inv(result.trajectory.poses[0])
    poses = first_inv[None] @ result.keyframe_poses
    positions = summary.keyframe_positions()

    def rgb_of(k: int) -> np.ndarray:
        return frames[int(positions[k])].rgb

    depths = map_depths(summary, source, rgb_of)
    tsdf = fuse_keyframes(depths, poses, result.intrinsics, rgb_of, voxel_size=voxel_size,
                          min_observations=min_observations(depths),
                          scale_depths=depths.unrefined() if isinstance(depths, CorrectedPriorDepths) else None)
    if isinstance(depths, CorrectedPriorDepths):
        noisy = "refined by the multi-view sweep" if depths.refine is not None else "fused from the BA depth"
        logger.info("map: fused the corrected prior depth of %d keyframes; %d with a noisy prior were %s",
                    len(depths) - len(depths.noisy), len(depths.noisy), noisy)
    else:
        logger.info("map: fused the BA depth of %d keyframes", len(depths))
    return tsdf


def evaluate_run(summary: RunSummary, alignment: str, written: WrittenMap | None = None,
                 gt_mesh_path: Path | None = None, plot_dir: Path | None = None) -> dict:
    """Trajectory metrics against the ground truth after `alignment` (see `alignment_for_prior`) and, with a
    ground-truth mesh, reconstruction metrics of the aligned map; its completeness and recall are over
    the part of the true surface the keyframes saw (true keyframe poses, up to the map's range)."""
    gt = summary.ground_truth
    odometry = evaluate_odometry(gt, summary.estimate_at_ground_truth(), alignment)
    metrics = {"trajectory": odometry_summary(odometry)}
    if plot_dir is not None:
        plot_top_view(gt, odometry.est_aligned, plot_dir / "top_view.png", title="estimate vs ground truth")
        if odometry.kitti.n_segments:
            plot_segment_errors(odometry.kitti, plot_dir / "segment_errors.png")
    if written is not None and gt_mesh_path is not None and len(written.mesh.vertices):
        a = odometry.alignment
        # the mesh is in the first camera's frame, the alignment in that of the first frame with ground truth
        to_first_gt = np.linalg.inv(summary.trajectory.poses[summary.gt_frames[0]])
        vertices = np.asarray(written.mesh.vertices) @ to_first_gt[:3, :3].T + to_first_gt[:3, 3]
        # geometry only (a copy with colours and normals would double a long run's map in memory)
        aligned = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(a.scale * vertices @ a.rotation.T + a.translation), written.mesh.triangles)
        truth = o3d.io.read_triangle_mesh(str(gt_mesh_path))
        threshold = RECONSTRUCTION_THRESHOLD_VOXELS * mesh_resolution(aligned)
        views = keyframe_views(summary, written.depth_max * a.scale)  # the range in the truth's units
        logger.info("evaluation: the map against the true surface started")
        started = time.perf_counter()
        metrics["reconstruction"] = reconstruction_metrics(aligned, truth, threshold=threshold,
                                                           max_distance=10 * threshold, views=views).as_dict()
        logger.info("evaluation: the map against the true surface: %d vertices in %.1f s", len(aligned.vertices),
                    time.perf_counter() - started)
    return metrics


TRUE_LOOP_M, TRUE_LOOP_DEG = 5.0, 30.0  # a loop whose two frames are truly this close is a true one


def loop_metrics(summary: RunSummary) -> dict:
    """The run's loops (slam/loops.py) and, where the ground truth has both frames of a loop, its precision: the
    share of those loops whose frames are truly within TRUE_LOOP_M metres and TRUE_LOOP_DEG degrees."""
    loops = dict(summary.result.stats["loops"])
    gt = summary.ground_truth
    at = {int(p): n for n, p in enumerate(summary.gt_frames)} if gt is not None else {}
    true = checked = 0
    for a, b in loops["pairs"]:
        pa, pb = at.get(summary.positions[a]), at.get(summary.positions[b])
        if pa is None or pb is None:
            continue
        D = np.linalg.inv(gt.poses[pa]) @ gt.poses[pb]
        checked += 1
        true += bool(np.linalg.norm(D[:3, 3]) < TRUE_LOOP_M and rotation_angle_deg(D[:3, :3]) < TRUE_LOOP_DEG)
    loops["precision"] = true / checked if checked else None
    loops["seconds"] = summary.result.stats["loop_seconds"]  # looking for loops and closing them, while tracking
    return loops


def keyframe_views(summary: RunSummary, depth_max: float) -> Views | None:
    """The true poses of the keyframes that have ground truth (in the ground truth's frame), as the views
    that define which part of the true surface the run saw; None when no keyframe has ground truth."""
    positions = summary.keyframe_positions()
    at = np.searchsorted(summary.gt_frames, positions)
    has = (at < len(summary.gt_frames)) & (summary.gt_frames[np.minimum(at, len(summary.gt_frames) - 1)] == positions)
    if not has.any():
        return None
    return Views(summary.ground_truth.poses[at[has]], summary.result.intrinsics, depth_max)


def mesh_resolution(mesh) -> float:
    """Median edge length of a mesh: the map's resolution, metres."""
    triangles = np.asarray(mesh.triangles)
    vertices = np.asarray(mesh.vertices)
    edges = vertices[triangles[:, 0]] - vertices[triangles[:, 1]]
    return float(np.median(np.linalg.norm(edges, axis=1)))


@dataclass
class PipelineOptions:
    """Everything `slam-prior run` can set."""

    prior: str = "none"  # none | gt | noisy-gt | checkpoint path | shipped model name
    seed: int = 0  # of the noisy-gt prior
    slam: SlamConfig = dataclasses.field(default_factory=SlamConfig)
    map: bool = True  # fuse the keyframes into a TSDF and export it
    voxel_size: float | None = None  # metres; None: from the keyframe depths
    map_depth: str = "prior"  # what the map fuses: "prior" (corrected to the BA), "multiview" or "ba"; see map_depths
    map_size: int = DEFAULT_MAP_SIZE  # at most this many triangles in map_mesh.ply and points in map_points.ply
    # (map_size.FULL: every one; the metrics use the full mesh)
    viewer: str | None = None  # see slam_prior.viz.make_visualizer
    device: str = "cpu"  # of the depth network
    precision: str = "auto"  # of the depth network: auto (bf16 where the device computes it natively), bf16, fp32
    prior_frames: str = "keyframes"  # the frames the depth prior runs on: keyframes (those that use it) or all
    prior_size: tuple[int, int] | None = None  # (H, W) input of the depth network; None: the model's own
    progress: bool = True
    prefetch: bool = True  # load the next frames (with prior_frames "all": predict them) in a background thread
    rolling_shutter: float = 0.0  # s, row readout (first to last) of a rolling-shutter camera; > 0: track twice,
    # the second time on frames corrected for the first pass's rotation rates (geometry/rolling_shutter.py)


@dataclass
class WrittenMap:
    mesh: object  # open3d TriangleMesh in the first camera's frame
    depth_max: float  # m, the farthest depth fused


def write_map(summary: RunSummary, frames: Sequence[Frame], voxel_size: float | None, out: Path,
              viz: Visualizer, source: str = "prior", size: int = FULL) -> WrittenMap | None:
    """Fuse, extract and write the keyframe map (the mesh decimated to `size` triangles and the point cloud thinned
    to `size` points, unless FULL); return it, or None (with a warning) when there is nothing to fuse or Open3D
    fails: the trajectory and the metrics do not depend on the map."""
    if len(summary.result.keyframe_indices) == 0:
        logger.warning("map: the run kept no keyframe; no map written")
        return None
    logger.info("map: fusing %d keyframes started", len(summary.result.keyframe_indices))
    started = time.perf_counter()
    try:
        tsdf = keyframe_map(summary, frames, voxel_size, source)
        logger.info("map: mesh from %d blocks of %.3f m voxels in %d part(s) (%d keyframes fused, %d with "
                    "nothing in range) in %.1f s", tsdf.total_blocks, tsdf.voxel_size, tsdf.parts, tsdf.n_integrated,
                    tsdf.n_skipped, time.perf_counter() - started)
        tsdf.close_part()  # free the last TSDF part: from here on the map is its mesh
        mesh = tsdf.extract_mesh()
        if len(mesh.vertices) == 0:
            logger.warning("map: no surface was fused (no valid keyframe depth in range); no map written")
            return None
        cloud = tsdf.extract_point_cloud()
        points = cloud if size == FULL else thin_point_cloud(cloud, size, tsdf.voxel_size)
        write_point_cloud(out / "map_points.ply", points)
        exported = mesh if size == FULL else simplify_mesh(mesh, size)
        if exported is not mesh or points is not cloud:
            logger.info("map: mesh simplified from %d to %d triangles, points thinned from %d to %d (the metrics use "
                        "the full mesh; --map-size full writes every one)", len(mesh.triangles),
                        len(exported.triangles), len(cloud.points), len(points.points))
        del cloud, points
        write_mesh(out / "map_mesh.ply", exported)
    except RuntimeError as exc:  # Open3D reports its failures as RuntimeError
        logger.warning("map: Open3D failed (%s); no map written (the trajectory and metrics are)", exc)
        return None
    viz.log_mesh(mesh)
    return WrittenMap(mesh, tsdf.depth_max)


def speed_summary(summary: RunSummary) -> dict:
    """Frames, keyframes and rates of a run: tracking alone, the depth prior, the final BA and overall
    (frames / (tracking + prior + final BA) seconds), frames/s and seconds."""
    frames = len(summary.positions)
    track_seconds = frames / max(summary.tracking_fps, 1e-9)
    total = track_seconds + summary.prior_seconds + summary.terminate_seconds
    return {"frames": frames, "keyframes": len(summary.result.keyframe_indices), "prior_frames": summary.prior_frames,
            "tracking_fps": summary.tracking_fps, "prior_seconds": summary.prior_seconds,
            "final_ba_seconds": summary.terminate_seconds, "overall_fps": frames / max(total, 1e-9)}


@dataclass
class PipelineResult:
    summary: RunSummary
    mesh: object | None  # open3d TriangleMesh in the first camera's frame
    metrics: dict | None


def run_pipeline(frames: Sequence[Frame], options: PipelineOptions, out_dir: str | Path,
                 extra_settings: dict | None = None) -> PipelineResult:
    """The whole recipe on one sequence; writes the run folder `out_dir`."""
    out = Path(out_dir)
    viz = make_visualizer(options.viewer)
    summary = None
    settings = {"map": options.map, "voxel_size": options.voxel_size, "map_depth": options.map_depth,
                "map_size": options.map_size, **(extra_settings or {})}

    # the prior's own name, not that of the wrappers a rolling-shutter run puts around it
    named = {"prior": options.prior if isinstance(options.prior, str) else getattr(options.prior, "__name__", "custom")}

    def track(frames, corrected: bool, visualizer: Visualizer | None, prior=options.prior) -> RunSummary:
        return run_slam(frames, prior, options.slam, out, seed=options.seed, progress=options.progress,
                        visualizer=visualizer, device=options.device, prefetch=options.prefetch,
                        precision=options.precision, prior_frames=options.prior_frames, prior_size=options.prior_size,
                        extra_settings={**settings, **named, "rolling_shutter": options.rolling_shutter,
                                        "rolling_shutter_corrected": corrected})

    store = None
    try:
        if options.rolling_shutter > 0:
            # a first pass for the rotation rates; its (uncorrected) run folder stays if it is interrupted
            logger.info("rolling shutter (readout %.3f s): a first tracking pass for the rotation rates",
                        options.rolling_shutter)
            prior = (make_prior(options.prior, seed=options.seed, device=options.device, precision=options.precision,
                                input_size=options.prior_size)  # loaded once for both passes
                     if isinstance(options.prior, str) else options.prior)
            if prior is not None and options.prior_frames == "keyframes":  # the second pass reuses these
                store = PredictionStore(normals=options.viewer is not None)  # the view shows them
                first = track(frames, False, None, RecordingPrior(prior, store))
            else:
                first = track(frames, False, None, prior)
            if first.interrupted:
                summary = first
            else:
                if first.keyframe_priors is not None:
                    first.keyframe_priors.close()
                omegas = angular_velocities(first.trajectory)
                frames = UnrolledFrames(frames, omegas, options.rolling_shutter)
                if store is not None:
                    prior = ReusingPrior(prior, store, {index: omegas[n] for index, n in first.positions.items()},
                                         options.rolling_shutter)
                logger.info("rolling shutter: the second tracking pass, on frames corrected for those rates")
                summary = track(frames, True, viz, prior)
                # the prior's runs over both passes (a reused prediction is not a run)
                summary.prior_frames = first.prior_frames + (prior.fresh if store is not None else
                                                             summary.prior_frames)
        else:
            summary = track(frames, False, viz)
        viz.log_trajectory("estimate", summary.trajectory)
        written = (write_map(summary, frames, options.voxel_size, out, viz, options.map_depth, options.map_size)
                   if options.map else None)
        mesh = None if written is None else written.mesh
        metrics = None
        if summary.ground_truth is not None:
            viz.log_trajectory("ground_truth", summary.ground_truth)
            metrics = evaluate_run(summary, alignment_for_prior(options.prior, options.slam.camera_height),
                                   written=written,
                                   gt_mesh_path=getattr(frames, "gt_mesh_path", None), plot_dir=out / "plots")
            metrics["speed"] = speed_summary(summary)
            metrics["keyframe_parallax_px"] = summary.result.stats["keyframe_parallax"]
            if "loops" in summary.result.stats:
                metrics["loops"] = loop_metrics(summary)
            if options.slam.vertical_lines:
                stats = summary.result.stats
                metrics["vertical"] = {"keyframes_with_vertical": stats["vertical_keyframes"],
                                       "share": stats["vertical_keyframes"] / max(stats["keyframes"], 1),
                                       "seconds": stats["vertical_seconds"]}
            if "ground" in summary.result.stats:
                metrics["ground"] = summary.result.stats["ground"]
                if metrics["ground"]["heights"]:
                    plot_ground_heights(metrics["ground"], out / "plots" / "ground_height.png")
            write_json(out / "metrics.json", metrics)
    finally:
        viz.close()
        if summary is not None and summary.keyframe_priors is not None:
            summary.keyframe_priors.close()
        if store is not None:
            store.close()
    if summary.interrupted:
        raise KeyboardInterrupt
    return PipelineResult(summary, mesh, metrics)
