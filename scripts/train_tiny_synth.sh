#!/usr/bin/env bash
# Train the shipped `tiny-synth` depth prior from nothing on this machine, resumably and seeded, in three stages
# (slam_prior/assets/models/tiny_synth.md says why):
#   1. from scratch: 1,200 synthetic clips × 4 frames, peak learning rate 6e-4, STEPS1 steps;
#   2. fine-tuning from stage 1's weights: 2,000 other-sized clips × 3 frames, peak 2e-4, STEPS2 steps;
#   3. fine-tuning from stage 2's weights with ITERS3 refinement iterations instead of 4 (faster inference),
#      same clips, STEPS3 steps.
# Rendered clips are skipped when present; running it again resumes the stage where it stopped.
# The model to ship is WORK/fast/best_model.pth, the stage-3 weights of lowest validation AbsRel (about 2.5 h
# in all on the 2-core development CPU).
#   scripts/train_tiny_synth.sh [WORK=runs/tiny_synth] [STEPS1=2500] [STEPS2=3000] [STEPS3=3000] [ITERS3=1]
set -euo pipefail
cd "$(dirname "$0")/.."
WORK=${1:-runs/tiny_synth}
STEPS1=${2:-2500}
STEPS2=${3:-3000}
STEPS3=${4:-3000}
ITERS3=${5:-1}
bash scripts/setup.sh
PY=.venv/bin/python
COMMON=(--config tiny --batch-size 4 --crop 168 280 --cstm label --val-clips 8 --val-every 500 --log-every 20
        --save-every 200 --workers 1 --seed 0)
$PY -m slam_prior.cli synth --clips 1200 --clip-frames 4 --seed 1 --out "$WORK/shards"
$PY -m slam_prior.cli train "${COMMON[@]}" --shards "$WORK/shards" --out "$WORK/run" --steps "$STEPS1" \
  --lr 6e-4 --warmup 200
$PY -m slam_prior.cli synth --clips 2000 --clip-frames 3 --seed 1 --out "$WORK/shards_fine"
$PY -m slam_prior.cli train "${COMMON[@]}" --shards "$WORK/shards_fine" --out "$WORK/finetune" --steps "$STEPS2" \
  --lr 2e-4 --warmup 100 --init "$WORK/run/model.pth"
$PY -m slam_prior.cli train "${COMMON[@]}" --shards "$WORK/shards_fine" --out "$WORK/fast" --steps "$STEPS3" \
  --lr 2e-4 --warmup 100 --init "$WORK/finetune/model.pth" --iters "$ITERS3"
