"""How large the written map files are: `--map-size N|full` (no heavy imports: the command line reads it)."""

from __future__ import annotations

import argparse

DEFAULT_MAP_SIZE = 2_000_000  # triangles of map_mesh.ply and points of map_points.ply written by default: a few
# hundred MiB at most, which mesh viewers open (a 4,541-frame drive at full resolution: 1.0 GB and 0.78 GB)


FULL = 0  # a map size that keeps every triangle and point


def parse_map_size(text: str) -> int:
    """'full' -> FULL, else a count ≥ 1; argparse turns the error into a usage line."""
    if text.strip().lower() == "full":
        return FULL
    try:
        size = int(text.replace(",", "").replace("_", ""))
    except ValueError:
        size = 0
    if size < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: give a number of triangles / points (at least 1) or full")
    return size
