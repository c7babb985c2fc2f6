"""Reports of evaluation results: a JSON summary, a text table for the terminal, markdown tables."""

from __future__ import annotations

import json
import math
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path

from slam_prior.cpu import cpu_isa
from slam_prior.evaluation.kitti import BinError, KittiResult
from slam_prior.evaluation.odometry import OdometryResult
from slam_prior.io.atomic import atomic_write_text


def _finite_or_none(value: float) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def _bins(bins: list[BinError], key: str) -> list[dict]:
    return [{key: b.value, "t_rel": b.t_rel, "r_rel": b.r_rel, "n_segments": b.n_segments} for b in bins]


def odometry_summary(result: OdometryResult) -> dict:
    """JSON-ready summary. t_rel in %, r_rel in deg/100 m, ate_rmse and rpe_trans in metres, rpe_rot in
    degrees (consecutive frames), scale the fitted alignment scale (1 unless sim3 / scale)."""
    k = result.kitti
    return {
        "t_rel": _finite_or_none(k.t_rel),
        "r_rel": _finite_or_none(k.r_rel),
        "n_segments": k.n_segments,
        "ate_rmse": result.errors.ate_rmse,
        "rpe_trans": result.errors.rpe_trans,
        "rpe_rot": result.errors.rpe_rot,
        "scale": result.alignment.scale,
        "align": result.alignment.mode,
        "n_poses": len(result.gt),
        "per_length": _bins(k.per_length, "length_m"),
        "per_speed": _bins(k.per_speed, "speed_mps"),
    }


def write_json(path: str | Path, summary: dict) -> Path:
    """Write a summary as JSON (atomically); non-finite numbers become null."""
    return atomic_write_text(path, json.dumps(summary, indent=2, allow_nan=False) + "\n")


def _fmt(value: float | None, digits: int = 4) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def format_odometry_table(summary: dict) -> str:
    """Plain-text table of a summary from `odometry_summary`, with the per-length and per-speed breakdowns."""
    rows = [
        ("t_rel [%]", _fmt(summary["t_rel"])),
        ("r_rel [deg/100m]", _fmt(summary["r_rel"])),
        ("KITTI segments", str(summary["n_segments"])),
        ("ATE RMSE [m]", _fmt(summary["ate_rmse"])),
        ("RPE trans RMSE [m/frame]", _fmt(summary["rpe_trans"])),
        ("RPE rot RMSE [deg/frame]", _fmt(summary["rpe_rot"])),
        ("alignment", summary["align"]),
        ("scale", _fmt(summary["scale"], 6)),
        ("poses", str(summary["n_poses"])),
    ]
    width = max(len(name) for name, _ in rows)
    lines = [f"{name:<{width}}  {value}" for name, value in rows]
    for bins, key, label in (("per_length", "length_m", "length [m]"), ("per_speed", "speed_mps", "speed [m/s]")):
        if summary[bins]:
            lines += ["", f"{label:>11}  {'t_rel [%]':>9}  {'r_rel [deg/100m]':>16}  {'segments':>8}"]
            lines += [
                f"{b[key]:>11.0f}  {b['t_rel']:>9.4f}  {b['r_rel']:>16.4f}  {b['n_segments']:>8d}"
                for b in summary[bins]
            ]
    return "\n".join(lines)


def kitti_markdown_table(per_sequence: dict[str, KittiResult], pooled: KittiResult) -> str:
    """Markdown table of t_rel / r_rel per sequence and their pooled mean (the devkit's average)."""
    lines = ["| sequence | t_rel [%] | r_rel [deg/100m] | segments |", "| --- | ---: | ---: | ---: |"]
    for name, r in per_sequence.items():
        lines.append(f"| {name} | {_fmt(r.t_rel, 2)} | {_fmt(r.r_rel, 2)} | {r.n_segments} |")
    lines.append(f"| mean | {_fmt(pooled.t_rel, 2)} | {_fmt(pooled.r_rel, 2)} | {pooled.n_segments} |")
    return "\n".join(lines) + "\n"


def machine_description() -> str:
    """CPU model name (from lscpu where available), its vector ISA and core count, for result files."""
    model = platform.processor() or platform.machine()
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, check=True, timeout=10).stdout
        model = next(line.split(":", 1)[1].strip() for line in lscpu.splitlines() if line.startswith("Model name"))
    except (OSError, subprocess.SubprocessError, StopIteration):
        pass
    return f"{model} ({cpu_isa()}), {os.cpu_count()} logical CPUs"


def script_command(script: str, argv: list[str] | None = None) -> str:
    """The command line a result file records, shell-quoted: `python SCRIPT ARGS`, with this process's own
    arguments when `argv` is None (a script's main called without them)."""
    return shlex.join(["python", script, *(sys.argv[1:] if argv is None else argv)])


def markdown_header(title: str, command: str) -> str:
    """Title, the exact command and the machine, as the first lines of an eval/results/*.md file."""
    return f"# {title}\n\nCommand:\n\n```\n{command}\n```\n\nMachine: {machine_description()}\n\n"


def run_comparison(runs: dict[str, dict]) -> str:
    """A terminal table of runs side by side: name → metrics.json contents (trajectory and speed)."""
    header = f"{'run':<28} {'align':>6} {'t_rel %':>8} {'r_rel °/100m':>12} {'ATE m':>7} {'scale':>6} {'frames/s':>9}"
    lines = [header, "-" * len(header)]
    for name, metrics in runs.items():
        t, speed = metrics["trajectory"], metrics.get("speed", {})
        cells = [t["align"], _number(t["t_rel"], 8, 2), _number(t["r_rel"], 12, 2), _number(t["ate_rmse"], 7, 3),
                 _number(t["scale"], 6, 3), _number(speed.get("overall_fps"), 9, 1)]
        lines.append(f"{name:<28} {cells[0]:>6} " + " ".join(cells[1:]))
    return "\n".join(lines)


def _number(value, width: int, digits: int) -> str:
    return f"{value:>{width}.{digits}f}" if value is not None else f"{'–':>{width}}"
