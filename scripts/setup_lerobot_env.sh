#!/usr/bin/env bash
# Creates or reuses the second, pinned environment with LeRobot (Python 3.12), used only by
# the LeRobot equivalence tests, `act-sim export-lerobot` and scripts/train_lerobot.py; the
# harness itself never imports LeRobot (why two environments: docs/lerobot.md).
# Idempotent: reinstalls only when requirements-lerobot.txt or constraints-lerobot.txt change
# (stamp = their sha256, as for .venv). First run: ~15 min and ~5.4 GB (torch's CUDA wheels).
# Usage: scripts/setup_lerobot_env.sh      (called by scripts/setup_env.sh)
#   LEROBOT_VENV=DIR     install somewhere else (default: .venv-lerobot in the repository)
#   LEROBOT_WHEELS=DIR   the wheel cache (default ~/.cache/act-harness/lerobot-wheels)
#   LEROBOT_PYTHON=EXE   the Python 3.12 to build it from (default: python3.12 on PATH, then
#                        pyenv's newest 3.12)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV="${LEROBOT_VENV:-$ROOT/.venv-lerobot}"
# The caller's shell may have sourced env.sh (the 3.11 venv, ROS paths): keep them out.
unset PYTHONPATH PYTHONHOME VIRTUAL_ENV

is_py312() { [ -n "$1" ] && "$1" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' 2>/dev/null; }

find_python() {
  if [ -n "${LEROBOT_PYTHON:-}" ]; then
    is_py312 "$LEROBOT_PYTHON" && { echo "$LEROBOT_PYTHON"; return; }
    echo "[setup-lerobot] error: LEROBOT_PYTHON=$LEROBOT_PYTHON is not a Python 3.12" >&2
    return 1
  fi
  local cand
  for cand in "$(command -v python3.12 || true)" \
              $(command -v pyenv >/dev/null && ls -d "$(pyenv root)"/versions/3.12*/bin/python3.12 2>/dev/null | sort -V -r); do
    is_py312 "$cand" && { echo "$cand"; return; }
  done
  echo "[setup-lerobot] error: LeRobot 0.6.1 needs Python 3.12 and none was found (tried" \
       "python3.12 on PATH and pyenv's versions). Install one (e.g. \`pyenv install 3.12\`," \
       "or apt's python3.12 + python3.12-venv), or set LEROBOT_PYTHON=/path/to/python3.12." >&2
  return 1
}

STAMP="$VENV/.requirements.sha256"
WANT="$(cat requirements-lerobot.txt constraints-lerobot.txt | sha256sum | cut -d' ' -f1)"
if [ -x "$VENV/bin/python" ] && [ "$(cat "$STAMP" 2>/dev/null || true)" = "$WANT" ]; then
  exit 0
fi
if [ ! -x "$VENV/bin/python" ]; then
  PY="$(find_python)"
  echo "[setup-lerobot] creating $VENV with $PY"
  "$PY" -m venv "$VENV"
fi
is_py312 "$VENV/bin/python" || { echo "[setup-lerobot] error: $VENV is not a Python 3.12 venv;" \
  "remove it and rerun" >&2; exit 1; }
# torch 2.11 from PyPI is the CUDA build and needs its CUDA libraries even on a CPU (without
# them `import torch` fails: libcudnn.so.9 missing); no CPU build is reachable (docs/lerobot.md).
echo "[setup-lerobot] installing LeRobot 0.6.1 pinned (first run: ~15 min, ~5.4 GB download)"
# The pinned wheels are kept in a cache outside the clone (LEROBOT_WHEELS), so a second clone on
# the same machine (CI's fresh one, a worktree) installs from disk instead of downloading
# ~5 GB again; `pip download` fetches only what the cache lacks, then the install is offline.
WHEELS="${LEROBOT_WHEELS:-${XDG_CACHE_HOME:-$HOME/.cache}/act-harness/lerobot-wheels}"
mkdir -p "$WHEELS"
"$VENV/bin/python" -m pip download -q -r requirements-lerobot.txt -c constraints-lerobot.txt -d "$WHEELS"
"$VENV/bin/python" -m pip install -q --no-index --find-links "$WHEELS" \
  -r requirements-lerobot.txt -c constraints-lerobot.txt
"$VENV/bin/python" -c 'import lerobot.policies.act.modeling_act, lerobot.datasets.lerobot_dataset, accelerate'
echo "$WANT" > "$STAMP"
echo "[setup-lerobot] ok: $VENV ($("$VENV/bin/python" -c 'import importlib.metadata as m; print("lerobot", m.version("lerobot"), "torch", m.version("torch"))'))"
