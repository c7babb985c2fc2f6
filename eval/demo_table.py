"""The table `scripts/demo.sh` prints: its four runs of the demo drive side by side (monocular, the shipped
`tiny-synth` prior, tiny-synth with the camera height, the ground-truth depth), read from their metrics.json.
With `--results` it also writes the table with the machine it ran on, as eval/results/demo.md, which the README
quotes.

    .venv/bin/python eval/demo_table.py runs/demo [--results eval/results/demo.md]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from slam_prior.evaluation.report import markdown_header, run_comparison, script_command
from slam_prior.io.atomic import atomic_write_text

RUNS = {  # the name the table prints -> the run folder under the demo folder
    "monocular (Sim3-aligned)": "run_monocular",
    "tiny-synth prior (metric)": "run",
    "tiny-synth + camera height": "run_camera_height",
    "ground-truth depth (metric)": "run_gt_depth",
}
NOTE = """The demo drive: `slam-prior synth --scene driving --frames 150 --seed 0` (synthetic, exact ground truth),
tracked by `slam-prior run` four times (see `scripts/demo.sh`; the camera height is the drive's, from its
synthetic.json; the road then sets how much the prior weighs). frames/s is the whole run (tracking, depth prior,
final BA) on the machine above; the metric rows are scored without alignment. t_rel moves under changes of
rounding (threads, CPU kind, image noise): robustness.md gives the range.
"""


def demo_table(demo_dir: str | Path) -> str:
    """The terminal table of the demo's four runs under `demo_dir`."""
    demo_dir = Path(demo_dir)
    metrics = {}
    for name, folder in RUNS.items():
        path = demo_dir / folder / "metrics.json"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: missing; run scripts/demo.sh first")
        metrics[name] = json.loads(path.read_text())
    return run_comparison(metrics)


def results_markdown(table: str, command: str) -> str:
    load = f"1-minute load average when the table was written: {os.getloadavg()[0]:.1f} (a shared machine).\n\n"
    return markdown_header("The demo's table", f"scripts/demo.sh\n{command}") + load + f"```\n{table}\n```\n\n{NOTE}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("demo", nargs="?", default="runs/demo", help="the demo's folder (default runs/demo)")
    parser.add_argument("--results", help="also write the table as a results file (e.g. eval/results/demo.md)")
    args = parser.parse_args(argv)
    try:
        table = demo_table(args.demo)
    except (OSError, KeyError, ValueError) as exc:
        print(f"demo_table: error: {exc}", file=sys.stderr)
        return 2
    print(table)
    if args.results:
        atomic_write_text(args.results, results_markdown(table, script_command("eval/demo_table.py", argv)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
