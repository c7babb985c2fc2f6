"""The pose graph (slam/pose_graph.py): a drifted loop closed by one loop edge, against the truth; in Sim3, a loop
whose scale drifted, which SE3 cannot close."""

from __future__ import annotations

import numpy as np
import pypose
import torch

from slam_prior.geometry import lie
from slam_prior.slam.pose_graph import RelativePoses, optimise_pose_graph, relative_poses, residuals, sim3_of


def _circle(n: int, radius: float = 20.0) -> torch.Tensor:
    """World-to-camera poses of a camera driving round a circle in the x-z plane, looking along it."""
    T_wc = np.tile(np.eye(4), (n, 1, 1))
    for k, a in enumerate(np.linspace(0, 2 * np.pi, n, endpoint=False)):
        c, s = np.cos(a), np.sin(a)
        T_wc[k, :3, :3] = [[c, 0, -s], [0, 1, 0], [s, 0, c]]
        T_wc[k, :3, 3] = [radius * (1 - np.cos(a)), 0.0, radius * np.sin(a)]
    return lie.from_matrix(lie.invert_matrix(torch.from_numpy(T_wc)))


def _positions(poses: torch.Tensor) -> np.ndarray:
    return lie.matrix(lie.inverse(poses))[:, :3, 3].numpy()


def test_a_drifted_loop_is_closed_by_one_loop_edge():
    n = 60
    truth = _circle(n)
    ii, jj = torch.arange(n - 1), torch.arange(1, n)
    odometry = relative_poses(truth, ii, jj)
    torch.manual_seed(0)
    # odometry with a bias (a turn too many and a 2 % scale error) and noise: drift of metres at the end
    bias = torch.tensor([0.0, 0.0, 0.02, 0.0, 0.004, 0.0], dtype=torch.float64)
    noise = torch.randn(n - 1, 6, dtype=torch.float64) * torch.tensor([0.01] * 3 + [0.001] * 3, dtype=torch.float64)
    drifted_odometry = lie.retract(odometry, bias + noise)
    drifted = [truth[0]]
    for k in range(n - 1):
        drifted.append(lie.compose(drifted_odometry[k], drifted[-1]))
    drifted = torch.stack(drifted)
    before = np.linalg.norm(_positions(drifted) - _positions(truth), axis=1)
    assert before.max() > 3.0  # metres of drift at the end of the loop
    information = torch.diag(torch.tensor([1.0] * 3 + [100.0] * 3, dtype=torch.float64))
    loop = relative_poses(truth, torch.tensor([n - 1]), torch.tensor([0]))  # the last frame sees the first
    edges = RelativePoses(torch.cat([ii, torch.tensor([n - 1])]), torch.cat([jj, torch.tensor([0])]),
                          torch.cat([drifted_odometry, loop]),
                          torch.stack([information] * (n - 1) + [100 * information]))
    fixed = torch.zeros(n, dtype=torch.bool)
    fixed[0] = True
    closed = optimise_pose_graph(drifted, edges, fixed)
    after = np.linalg.norm(_positions(closed) - _positions(truth), axis=1)
    assert after.max() < 0.25 * before.max() and after[-1] < 0.05 * before[-1]
    torch.testing.assert_close(closed[0], drifted[0])  # the gauge
    r = residuals(closed, edges)
    assert float(r[-1].norm()) < 0.05  # the loop edge is met, the error spread over the odometry
    # without the loop edge the odometry alone is already met: nothing moves
    odometry_only = RelativePoses(ii, jj, drifted_odometry, torch.stack([information] * (n - 1)))
    torch.testing.assert_close(optimise_pose_graph(drifted, odometry_only, fixed), drifted, atol=1e-9, rtol=0)


def _sim3_positions(poses: torch.Tensor) -> np.ndarray:
    """Camera centres −(s·R)⁻¹·t of world-to-camera Sim3 poses (N, 8)."""
    M = pypose.Sim3(poses).matrix()
    return -(torch.linalg.inv(M[:, :3, :3]) @ M[:, :3, 3:])[..., 0].numpy()


def test_a_loop_with_scale_drift_is_closed_by_the_sim3_graph_and_not_by_se3():
    n = 60
    truth = _circle(n)
    ii, jj = torch.arange(n - 1), torch.arange(1, n)
    odometry = lie.matrix(relative_poses(truth, ii, jj))
    # a monocular run: each step's translation 2 % longer than the last, so the end is in units 3.2× the start's
    growth = 1.02 ** torch.arange(n - 1, dtype=torch.float64)
    odometry[:, :3, 3] *= growth[:, None]
    steps = lie.from_matrix(odometry)
    drifted = [truth[0]]
    for k in range(n - 1):
        drifted.append(lie.compose(steps[k], drifted[-1]))
    drifted = torch.stack(drifted)
    before = np.linalg.norm(_positions(drifted) - _positions(truth), axis=1)
    assert before.max() > 20.0
    # the loop as the two keyframes' depths measure it: the true relative pose, in the last keyframe's units
    units = float(growth[-1])
    loop = pypose.Sim3(sim3_of(relative_poses(truth, torch.tensor([n - 1]), torch.tensor([0])))) * pypose.Sim3(
        torch.tensor([[0, 0, 0, 0, 0, 0, 1, 1 / units]], dtype=torch.float64))
    information = torch.diag(torch.tensor([1.0] * 3 + [100.0] * 3 + [100.0], dtype=torch.float64))
    edges = RelativePoses(torch.cat([ii, torch.tensor([n - 1])]), torch.cat([jj, torch.tensor([0])]),
                          torch.cat([relative_poses(sim3_of(drifted), ii, jj), loop.tensor()]),
                          torch.stack([information] * (n - 1) + [100 * information]))
    fixed = torch.zeros(n, dtype=torch.bool)
    fixed[0] = True
    closed = optimise_pose_graph(sim3_of(drifted), edges, fixed, iterations=20)
    after = np.linalg.norm(_sim3_positions(closed) - _positions(truth), axis=1)
    assert after.max() < 0.15 * before.max()
    assert abs(float(closed[-1, 7]) / units - 1.0) < 0.05  # its scale: its own units per metre of the first
    assert float(residuals(closed, edges)[-1].norm()) < 0.05
    # the same loop in SE3 (its rotation and translation, no scale) cannot spread a scale drift
    se3_edges = RelativePoses(edges.ii, edges.jj, torch.cat([relative_poses(drifted, ii, jj),
                                                             relative_poses(truth, torch.tensor([n - 1]),
                                                                            torch.tensor([0]))]),
                              edges.information[:, :6, :6])
    se3 = optimise_pose_graph(drifted, se3_edges, fixed, iterations=20)
    assert np.linalg.norm(_positions(se3) - _positions(truth), axis=1).max() > 2 * after.max()
