"""Torch's intra-op threads for the kinds of work in a run.

The tracking works on many small tensors (the window BA, reprojections at the BA resolution), where splitting an
operation over threads costs more than it gains; the depth network's convolutions and the final BA's larger
solves gain from every core (eval/results/tracking_threads.md). torch has one thread count for the whole
process, so a run switches it around each kind of work; on one thread the tracking's rounding is also the same
on any number of cores.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from typing import TypeVar

import torch

TRACKING_THREADS = 1
T = TypeVar("T")


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """torch's intra-op threads set to `n` inside the block, the count before restored after it."""
    before = torch.get_num_threads()
    if n != before:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


def on_threads(work: Callable[..., T], n: int) -> Callable[..., T]:
    """`work` run with torch on `n` threads whatever the caller's count."""

    def run(*args, **kwargs) -> T:
        with torch_threads(n):
            return work(*args, **kwargs)

    return run
