#!/usr/bin/env bash
# `make demo`: the main job on an embedded default.
#  1. a small scripted dataset for both ALOHA tasks (original ACT HDF5 layout), new folder
#     under data/demo/ each run;
#  2. the evaluation harness end to end with the scripted policy node as the arm: shared pose
#     suite, sim + policy as ROS 2 processes, every episode an MCAP bag under bags/, scored
#     and reported (rerunning skips finished episodes).
# The encoder-vs-no-encoder comparison on trained checkpoints (config/experiments/
# encoder_ablation_cpu.yaml) becomes the default once the model zoo is trained (issue 4).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
EPISODES="${DEMO_EPISODES:-3}"
OUT="data/demo/$(date +%Y%m%d-%H%M%S)"
start=$(date +%s)
for task in transfer_cube insertion; do
  act-sim demos --task "$task" --episodes "$EPISODES" --seed 0 --out "$OUT/$task" --config config/sim_cpu.yaml
done
echo
for task in transfer_cube insertion; do
  echo "== act-eval run config/experiments/scripted_${task}.yaml"
  act-eval run "config/experiments/scripted_${task}.yaml"
  echo
done
if [ ! -f zoo/cpu_encoder_s0/best.json ]; then
  echo "note: no trained model zoo yet, so the encoder ablation (config/experiments/encoder_ablation_cpu.yaml)"
  echo "      is not part of this demo; scripts/train_zoo.sh trains it (docs/evaluation.md)."
fi
echo "demo finished in $(( $(date +%s) - start )) s; datasets under $OUT, bags and reports under bags/"
