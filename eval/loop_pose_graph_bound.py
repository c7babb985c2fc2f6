"""What a pose graph can make of one loop at best: the estimate of a run without loop closure, one loop edge between
two frames measured exactly (their true relative pose), odometry edges from the estimate (frames 1 and 2 apart)
with their information varied, solved by slam.pose_graph with the frames up to the loop's old end held. Prints the
unaligned ATE (both trajectories from the first frame's true pose) before and after, per weighting.

    .venv/bin/python eval/loop_pose_graph_bound.py --est runs/lc_4541_77_no-loop-closure/trajectory_kitti.txt \
        --gt runs/loop_4541_77/poses/00.txt --loop 0 4536
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from slam_prior.geometry import lie
from slam_prior.io.trajectory import read_kitti
from slam_prior.slam.pose_graph import RelativePoses, optimise_pose_graph, relative_poses

WEIGHTINGS = [  # (σ translation m, σ rotation rad, per metre of the edge instead of per edge)
    (0.05, 0.005, False), (0.05, 0.0005, False), (0.05, 0.00005, False),
    (0.02, 0.0001, True), (0.01, 0.00005, True), (0.01, 0.0002, True)]


def unaligned_ate(T_wc: np.ndarray, truth: np.ndarray) -> float:
    est = np.linalg.inv(T_wc[0]) @ T_wc
    gt = np.linalg.inv(truth[0]) @ truth
    return float(np.sqrt(np.mean(np.sum((est[:, :3, 3] - gt[:, :3, 3]) ** 2, axis=1))))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--est", required=True)
    parser.add_argument("--gt", required=True)
    parser.add_argument("--loop", nargs=2, type=int, required=True, metavar=("OLD", "NEW"))
    parser.add_argument("--stride", type=int, default=2, help="every n-th frame a node")
    args = parser.parse_args(argv)
    est, truth = read_kitti(args.est).poses, read_kitti(args.gt).poses
    nodes = np.union1d(np.arange(0, len(est), args.stride), args.loop)
    old, new = (int(np.flatnonzero(nodes == f)[0]) for f in args.loop)
    poses = lie.from_matrix(torch.from_numpy(np.linalg.inv(est[nodes])))  # world-to-camera
    true_poses = lie.from_matrix(torch.from_numpy(np.linalg.inv(truth[nodes])))
    n = len(nodes)
    ii = torch.cat([torch.arange(n - step) for step in (1, 2)])
    jj = torch.cat([torch.arange(step, n) for step in (1, 2)])
    centres = est[nodes, :3, 3]
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(centres, axis=0), axis=1))])
    lengths = np.maximum(path[jj.numpy()] - path[ii.numpy()], 0.1)
    edges_ii, edges_jj = torch.cat([ii, torch.tensor([old])]), torch.cat([jj, torch.tensor([new])])
    measured = torch.cat([relative_poses(poses, ii, jj),
                          relative_poses(true_poses, torch.tensor([old]), torch.tensor([new]))])
    fixed = torch.arange(n) <= old
    print(f"before: ATE {unaligned_ate(est[nodes], truth[nodes]):.2f} m")
    for sigma_t, sigma_r, per_metre in WEIGHTINGS:
        scale = lengths if per_metre else np.ones(len(ii))
        sigmas = np.concatenate([np.outer(sigma_t * scale, np.ones(3)), np.outer(sigma_r * scale, np.ones(3))], 1)
        odometry = torch.diag_embed(torch.from_numpy(sigmas ** -2.0))
        loop = torch.diag(torch.tensor([0.05 ** -2] * 3 + [0.001 ** -2] * 3, dtype=torch.float64))[None]
        information = torch.cat([odometry, loop * (1.0 if per_metre else 10.0)])
        closed = optimise_pose_graph(poses, RelativePoses(edges_ii, edges_jj, measured, information), fixed,
                                     iterations=20)
        T_wc = lie.matrix(lie.inverse(closed)).numpy()
        print(f"σ {sigma_t} m, {sigma_r} rad {'per metre' if per_metre else 'per edge'}: "
              f"ATE {unaligned_ate(T_wc, truth[nodes]):.2f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
