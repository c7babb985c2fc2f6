"""`slam-prior droid`: DROID-SLAM's RGB-D mode on our metric depth prior ("Droid + Ours"; CUDA)."""

from __future__ import annotations

import argparse

from slam_prior.commands.dataset_args import add_dataset_arguments, dataset_settings, open_dataset_from_args

HELP = "track with DROID-SLAM (needs DROID-SLAM and a CUDA GPU) in RGB-D mode on the metric depth prior"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_dataset_arguments(parser)
    parser.add_argument("--out", required=True, help="output folder: trajectory_kitti.txt, trajectory_tum.txt, "
                                                     "config.yaml and, with ground truth, metrics.json")
    parser.add_argument("--weights", required=True, help="DROID-SLAM's network weights (droid.pth)")
    parser.add_argument("--prior", default="tiny-synth",
                        help="metric depth for DROID's depth input: gt, noisy-gt, tiny-synth, "
                             "metric3d-vit-small|large|giant2 or a checkpoint (default: tiny-synth)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the noisy-gt prior")
    parser.add_argument("--device", default="cuda", help="device of the depth network (default: cuda)")


def run(args: argparse.Namespace) -> int:
    from slam_prior.errors import SlamPriorError
    from slam_prior.evaluation.odometry import evaluate_odometry
    from slam_prior.evaluation.report import odometry_summary, write_json
    from slam_prior.evaluation.trajectory import alignment_for_prior
    from slam_prior.pipeline import ground_truth_at, write_run
    from slam_prior.priors import make_prior
    from third_party_adapters import droid_bridge

    droid_bridge.require()  # fail before the dataset and the prior are loaded
    if args.prior == "none":
        raise SlamPriorError("--prior none: DROID's RGB-D mode needs depth; run DROID-SLAM itself for monocular")
    dataset = open_dataset_from_args(args)
    print(dataset.describe())
    prior = make_prior(args.prior, seed=args.seed, device=args.device)
    gt_poses = []

    def predict(frame):  # called once per frame, in order: the ground truth is noted on the way
        gt_poses.append(frame.gt_pose)
        return prior(frame)

    trajectory = droid_bridge.run_droid_rgbd(dataset, predict, args.weights)
    out = write_run(args.out, trajectory, {"tracker": "DROID-SLAM RGB-D", "prior": args.prior, "seed": args.seed,
                                           "frames": len(trajectory), "dataset": dataset_settings(args)})
    ground_truth, gt_frames = ground_truth_at(trajectory, gt_poses)
    if ground_truth is not None:
        estimate = trajectory.at(gt_frames).relative_to_first()
        summary = odometry_summary(evaluate_odometry(ground_truth, estimate, alignment_for_prior(args.prior)))
        write_json(out / "metrics.json", {"trajectory": summary})
        print(f"against the ground truth (metric, no alignment): ATE {summary['ate_rmse']:.3f} m")
    print(f"wrote {out}")
    return 0
