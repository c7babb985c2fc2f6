"""Loss curves of a training run: the logged loss terms and the validation AbsRel / δ1 against the step.

    .venv/bin/python eval/plot_training.py runs/tiny_synth/run/history.json --out eval/results/tiny_synth_training.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from slam_prior.train.objective import TERMS  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("history", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    history = json.loads(args.history.read_text())
    steps = [h["step"] for h in history]
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.5))
    left.plot(steps, [h["loss"] for h in history], color="black", lw=1.5, label="total")
    for term in TERMS:
        left.plot(steps, [h[term] for h in history], lw=0.8, label=term)
    left.set_xlabel("step")
    left.set_ylabel("loss (γ-weighted sum over iterations)")
    left.set_yscale("symlog", linthresh=0.1)
    left.legend(fontsize=7, ncol=2)
    left.grid(alpha=0.3)
    val = [h for h in history if "abs_rel" in h]
    right.plot([h["step"] for h in val], [h["abs_rel"] for h in val], "o-", label="val AbsRel")
    right.plot([h["step"] for h in val], [h["delta1"] for h in val], "s-", label="val δ1")
    right.set_xlabel("step")
    right.set_ylim(0, 1.05 * max([1.0] + [h["abs_rel"] for h in val]))  # AbsRel above 1 stays in view
    right.legend()
    right.grid(alpha=0.3)
    fig.suptitle(f"training run {args.history.parent}")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
