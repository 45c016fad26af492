#!/usr/bin/env bash
# Train the model zoo of the encoder ablation: cpu preset, with and without the CVAE encoder,
# training seeds 0-2, on 50 scripted Transfer Cube demos. Resumable: rerun after an
# interruption and each run continues from its last checkpoint. DEVICE=auto uses a GPU when there is one.
#   source env.sh && STEPS=8000 scripts/train_zoo.sh
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
STEPS="${STEPS:-8000}"
DEVICE="${DEVICE:-auto}"
DATA="${DATA:-data/transfer_cube_50}"
if [ ! -f "$DATA/manifest.json" ]; then
  act-sim demos --task transfer_cube --episodes 50 --seed 0 --out "$DATA" --config config/sim_cpu.yaml
fi
for seed in 0 1 2; do
  for variant in encoder no_encoder; do
    act-policy train --config config/policy/cpu.yaml --variant "$variant" --data "$DATA" \
      --seed "$seed" --steps "$STEPS" --out "runs/zoo/cpu_${variant}_s${seed}" --device "$DEVICE"
  done
done
