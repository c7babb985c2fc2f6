#!/usr/bin/env bash
# Set up if needed, then run the whole pipeline on the built-in default: a synthetic driving sequence with
# exact ground truth (rendered on first use into runs/demo/data), tracked with the shipped learned depth
# prior `tiny-synth`, mapped into a TSDF and scored against the ground truth; beside it the same drive
# tracked monocular (`--prior none`, Sim3-aligned before scoring), with tiny-synth and the camera's height
# above the road (`--camera-height`, from the drive's synthetic.json), and with
# the ground-truth depth as the prior (what a perfect prior gives), all four printed side by side.
# Extra arguments go to the `tiny-synth` run of `slam-prior run`. The table comes from eval/demo_table.py
# (`--results eval/results/demo.md` records it with the machine, as the README quotes it).
set -euo pipefail
trap 'jobs -p | xargs -r kill 2>/dev/null' EXIT  # a failed run stops the one beside it
cd "$(dirname "$0")/.."
bash scripts/setup.sh
SP=.venv/bin/slam-prior
# two runs at a time, each on half the cores: a run tracks on one thread (slam_prior/threads.py), so two fill
# two cores; more threads than cores would make the depth networks' threads fight (eval/results/demo.md)
HALF=$(( $(nproc) / 2 > 0 ? $(nproc) / 2 : 1 ))
side() { OMP_NUM_THREADS="$HALF" "$SP" "$@"; }
DATA=runs/demo/data
OUT=runs/demo/run
MONO=runs/demo/run_monocular
GT=runs/demo/run_gt_depth
HEIGHT_RUN=runs/demo/run_camera_height
SYNTH_JSON="$DATA/sequences/00/synthetic.json"
if [ ! -f "$DATA/poses/00.txt" ] || ! grep -q '"truth"' "$SYNTH_JSON"; then  # older folders lack the truth
    "$SP" synth --scene driving --frames 150 --seed 0 --out "$DATA"
fi
HEIGHT=$(.venv/bin/python -c 'import sys; from slam_prior.synthetic.kitti_writer import synthetic_camera_height as h
print(h(sys.argv[1]))' "$DATA/sequences/00")
# The comparison runs print nothing but errors. `wait -n` returns as the first of a pair ends: a failed run ends
# the script (set -e) and the trap stops the other. The main run stays in the foreground, so that Ctrl-C reaches
# it and it writes what it tracked (background jobs of a script ignore Ctrl-C).
echo "tracking the drive monocular and with the ground-truth depth, side by side"
side -q run "$DATA/sequences/00" --prior none --no-map --out "$MONO" &
side -q run "$DATA/sequences/00" --prior gt --no-map --out "$GT" &
wait -n; wait -n
# the road checks tiny-synth's depth and lowers its weight where it disagrees (docs/inputs.md, camera height)
echo "tracking the drive with tiny-synth and the camera height, and with tiny-synth alone (shown)"
side -q run "$DATA/sequences/00" --prior tiny-synth --camera-height "$HEIGHT" --no-map --out "$HEIGHT_RUN" &
side run "$DATA/sequences/00" --prior tiny-synth --out "$OUT" --viewer "rerun:$OUT/view.rrd" "$@"
wait -n
.venv/bin/python eval/demo_table.py runs/demo
echo "outputs in $OUT: trajectory_kitti.txt, trajectory_tum.txt, map_mesh.ply, metrics.json, plots/;"
echo "watch the run with: .venv/bin/rerun $OUT/view.rrd"
