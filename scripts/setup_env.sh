#!/usr/bin/env bash
# Creates or reuses the project's venv, installs the pinned dependencies, builds the ROS 2
# packages with colcon, and the second venv with LeRobot (scripts/setup_lerobot_env.sh).
# Idempotent: a second run with unchanged pins only rebuilds (~5 s).
# Usage: scripts/setup_env.sh        (called by `make demo` and `make test`)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV="$ROOT/.venv"
PYTHON="${PYTHON:-python3.11}"
command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3

# Headless rendering on CPU: MuJoCo needs OSMesa (EGL fails on some of these machines).
if ! (ldconfig -p 2>/dev/null || true) | grep -c libOSMesa >/dev/null; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
    echo "[setup] installing libosmesa6 for headless MuJoCo rendering"
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libosmesa6) >/dev/null
  else
    echo "[setup] warning: libOSMesa not found and cannot apt-get it; rendering may fail" >&2
  fi
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating venv at $VENV"
  "$PYTHON" -m venv "$VENV"
fi
STAMP="$VENV/.requirements.sha256"
WANT="$(cat requirements.txt constraints.txt | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$STAMP" 2>/dev/null || true)" != "$WANT" ]; then
  echo "[setup] installing pinned dependencies (first run: a few minutes)"
  "$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null 2>&1 || true
  "$VENV/bin/python" -m pip install -q -r requirements.txt -c constraints.txt
  echo "$WANT" > "$STAMP"
fi
# LeRobot in its own pinned Python 3.12 venv (.venv-lerobot; docs/lerobot.md): the
# equivalence tests, export-lerobot and the LeRobot trainer need it. ACT_SKIP_LEROBOT=1 skips
# it (its tests then skip too, and `make test` says so).
if [ "${ACT_SKIP_LEROBOT:-0}" != "1" ]; then
  "$ROOT/scripts/setup_lerobot_env.sh"
fi

# Build the ament_python packages exactly as on a ROS 2 install.
# shellcheck disable=SC1091
source "$VENV/bin/activate"
export AMENT_PREFIX_PATH="$VENV"
colcon --log-base log build --base-paths src --build-base build --install-base install \
  --event-handlers console_direct- console_stderr- summary- >/dev/null
# colcon silently builds a plain Python package when package.xml fails validation, and then
# `ros2 run` cannot find it: insist on the ROS type for every package.
if env -u AMENT_PREFIX_PATH colcon list --base-paths src 2>/dev/null | grep -v "(ros.ament_python)"; then
  echo "[setup] error: a package above was not recognised as ros.ament_python" >&2
  exit 1
fi
echo "[setup] ok: $(env -u AMENT_PREFIX_PATH colcon list --base-paths src --names-only 2>/dev/null | tr '\n' ' ')"
