"""`slam-prior run`: open a sequence and run the pipeline on it."""

from __future__ import annotations

import argparse
from pathlib import Path

from slam_prior.commands.dataset_args import (
    DATASET_SETTINGS,
    add_dataset_arguments,
    dataset_settings,
    open_dataset_from_args,
)
from slam_prior.errors import SlamPriorError

HELP = "run the metric-prior SLAM pipeline on an image sequence or video"


# config.yaml key -> (argument, whether the argument is the key's negation)
RUN_SETTINGS = {"prior": ("prior", False), "seed": ("seed", False), "map": ("no_map", True),
                "voxel_size": ("voxel", False), "map_depth": ("map_depth", False),
                "mesh_triangles": ("mesh_triangles", False), "prefetch": ("no_prefetch", True),
                "device": ("device", False)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_dataset_arguments(parser, path_optional=True)
    parser.add_argument("--config", metavar="CONFIG_YAML", type=Path,
                        help="replay a run: take the dataset, prior, SLAM and map settings of a run folder's "
                             "config.yaml; options given here override them")
    parser.add_argument("--out", help="output folder for the run (trajectory_kitti.txt, trajectory_tum.txt, "
                                      "config.yaml); without it the sequence is only described")
    slam = parser.add_argument_group("slam")
    slam.add_argument("--prior", default="none",
                      help="depth prior: none (monocular), gt, noisy-gt (ground truth spoiled like a learned "
                           "prior), tiny-synth (the shipped network), metric3d-vit-small|large|giant2 (official "
                           "weights, downloaded once) or a checkpoint file (default: none)")
    slam.add_argument("--seed", type=int, default=0, help="seed of the noisy-gt prior")
    slam.add_argument("--keyframe-flow", type=float, help="mean flow (px at 1/8 resolution) for a new keyframe")
    slam.add_argument("--flow-preset", choices=["ultrafast", "fast", "medium"], help="OpenCV DIS preset")
    slam.add_argument("--prior-alpha", type=float, help="weight of the depth-prior residual in the BA")
    slam.add_argument("--no-prior-confidence", action="store_true",
                      help="weight the depth prior alike everywhere instead of by the network's confidence")
    slam.add_argument("--no-global-ba", action="store_true", help="skip the final global bundle adjustment")
    slam.add_argument("--no-prefetch", action="store_true",
                      help="predict each frame's depth when it is tracked, not one frame ahead in a thread")
    slam.add_argument("--device", default="cpu", help="device of the depth network: cpu, cuda, cuda:1, mps")
    output = parser.add_argument_group("map and view")
    output.add_argument("--no-map", action="store_true", help="skip the TSDF map of the keyframes")
    output.add_argument("--map-depth", choices=["prior", "ba"], default="prior",
                        help="what the map fuses: prior (the depth prior at the working resolution, corrected to "
                             "the BA depth; the default when there is a prior) or ba (the BA depth, 1/8 resolution)")
    output.add_argument("--mesh-triangles", type=int, metavar="N",
                        help="decimate map_mesh.ply to at most N triangles (quadric error); map_points.ply keeps all")
    output.add_argument("--voxel", type=float, help="TSDF voxel size in metres (default: from the depths)")
    output.add_argument("--viewer", default="none",
                        help="none, rerun (spawn a viewer), rerun:FILE.rrd (save a recording) or "
                             "rerun+grpc://HOST:PORT/proxy (connect to a viewer)")


def _defaults() -> dict:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return vars(parser.parse_args([]))


def replay_settings(args: argparse.Namespace) -> dict:
    """Fill every option left at its default from the run config `args.config`; return its `slam:` section."""
    import yaml

    try:
        saved = yaml.safe_load(args.config.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise SlamPriorError(f"--config {args.config}: cannot read the run config ({exc})") from None
    if not isinstance(saved, dict) or "slam" not in saved:
        raise SlamPriorError(f"--config {args.config}: not a run config (no 'slam' section); give the "
                             "config.yaml of a run folder")
    dataset = saved.get("dataset", {})
    dataset = {"path": dataset} if isinstance(dataset, str) else dataset  # runs before the dataset section
    defaults = _defaults()
    recorded = {name: dataset[name] for name in DATASET_SETTINGS if name in dataset}
    if recorded.get("dist") is not None:
        recorded["dist"] = tuple(recorded["dist"])
    for key, (name, negated) in RUN_SETTINGS.items():
        if key in saved:
            recorded[name] = not saved[key] if negated else saved[key]
    for name, value in recorded.items():
        if getattr(args, name) == defaults[name]:
            setattr(args, name, value)
    return saved["slam"]


def slam_config(args: argparse.Namespace, saved: dict | None):
    """The run's SlamConfig: the replayed one (or the defaults) with the options given on the command line."""
    from slam_prior.slam import SlamConfig

    config = SlamConfig() if saved is None else SlamConfig.from_dict(saved, f"--config {args.config}: slam")
    for name in ("keyframe_flow", "flow_preset", "prior_alpha"):
        if getattr(args, name) is not None:
            setattr(config, name, getattr(args, name))
    if args.no_global_ba:
        config.run_global_ba = False
    if args.no_prior_confidence:
        config.prior_confidence = False
    return config


def run(args: argparse.Namespace) -> int:
    config = slam_config(args, replay_settings(args) if args.config is not None else None)
    if args.path is None:
        raise SlamPriorError("give the sequence PATH, or --config RUN/config.yaml to replay a run")
    if args.mesh_triangles is not None and args.mesh_triangles < 1:
        raise SlamPriorError(f"--mesh-triangles must be at least 1, got {args.mesh_triangles}")
    dataset = open_dataset_from_args(args)
    print(dataset.describe())
    if args.out is None:
        first = dataset[0]
        has = [name for name in ("gt_depth", "gt_normal", "gt_pose") if getattr(first, name) is not None]
        print(f"ground truth: {', '.join(has) if has else 'none'}")
        return 0
    from slam_prior.pipeline import PipelineOptions, run_pipeline

    options = PipelineOptions(prior=args.prior, seed=args.seed, slam=config, map=not args.no_map,
                              voxel_size=args.voxel, viewer=args.viewer, device=args.device,
                              prefetch=not args.no_prefetch, map_depth=args.map_depth,
                              mesh_triangles=args.mesh_triangles)
    result = run_pipeline(dataset, options, args.out,
                          extra_settings={"dataset": dataset_settings(args), "prefetch": options.prefetch,
                                          "device": options.device})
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
