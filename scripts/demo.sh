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
# The training seeds whose checkpoints exist for every arm (the zoo is trained seed by seed;
# scripts/train_zoo.sh): all of them, or a --seed selection and a note of what is missing.
seed_args=$(python - "$CONFIG" <<'PY'
import sys
from act_eval_orchestrator.core.experiment import load_experiment, seeds_with_checkpoints

cfg = load_experiment(sys.argv[1], check_files=False)
seeds = sorted({s for arm in cfg.arms for s in arm.seeds})
ready = seeds_with_checkpoints(cfg)
if not ready:
    sys.exit("demo: no training seed has all its checkpoints in zoo/ yet: run scripts/train_zoo.sh")
if ready != seeds:
    print(f"demo: note: seeds {[s for s in seeds if s not in ready]} of the zoo are not trained "
          f"yet; running seeds {ready}", file=sys.stderr)
    print(" ".join(f"--seed {s}" for s in ready))
PY
)
echo "== act-eval run $CONFIG --workers $WORKERS $seed_args"
# shellcheck disable=SC2086
act-eval run "$CONFIG" --workers "$WORKERS" $seed_args
name=$(python -c "import sys, yaml; print(yaml.safe_load(open(sys.argv[1]))['name'])" "$CONFIG")
echo
echo "audit these bags (re-simulate every episode, re-check scores and provenance):"
echo "  source env.sh && act-eval audit bags/$name $seed_args"
echo "the model zoo, its provenance and reproducing commands: zoo/README.md"
echo "demo finished in $(( $(date +%s) - start )) s"
