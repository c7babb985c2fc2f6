"""The sparse reduced camera system: block sums, dense and sparse solves against a direct solve, and the
dense BA giving the same step through either solver."""

import torch

from slam_prior.geometry import lie
from slam_prior.slam import pose_system
from slam_prior.slam.ba import BAOptions, dense_ba
from slam_prior.slam.pose_system import PoseSystem
from tests.test_slam_ba import INTR, _world


def _random_spd_blocks(n: int, seed: int) -> torch.Tensor:
    """A block-banded SPD matrix (N, N, 6, 6): chain neighbours plus a few long-range couplings."""
    g = torch.Generator().manual_seed(seed)
    S = torch.zeros(n, n, 6, 6, dtype=torch.float64)
    for i in range(n):
        for j in (i + 1, i + 2, (i * 7 + 3) % n):
            if j < n and j != i:
                J = torch.randn(6, 12, generator=g, dtype=torch.float64)
                H = J.T @ J
                for a, ra in enumerate((i, j)):
                    for b, rb in enumerate((i, j)):
                        S[ra, rb] += H[6 * a:6 * a + 6, 6 * b:6 * b + 6]
    return S + torch.eye(6, dtype=torch.float64) * 1e-3


def _system_from(S: torch.Tensor) -> PoseSystem:
    n = S.shape[0]
    system = PoseSystem(n)
    rows, cols = torch.nonzero(S.abs().sum(dim=(2, 3)) > 0, as_tuple=True)
    half = S[rows, cols] / 2  # added in two halves: duplicates must be summed
    system.add(rows, cols, half)
    system.add(rows, cols, half)
    return system


def _direct(S, rhs, free, lm):
    m = len(free)
    A = S[free][:, free].permute(0, 2, 1, 3).reshape(6 * m, 6 * m)
    A = A + lm * torch.diag(torch.diagonal(A)) + 1e-9 * torch.eye(6 * m, dtype=torch.float64)
    dx = torch.zeros(S.shape[0], 6, dtype=torch.float64)
    dx[free] = torch.linalg.solve(A, rhs[free].reshape(-1)).reshape(-1, 6)
    return dx


def test_block_sums_are_coalesced():
    system = PoseSystem(3)
    block = torch.ones(1, 6, 6, dtype=torch.float64)
    system.add(torch.tensor([1]), torch.tensor([2]), block)
    system.add(torch.tensor([1, 0]), torch.tensor([2, 0]), torch.cat([2 * block, 5 * block]))
    rows, cols, blocks = system.blocks()
    assert rows.tolist() == [0, 1] and cols.tolist() == [0, 2]
    assert torch.equal(blocks[:, 0, 0], torch.tensor([5.0, 3.0], dtype=torch.float64))


def test_dense_and_sparse_solves_match_a_direct_solve():
    n = 90  # above DENSE_MAX_POSES when all but two are free: the sparse path
    S = _random_spd_blocks(n, seed=1)
    rhs = torch.randn(n, 6, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    for free in (torch.arange(2, n), torch.arange(2, 12)):  # sparse, then dense
        expected = _direct(S, rhs, free, lm=1e-4)
        got = _system_from(S).solve(rhs, free, lm=1e-4)
        assert torch.allclose(got, expected, rtol=1e-8, atol=1e-10)
        fixed = torch.ones(n, dtype=torch.bool)
        fixed[free] = False
        assert torch.all(got[fixed] == 0)


def test_dense_ba_takes_the_same_step_through_the_sparse_solver(monkeypatch):
    poses, disps, ii, jj, target, weight, g = _world(n=5, seed=4)
    noisy = lie.retract(poses, 0.01 * torch.randn(5, 6, generator=g, dtype=torch.float64))
    noisy[:2] = poses[:2]
    fixed = torch.tensor([True, True, False, False, False])
    options = BAOptions(iterations=3, linearise_dtype=torch.float64)  # float32 would round the two apart
    dense = dense_ba(noisy, disps, INTR, ii, jj, target, weight, fixed, options=options)
    monkeypatch.setattr(pose_system, "DENSE_MAX_POSES", 0)
    sparse = dense_ba(noisy, disps, INTR, ii, jj, target, weight, fixed, options=options)
    assert torch.allclose(dense[0], sparse[0], atol=1e-10)
    assert torch.allclose(dense[1], sparse[1], rtol=1e-9)
