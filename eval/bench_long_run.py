"""KITTI-length runs in bounded memory: render a long synthetic drive, run `slam-prior run` on it, record
peak RSS, the RSS of each stage, frames/s of each stage and overall, the final BA time, t_rel / r_rel and
the map size, and plot the RSS over time with the stages marked (the memory profile).

    python eval/bench_long_run.py --frames 4541 --seed 77 --priors noisy-gt none \
        --out eval/results/long_run.md

The drive is rendered once into runs/long_drive_<frames>_<seed> (about 15 frames/s). Each run is a child
process; its RSS is sampled every 0.2 s from /proc and its exact peak comes from wait4's rusage. The stages
are read from the run's log lines as they arrive.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

from slam_prior.evaluation.report import machine_description

ROOT = Path(__file__).resolve().parents[1]
STAGE_PATTERNS = {  # a fragment of the log line that starts a stage -> the stage (tracking starts at 0)
    "global BA:": "final BA + fill",
    "keyframes, tracking": "map: fuse",
    "map: mesh": "map: mesh, export, evaluation",
}


def rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def render(frames: int, seed: int) -> Path:
    data = ROOT / "runs" / f"long_drive_{frames}_{seed}"
    if not (data / "poses" / "00.txt").is_file():
        subprocess.run([sys.executable, "-m", "slam_prior.cli", "synth", "--scene", "driving", "--frames",
                        str(frames), "--seed", str(seed), "--out", str(data)], check=True)
    return data


def run_once(data: Path, prior: str, out: Path, extra: list[str]) -> dict:
    """One `slam-prior run` with its RSS samples, stage start times, exact peak RSS and metrics."""
    cmd = [sys.executable, "-m", "slam_prior.cli", "run", str(data / "sequences" / "00"), "--prior", prior,
           "--out", str(out), *extra]
    started = time.perf_counter()
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, cwd=ROOT,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    samples, stages, log_tail = [], [(0.0, "track")], []

    def read_log():
        for line in proc.stderr:
            for fragment, stage in STAGE_PATTERNS.items():
                if fragment in line:
                    stages.append((time.perf_counter() - started, stage))
            if "\r" not in line and "slam:" not in line:
                log_tail.append(line.rstrip())

    reader = threading.Thread(target=read_log, daemon=True)
    reader.start()
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        value = rss_mib(proc.pid)
        if value is not None:
            samples.append((time.perf_counter() - started, value))
        time.sleep(0.2)
    reader.join(timeout=5)
    wall = time.perf_counter() - started
    code = os.waitstatus_to_exitcode(status)
    record = {"prior": prior, "command": " ".join(cmd[1:]), "exit": code, "wall_seconds": wall,
              "peak_rss_mib": usage.ru_maxrss / 1024, "samples": samples, "stages": stages,
              "log_tail": log_tail[-15:]}
    metrics_path = out / "metrics.json"
    if metrics_path.is_file():
        record["metrics"] = json.loads(metrics_path.read_text())
    mesh = out / "map_mesh.ply"
    if mesh.is_file():
        header = mesh.read_bytes()[:400].decode("ascii", "replace")
        vertices = re.search(r"element vertex (\d+)", header)
        record["map"] = {"mesh_mib": mesh.stat().st_size / 2**20,
                         "vertices": int(vertices.group(1)) if vertices else None}
    return record


def stage_table(record: dict) -> list[tuple[str, float, float]]:
    """(stage, seconds, peak sampled RSS MiB) per stage, in order."""
    bounds = record["stages"] + [(record["wall_seconds"], "end")]
    rows = []
    for (t0, name), (t1, _) in zip(bounds[:-1], bounds[1:], strict=True):
        inside = [rss for t, rss in record["samples"] if t0 <= t <= t1]
        rows.append((name, t1 - t0, max(inside, default=float("nan"))))
    return rows


def plot(records: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(records), 1, figsize=(9, 3 * len(records)), squeeze=False)
    for ax, record in zip(axes[:, 0], records, strict=True):
        t = [s[0] for s in record["samples"]]
        ax.plot(t, [s[1] / 1024 for s in record["samples"]], color="k", lw=1)
        for start, name in record["stages"]:
            ax.axvline(start, color="tab:red", lw=0.8)
            ax.text(start, ax.get_ylim()[1] * 0.95, f" {name}", fontsize=8, va="top")
        ax.set_title(f"--prior {record['prior']}: peak {record['peak_rss_mib'] / 1024:.2f} GiB")
        ax.set_xlabel("seconds")
        ax.set_ylabel("RSS (GiB)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def machine() -> str:
    return f"{machine_description()}, Python {platform.python_version()}"


def report(records: list[dict], argv: list[str], frames: int, seed: int) -> str:
    lines = [f"# Long run: a {frames}-frame synthetic drive (seed {seed})", "",
             f"Command: `python eval/bench_long_run.py {' '.join(argv)}`", f"Machine: {machine()}", "",
             "| prior | exit | peak RSS (GiB) | keyframes | tracking fps | final BA (s) | overall fps | t_rel (%) "
             "| r_rel (deg/100 m) | ATE (m) | alignment | mesh (MiB, vertices) | wall (s) |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- | ---: |"]
    for r in records:
        m = r.get("metrics", {})
        tr, sp = m.get("trajectory", {}), m.get("speed", {})
        mesh = r.get("map")
        mesh_text = f"{mesh['mesh_mib']:.0f}, {mesh['vertices']}" if mesh else "none"

        def num(d, key, fmt):
            return format(d[key], fmt) if key in d and d[key] is not None else "–"

        lines.append(f"| {r['prior']} | {r['exit']} | {r['peak_rss_mib'] / 1024:.2f} | {num(sp, 'keyframes', 'd')} "
                     f"| {num(sp, 'tracking_fps', '.1f')} | {num(sp, 'final_ba_seconds', '.0f')} "
                     f"| {num(sp, 'overall_fps', '.1f')} | {num(tr, 't_rel', '.2f')} "
                     f"| {num(tr, 'r_rel', '.3f')} | {num(tr, 'ate_rmse', '.2f')} "
                     f"| {tr.get('align', '–')} | {mesh_text} | {r['wall_seconds']:.0f} |")
    for r in records:
        lines += ["", f"## --prior {r['prior']}: stages", "", f"`{r['command']}`", "",
                  "| stage | seconds | peak sampled RSS (GiB) |", "| --- | ---: | ---: |"]
        lines += [f"| {name} | {seconds:.0f} | {rss / 1024:.2f} |" for name, seconds, rss in stage_table(r)]
        if r["exit"] != 0:
            lines += ["", "Last log lines:", "", "```", *r["log_tail"], "```"]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=4541)
    parser.add_argument("--seed", type=int, default=77)
    parser.add_argument("--priors", nargs="+", default=["noisy-gt", "none"])
    parser.add_argument("--out", type=Path, default=ROOT / "eval" / "results" / "long_run.md")
    parser.add_argument("--run-args", default="", help="extra arguments for slam-prior run, one string")
    parser.add_argument("--tag", default="", help="suffix of the run folders (runs/long_run_FRAMES_SEED_PRIOR_TAG)")
    args = parser.parse_args()
    data = render(args.frames, args.seed)
    records = []
    for prior in args.priors:
        out = ROOT / "runs" / "_".join(filter(None, ["long_run", str(args.frames), str(args.seed), prior, args.tag]))
        records.append(run_once(data, prior, out, args.run_args.split()))
        print(json.dumps({k: v for k, v in records[-1].items() if k not in ("samples", "log_tail")}, indent=1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(report(records, sys.argv[1:], args.frames, args.seed))
    plot(records, args.out.with_suffix(".png"))
    (args.out.with_suffix(".json")).write_text(json.dumps(records) + "\n")
    print(args.out.read_text())


if __name__ == "__main__":
    main()
