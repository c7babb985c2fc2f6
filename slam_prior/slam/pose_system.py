"""The reduced camera system of the dense BA: 6×6 blocks between keyframe poses, kept sparse.

After the inverse depths are eliminated, pose i is coupled only to the poses it shares an edge or a source
frame with, so N poses have O(edges) nonzero blocks. A dense 6N×6N matrix grows as N² instead (2,300
keyframes of a KITTI-length drive: 1.5 GB a copy, and the solve made several). Small systems (the sliding
window) are solved by dense Cholesky, large ones (the global BA) by a sparse LU with a fill-reducing order
(SciPy's SuperLU: no maintained PyTorch sparse solver runs on the CPU).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
import torch

DENSE_MAX_POSES = 64  # free poses up to which the system is solved densely
COALESCE_EVERY = 200_000  # pending blocks after which duplicates are summed (bounds the memory)


class PoseSystem:
    """Sum of 6×6 blocks S[i, j] over N poses (float64); `solve` the damped system for the free poses."""

    def __init__(self, n: int):
        self.n = n
        self._keys = torch.zeros(0, dtype=torch.long)  # i·N + j of each summed block
        self._blocks = torch.zeros(0, 6, 6, dtype=torch.float64)
        self._pending: list[tuple[torch.Tensor, torch.Tensor]] = []
        self._pending_count = 0

    def add(self, rows: torch.Tensor, cols: torch.Tensor, blocks: torch.Tensor) -> None:
        """S[rows[k], cols[k]] += blocks[k] for blocks (K, 6, 6)."""
        self._pending.append((rows * self.n + cols, blocks.to(torch.float64)))
        self._pending_count += len(rows)
        if self._pending_count >= COALESCE_EVERY:
            self._coalesce()

    def _coalesce(self) -> None:
        if not self._pending:
            return
        keys = torch.cat([self._keys] + [k for k, _ in self._pending])
        blocks = torch.cat([self._blocks] + [b for _, b in self._pending])
        self._keys, inverse = torch.unique(keys, return_inverse=True)
        self._blocks = torch.zeros(len(self._keys), 6, 6, dtype=torch.float64).index_add_(0, inverse, blocks)
        self._pending, self._pending_count = [], 0

    def blocks(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(rows, cols, blocks) of the nonzero blocks, each pair once."""
        self._coalesce()
        return self._keys // self.n, self._keys % self.n, self._blocks

    def solve(self, rhs: torch.Tensor, free: torch.Tensor, lm: float) -> torch.Tensor:
        """(N, 6) step: (S_ff + lm·diag(S_ff) + 1e-9·I) x_f = rhs_f for the free poses, 0 for the others."""
        dx = torch.zeros(self.n, 6, dtype=torch.float64)
        m = len(free)
        if m == 0:
            return dx
        position = torch.full((self.n,), -1, dtype=torch.long)
        position[free] = torch.arange(m)
        rows, cols, blocks = self.blocks()
        pr, pc = position[rows], position[cols]
        keep = (pr >= 0) & (pc >= 0)
        pr, pc, blocks = pr[keep], pc[keep], blocks[keep]
        b = rhs[free].reshape(-1).to(torch.float64)
        solver = _solve_dense if m <= DENSE_MAX_POSES else _solve_sparse
        dx[free] = solver(m, pr, pc, blocks, b, lm).reshape(-1, 6)
        return dx


def _solve_dense(m, pr, pc, blocks, b, lm) -> torch.Tensor:
    A = torch.zeros(m, m, 6, 6, dtype=torch.float64)
    A[pr, pc] = blocks
    A = A.permute(0, 2, 1, 3).reshape(6 * m, 6 * m)
    A = A + lm * torch.diag(torch.diagonal(A)) + 1e-9 * torch.eye(len(A), dtype=torch.float64)
    L, info = torch.linalg.cholesky_ex(A)
    if int(info) == 0:
        return torch.cholesky_solve(b[:, None], L)[:, 0]
    return torch.linalg.lstsq(A, b).solution


def _solve_sparse(m, pr, pc, blocks, b, lm) -> torch.Tensor:
    offsets = torch.arange(6)
    rows = (6 * pr[:, None, None] + offsets[None, :, None]).expand(-1, 6, 6).reshape(-1).numpy()
    cols = (6 * pc[:, None, None] + offsets[None, None, :]).expand(-1, 6, 6).reshape(-1).numpy()
    A = scipy.sparse.csc_matrix((blocks.reshape(-1).numpy(), (rows, cols)), shape=(6 * m, 6 * m))
    diagonal = A.diagonal()
    A = (A + scipy.sparse.diags(lm * diagonal + 1e-9)).tocsc()
    x = scipy.sparse.linalg.spsolve(A, b.numpy(), permc_spec="MMD_AT_PLUS_A")
    if not np.all(np.isfinite(x)):  # singular (a pose seen by nothing): damp harder instead of failing
        A = A + scipy.sparse.diags(np.full(6 * m, 1e-6 * max(float(np.abs(diagonal).mean()), 1.0)))
        x = scipy.sparse.linalg.spsolve(A.tocsc(), b.numpy(), permc_spec="MMD_AT_PLUS_A")
    return torch.from_numpy(np.asarray(x, dtype=np.float64))
