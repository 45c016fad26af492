#!/usr/bin/env bash
# Train the model zoo of the encoder ablation and export it into zoo/: cpu preset, with and
# without the CVAE encoder, training seeds 0-2, on 50 scripted demos of TASK (Transfer Cube
# by default; TASK=insertion for the Insertion zoo, named cpu_insertion_<variant>_s<seed>).
#   source env.sh && scripts/train_zoo.sh            # all six; SEEDS="0" VARIANTS="encoder" for some
#   EXPORT="best final" TASK=insertion scripts/train_zoo.sh  # the Insertion zoo (issue 15; 10000 steps)
#   EXPORT="best final" scripts/train_zoo.sh         # also export the final weights (selection axis)
# Training runs live in runs/zoo/<name>/ (git-ignored: periodic checkpoints and the resumable
# 'last'); rerun after an interruption and each run continues from its last checkpoint
# (every 1000 steps, and step 0). A finished run's best-validation checkpoint (the original's
# policy_best.ckpt; and `final` with EXPORT) is exported once to zoo/<name>/ with bf16
# parameters, its sidecar holding the provenance and the commands below. A run whose EXPORT
# files are all in zoo/ is not trained again; one re-trained for a missing export must give
# the committed ones bit for bit, or the script stops; NEW_RUN=1 instead makes such a run (one
# trained on another kind of CPU) the zoo's: the old checkpoints' identities go to
# zoo/<name>/replaced.json (scripts/zoo_new_run.py). DEVICE=auto uses a GPU when there is one.
# bf16 autocast (config/policy/cpu.yaml) only on a CPU with native bf16 (avx512_bf16 or AMX);
# elsewhere the run trains in float32 (--set bf16_autocast=false, in its reproduce command).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
DEVICE="${DEVICE:-auto}"
TASK="${TASK:-transfer_cube}"
# Each zoo's length: 8000 for Transfer Cube (REFERENCE section 8), 10000 for Insertion (its first
# run's learning curve, docs/results/insertion_zoo.md).
case "$TASK" in
  insertion) STEPS="${STEPS:-10000}" ;;
  *) STEPS="${STEPS:-8000}" ;;
esac
DATA="${DATA:-data/${TASK}_50}"
SEEDS="${SEEDS:-0 1 2}"
VARIANTS="${VARIANTS:-encoder no_encoder}"
EXPORT="${EXPORT:-best}"
case "$TASK" in
  transfer_cube) prefix="cpu" ;;        # the names the committed zoo has had from the start
  *) prefix="cpu_${TASK}" ;;
esac
precision=()
on_cpu() { [ "$DEVICE" = "cpu" ] || { [ "$DEVICE" = "auto" ] && ! command -v nvidia-smi >/dev/null; }; }
if on_cpu && ! grep -q -w -E 'avx512_bf16|amx_bf16' /proc/cpuinfo; then
  precision=(--set bf16_autocast=false)
fi
demos_cmd=(act-sim demos --task "$TASK" --episodes 50 --seed 0 --out "$DATA"
           --config config/sim_cpu.yaml)
for seed in $SEEDS; do
  for variant in $VARIANTS; do
    name="${prefix}_${variant}_s${seed}"
    train_cmd=(act-policy train --config config/policy/cpu.yaml --variant "$variant"
               --data "$DATA" --seed "$seed" --steps "$STEPS" --out "runs/zoo/$name" "${precision[@]}")
    # Train only for an export still missing (a committed zoo is not re-trained because runs/
    # is gone), unless the run is there already.
    missing=""
    for which in $EXPORT; do
      [ -f "zoo/$name/$which.safetensors" ] || missing="$missing $which"
    done
    [ -n "$missing" ] || continue
    if [ ! -f "runs/zoo/$name/final.safetensors" ]; then
      [ -f "$DATA/manifest.json" ] || "${demos_cmd[@]}"
      "${train_cmd[@]}" --device "$DEVICE"
    fi
    for which in $EXPORT; do
      export_cmd=(act-policy export "runs/zoo/$name/$which" "zoo/$name/$which" --dtype bfloat16)
      if [ ! -f "zoo/$name/$which.safetensors" ]; then
        "${export_cmd[@]}" --reproduce "${demos_cmd[*]}" --reproduce "${train_cmd[*]}" \
          --reproduce "${export_cmd[*]}"
      else
        # Re-trained for another export: this one must come out bit for bit as committed.
        check="$(mktemp -d)"
        act-policy export "runs/zoo/$name/$which" "$check/$which" --dtype bfloat16 >/dev/null
        if cmp -s "$check/$which.safetensors" "zoo/$name/$which.safetensors"; then
          rm -rf "$check"
          echo "train_zoo: zoo/$name/$which.safetensors reproduced bit for bit"
          continue
        fi
        differs="sha256 $(sha256sum < "$check/$which.safetensors" | cut -c1-12) vs the committed $(sha256sum < "zoo/$name/$which.safetensors" | cut -c1-12)"
        rm -rf "$check"
        if [ "${NEW_RUN:-0}" != "1" ]; then
          echo "train_zoo: error: runs/zoo/$name/$which re-trained here differs from the committed" \
               "zoo/$name/$which.safetensors ($differs): another CPU kind or stack? NEW_RUN=1 makes" \
               "this run the zoo's (the old checkpoints' sha256 kept in zoo/$name/replaced.json)" >&2
          exit 1
        fi
        # A new run: best and final both come from it, so every committed checkpoint of this
        # name goes (recorded in replaced.json), then this export and the rest are written anew.
        python scripts/zoo_new_run.py "zoo/$name" \
          --why "re-trained as a new run on $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs) ($differs)"
        "${export_cmd[@]}" --reproduce "${demos_cmd[*]}" --reproduce "${train_cmd[*]}" \
          --reproduce "${export_cmd[*]}"
      fi
    done
  done
done
