#!/usr/bin/env bash
# `make demo`: the main job on an embedded default. Until the evaluation harness lands this
# generates a small scripted dataset for both ALOHA tasks (original ACT HDF5 layout) and
# drives the sim node over ROS 2 with one recorded episode, to show the node reaches reward 4.
# Every run writes a new folder under data/demo/; nothing earlier is overwritten.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
EPISODES="${DEMO_EPISODES:-5}"
OUT="data/demo/$(date +%Y%m%d-%H%M%S)"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( 1 + $$ % 100 ))}"
start=$(date +%s)
for task in transfer_cube insertion; do
  act-sim demos --task "$task" --episodes "$EPISODES" --seed 0 --out "$OUT/$task" --config config/sim_cpu.yaml
done
echo
echo "Driving the sim node (ros2 run act_sim_node sim) with $OUT/transfer_cube/episode_0.hdf5's actions:"
python scripts/replay_through_node.py "$OUT/transfer_cube/episode_0.hdf5" --config config/sim_cpu.yaml
echo
echo "demo finished in $(( $(date +%s) - start )) s; datasets under $OUT (inspect: act-sim inspect $OUT/insertion)"
