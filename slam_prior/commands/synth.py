"""`slam-prior synth`: render a synthetic sequence into the KITTI odometry layout (or training shards)."""

from __future__ import annotations

import argparse

from slam_prior.errors import SlamPriorError

HELP = "render a synthetic driving or indoor sequence with exact ground truth (KITTI layout)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", choices=["driving", "indoor"], default="driving", help="scene kind")
    parser.add_argument("--frames", type=int, default=100, help="number of frames (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="seed of layout, trajectory and appearance")
    parser.add_argument("--width", type=int, default=640, help="image width in pixels (default 640)")
    parser.add_argument("--height", type=int, default=192, help="image height in pixels (default 192)")
    parser.add_argument("--fx", type=float, default=None, help="focal length in pixels (default: scene's usual FOV)")
    parser.add_argument("--fps", type=float, default=None, help="frame rate (default 10 driving, 30 indoor)")
    parser.add_argument("--noise", type=float, default=None, help="sensor noise sigma in 8-bit levels (default 1)")
    parser.add_argument("--shadows", action="store_true", help="cast sun shadows (driving only; slower)")
    parser.add_argument("--laps", type=int, default=None,
                        help="driving: go round the loop this many times (its length is the path / LAPS), so "
                             "places are revisited mid-run, as on KITTI 00 (default 1)")
    parser.add_argument("--sequence-id", default="00", help="KITTI sequence name under OUT/sequences (default 00)")
    parser.add_argument("--clips", type=int, default=None,
                        help="write N training clips (npz shards with varied cameras) instead of one sequence")
    parser.add_argument("--clip-frames", type=int, default=8, help="frames per training clip (default 8)")
    parser.add_argument("--out", required=True, help="output folder")


def run(args: argparse.Namespace) -> int:
    from slam_prior.synthetic import make_sequence, write_kitti_layout, write_training_shards

    if args.clips is not None:
        index = write_training_shards(args.out, args.clips, args.clip_frames, seed=args.seed)
        print(f"wrote {args.clips} clips, index {index}")
        return 0
    if args.frames < 1:
        raise SlamPriorError(f"--frames {args.frames}: need at least one frame")
    options = {} if args.noise is None else {"noise_sigma": args.noise}
    if args.shadows:
        options["shadows"] = True
    if args.laps is not None:
        options["laps"] = args.laps
    sequence = make_sequence(args.scene, frames=args.frames, seed=args.seed, width=args.width, height=args.height,
                             fx=args.fx, fps=args.fps, **options)
    print(sequence.describe())
    folder = write_kitti_layout(sequence, args.out, sequence_id=args.sequence_id)
    print(f"wrote {folder} (open with: slam-prior run {folder} --dataset kitti_odometry)")
    return 0
