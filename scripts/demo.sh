#!/usr/bin/env bash
# `make demo`: the main job on its embedded default. ACT with vs without its CVAE encoder,
# the committed model zoo (zoo/, cpu preset, paired by training seed), evaluated through the
# ROS 2 nodes (sim + policy processes in a ROS domain of their own) on a shared Transfer Cube
# pose suite; every episode an MCAP rosbag2 bag under bags/<experiment>/; then the paired
# table, report (results.md / results.json) and plot (results.png).
#   DEMO_CONFIG   experiment (default config/experiments/encoder_ablation_demo.yaml)
#   DEMO_WORKERS  sim/policy pairs run in parallel (default 2, one per core here)
# Rerunning skips the episodes already recorded; `rm -r bags/<experiment>` starts afresh.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
CONFIG="${DEMO_CONFIG:-config/experiments/encoder_ablation_demo.yaml}"
WORKERS="${DEMO_WORKERS:-2}"
start=$(date +%s)
echo "== act-eval run $CONFIG --workers $WORKERS"
act-eval run "$CONFIG" --workers "$WORKERS"
name=$(python -c "import sys, yaml; print(yaml.safe_load(open(sys.argv[1]))['name'])" "$CONFIG")
echo
echo "audit these bags (re-simulate every episode, re-check scores and provenance):"
echo "  source env.sh && act-eval audit bags/$name"
echo "the model zoo, its provenance and reproducing commands: zoo/README.md"
echo "demo finished in $(( $(date +%s) - start )) s"
