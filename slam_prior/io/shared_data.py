"""Where the project's shared sample data lives (real frames, golden outputs): $SLAM_PRIOR_SHARED, else the
`shared/` folder beside the repository checkout. Tests and benchmarks read it; the library does not need it."""

from __future__ import annotations

import os
from pathlib import Path


def shared_dir() -> Path:
    override = os.environ.get("SLAM_PRIOR_SHARED")
    return Path(override) if override else Path(__file__).resolve().parents[3] / "shared"
