#!/usr/bin/env bash
# Train the shipped `tiny-synth` depth prior from nothing on this machine, resumably and seeded:
# render the synthetic training clips (skipped when present), then train `tiny` with CSTM_label.
# Running it again resumes the training run where it stopped.
#   scripts/train_tiny_synth.sh [WORK=runs/tiny_synth] [STEPS=8000] [CLIPS=2000]
set -euo pipefail
cd "$(dirname "$0")/.."
WORK=${1:-runs/tiny_synth}
STEPS=${2:-8000}
CLIPS=${3:-2000}
bash scripts/setup.sh
PY=.venv/bin/python
$PY -m slam_prior.cli synth --clips "$CLIPS" --clip-frames 3 --seed 1 --out "$WORK/shards"
$PY -m slam_prior.cli train --config tiny --shards "$WORK/shards" --out "$WORK/run" --steps "$STEPS" \
  --batch-size 4 --crop 168 280 --cstm label --lr 6e-4 --warmup 200 --val-clips 8 --val-every 250 \
  --log-every 20 --save-every 200 --workers 1 --seed 0
