"""`slam-prior run`: open a sequence and run the pipeline on it."""

from __future__ import annotations

import argparse
from pathlib import Path

from slam_prior.commands.dataset_args import (
    DATASET_SETTINGS,
    add_dataset_arguments,
    dataset_settings,
    ground_truth_line,
    open_dataset_from_args,
)
from slam_prior.commands.prior_args import add_prior_size_argument
from slam_prior.errors import SlamPriorError
from slam_prior.map_size import DEFAULT_MAP_SIZE, parse_map_size

HELP = "run the metric-prior SLAM pipeline on an image sequence or video"


# option -> (key of a run's config.yaml, default): the command line wins, then a replayed run, then the default
RUN_OPTIONS = {"prior": ("prior", "none"), "seed": ("seed", 0), "map": ("map", True), "voxel": ("voxel_size", None),
               "map_depth": ("map_depth", "prior"), "map_size": ("map_size", DEFAULT_MAP_SIZE),
               "prefetch": ("prefetch", True), "device": ("device", "cpu"),
               "precision": ("precision", "auto"), "prior_frames": ("prior_frames", "keyframes"),
               "rolling_shutter": ("rolling_shutter", None), "prior_size": ("prior_size", None)}
# option -> SlamConfig field (None: keep the replayed or default config's value)
SLAM_OPTIONS = {"keyframe_flow": "keyframe_flow", "flow_preset": "flow_preset", "prior_alpha": "prior_alpha",
                "global_ba": "run_global_ba", "prior_confidence": "prior_confidence", "camera_height": "camera_height",
                "loop_closure": "close_loops", "vertical_lines": "vertical_lines"}
ON_OFF = argparse.BooleanOptionalAction


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_dataset_arguments(parser, path_optional=True)
    parser.add_argument("--config", metavar="CONFIG_YAML", type=Path,
                        help="replay a run: take the dataset, prior, SLAM and map settings of a run folder's "
                             "config.yaml; options given here override them")
    parser.add_argument("--out", help="output folder for the run (trajectory_kitti.txt, trajectory_tum.txt, "
                                      "config.yaml, the map's mesh and points, metrics.json and plots/ with ground "
                                      "truth); without it the sequence is only described")
    slam = parser.add_argument_group("slam")
    slam.add_argument("--prior",
                      help="depth prior: none (monocular), gt, noisy-gt (ground truth spoiled like a learned "
                           "prior), tiny-synth (the shipped network), metric3d-vit-small|large|giant2 (official "
                           "weights, downloaded once) or a checkpoint file (default: none)")
    slam.add_argument("--seed", type=int, help="seed of the noisy-gt prior (default 0)")
    slam.add_argument("--keyframe-flow", type=float, help="mean flow (px at 1/8 resolution) for a new keyframe")
    slam.add_argument("--flow-preset", choices=["ultrafast", "fast", "medium"], help="OpenCV DIS preset")
    slam.add_argument("--prior-alpha", type=float, help="weight of the depth-prior residual in the BA")
    slam.add_argument("--camera-height", type=float, metavar="METRES",
                      help="the camera's optical centre above the road it drives on (KITTI: 1.65): road planes "
                           "hold the trajectory to metric scale, also with --prior none")
    slam.add_argument("--prior-confidence", action=ON_OFF,
                      help="weight the depth prior by the network's confidence (default) or alike everywhere")
    slam.add_argument("--global-ba", action=ON_OFF, help="run the final global bundle adjustment (default on)")
    slam.add_argument("--loop-closure", action=ON_OFF,
                      help="close loops while tracking when the camera comes back to a place (default on; runs with "
                           "a metric scale only: a depth prior or --camera-height)")
    slam.add_argument("--vertical-lines", action=ON_OFF,
                      help="hold each keyframe's camera to the world's vertical seen in its image's vertical lines "
                           "(facades, poles, door frames): no pitch or roll drift along a drive (default on)")
    slam.add_argument("--prefetch", action=ON_OFF,
                      help="predict the next frames' depth in a thread while the current one is tracked (default "
                           "on), or in the tracking thread (a network predicts 4 frames per pass either way)")
    slam.add_argument("--device", help="device of the depth network: cpu (default), cuda, cuda:1, mps")
    slam.add_argument("--precision", choices=["auto", "bf16", "fp32"],
                      help="arithmetic of the depth network: auto (default: bf16 autocast on CUDA and on CPUs with "
                           "native bf16, AMX or AVX-512 bf16; fp32 elsewhere), bf16 or fp32")
    slam.add_argument("--prior-frames", choices=["keyframes", "all"],
                      help="frames the depth prior runs on: keyframes (default; the BA and the map use only "
                           "theirs) or all (ahead of the tracker, in batches; the live view then shows every "
                           "frame's depth)")
    add_prior_size_argument(slam)
    slam.add_argument("--rolling-shutter", type=float, metavar="SECONDS",
                      help="row readout time of a rolling-shutter camera (first row to last): > 0 tracks twice, "
                           "the second time on frames corrected for the rotation rates of the first; 0 for a "
                           "global shutter (default: the dataset's, e.g. 0.025 for TUM fr1, else 0)")
    output = parser.add_argument_group("map and view")
    output.add_argument("--map", action=ON_OFF, help="make the TSDF map of the keyframes (default on)")
    output.add_argument("--map-depth", choices=["prior", "multiview", "ba"],
                        help="what the map fuses: prior (the depth prior at the working resolution, corrected to "
                             "the BA depth; the default when there is a prior), multiview (the same, with a noisy "
                             "keyframe prior refined by a photometric sweep against its neighbours: more accurate "
                             "maps from a noisy prior, ~0.5 s a keyframe) or ba (the BA depth, 1/8 resolution)")
    output.add_argument("--map-size", type=parse_map_size, metavar="N|full",
                        help=f"at most N triangles in map_mesh.ply (quadric error) and N points in map_points.ply "
                             f"(default {DEFAULT_MAP_SIZE:,}; full: every one, ~1 GB each for a 5 km drive)")
    output.add_argument("--voxel", type=float, help="TSDF voxel size in metres (default: from the depths)")
    output.add_argument("--viewer", default="none",
                        help="none, rerun (spawn a viewer), rerun:FILE.rrd (save a recording) or "
                             "rerun+grpc://HOST:PORT/proxy (connect to a viewer)")


def read_run_config(path: Path) -> dict:
    """A run folder's config.yaml, checked: its `dataset` section as a mapping (older runs wrote the path)."""
    import yaml

    try:
        saved = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise SlamPriorError(f"--config {path}: cannot read the run config ({exc})") from None
    if not isinstance(saved, dict) or not isinstance(saved.get("slam"), dict):
        raise SlamPriorError(f"--config {path}: not a run config (no 'slam' section); give the config.yaml of a "
                             "run folder")
    dataset = saved.get("dataset") or {}
    saved["dataset"] = {"path": dataset} if isinstance(dataset, str) else dataset
    if not isinstance(saved["dataset"], dict):
        raise SlamPriorError(f"--config {path}: its 'dataset' section is not a mapping of dataset options")
    return saved


def resolve_options(args: argparse.Namespace):
    """Fill every option not given on the command line from the replayed run (`--config`), else its default;
    return the run's SlamConfig."""
    from slam_prior.slam import SlamConfig

    saved = read_run_config(args.config) if args.config is not None else {"dataset": {}}
    for name in DATASET_SETTINGS:
        if getattr(args, name) is None and saved["dataset"].get(name) is not None:
            value = saved["dataset"][name]
            setattr(args, name, tuple(value) if name == "dist" else value)
    for name, (key, default) in RUN_OPTIONS.items():
        if getattr(args, name) is None:
            setattr(args, name, saved.get(key, default))
    if args.prior_size is not None:  # a replayed run wrote a list
        args.prior_size = tuple(args.prior_size)
    if Path(args.prior).is_file():  # a checkpoint: recorded so that a replay finds it from anywhere
        args.prior = str(Path(args.prior).resolve())
    where = f"--config {args.config}: slam"
    config = SlamConfig() if args.config is None else SlamConfig.from_dict(saved["slam"], where)
    for name, field in SLAM_OPTIONS.items():
        if getattr(args, name) is not None:
            setattr(config, field, getattr(args, name))
    return config


def run(args: argparse.Namespace) -> int:
    config = resolve_options(args)
    if args.path is None:
        raise SlamPriorError("give the sequence PATH, or --config RUN/config.yaml to replay a run")
    dataset = open_dataset_from_args(args)
    print(dataset.describe())
    if args.out is None:
        print(ground_truth_line(dataset))
        return 0
    from slam_prior.pipeline import PipelineOptions, run_pipeline

    readout = args.rolling_shutter
    if readout is None:  # a replayed run from before the option corrected nothing
        readout = dataset.rolling_shutter_readout if args.config is None else 0.0
    if not readout >= 0:
        raise SlamPriorError(f"--rolling-shutter must be ≥ 0 seconds, got {readout}")
    options = PipelineOptions(prior=args.prior, seed=args.seed, slam=config, map=args.map,
                              voxel_size=args.voxel, viewer=args.viewer, device=args.device, precision=args.precision,
                              prior_frames=args.prior_frames, prior_size=args.prior_size,
                              prefetch=args.prefetch, map_depth=args.map_depth,
                              map_size=args.map_size, rolling_shutter=readout)
    result = run_pipeline(dataset, options, args.out,
                          extra_settings={"dataset": dataset_settings(args), "prefetch": options.prefetch,
                                          "device": options.device,
                                          "precision": options.precision, "prior_frames": options.prior_frames,
                                          "prior_size": None if args.prior_size is None else list(args.prior_size)})
    summary = result.summary
    print(f"{len(summary.trajectory)} frames, {len(summary.result.keyframe_indices)} keyframes, "
          f"tracking {summary.tracking_fps:.1f} frames/s (depth prior excluded), "
          f"tracking lost {summary.result.stats['tracking_lost']}×")
    if result.metrics is not None:
        t = result.metrics["trajectory"]
        align = "metric, no alignment" if t["align"] == "none" else f"{t['align']}-aligned, scale {t['scale']:.3f}"
        t_rel = "n/a (path < 100 m)" if t["t_rel"] is None else f"{t['t_rel']:.2f} %"
        print(f"against the ground truth ({align}): ATE {t['ate_rmse']:.3f} m, KITTI t_rel {t_rel}")
        if "reconstruction" in result.metrics:
            r = result.metrics["reconstruction"]
            print(f"map: accuracy {r['accuracy']:.3f} m, completeness {r['completeness']:.3f} m, "
                  f"F-score {r['fscore']:.3f} at {r['threshold']:.2f} m")
    print(f"wrote {summary.out_dir}")
    return 0
