"""Arrays kept on disk by frame index during a run: one .npz file a frame in a temporary folder, so that a
KITTI-length run's per-keyframe maps are not held in memory; the folder is removed by `close`."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np


class NpzFolder:
    """Named arrays by frame index (`indices`: those stored), in a temporary folder named with `prefix`."""

    def __init__(self, prefix: str) -> None:
        self._folder = tempfile.TemporaryDirectory(prefix=prefix)
        self.indices: set[int] = set()

    @property
    def path(self) -> Path:
        """The folder (gone after `close`)."""
        return Path(self._folder.name)

    def save(self, frame_index: int, **arrays: np.ndarray) -> None:
        np.savez(self._path(frame_index), **arrays)
        self.indices.add(int(frame_index))

    def load(self, frame_index: int) -> dict[str, np.ndarray]:
        with np.load(self._path(frame_index)) as data:
            return {name: data[name] for name in data.files}

    def close(self) -> None:
        self._folder.cleanup()
        self.indices.clear()

    def _path(self, frame_index: int) -> Path:
        return self.path / f"{int(frame_index)}.npz"
