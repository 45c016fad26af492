# Source me (bash): `source env.sh` gives a shell where the harness's CLIs, its ROS 2 nodes
# and ament-index lookups (`ros2 run`-style) work. Run `make test` or `make demo` once first.
_ACT_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
if [ ! -f "$_ACT_ROOT/install/setup.bash" ]; then
  echo "env.sh: no install/ yet; run scripts/setup_env.sh (or make test) first" >&2
  return 1 2>/dev/null || exit 1
fi
# shellcheck disable=SC1091
source "$_ACT_ROOT/.venv/bin/activate"
# The PyPI ROS wheels live in the venv; ament_index must know that prefix before the
# colcon install tree is sourced on top of it.
export AMENT_PREFIX_PATH="$_ACT_ROOT/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
# shellcheck disable=SC1091
source "$_ACT_ROOT/install/setup.bash"
export ACT_HARNESS_ROOT="$_ACT_ROOT"
# LeRobot's own Python (the second venv, scripts/setup_lerobot_env.sh): the equivalence tests,
# `act-sim export-lerobot` and scripts/train_lerobot.py run LeRobot through it.
# LEROBOT_VENV (as for the set-up) puts it elsewhere, e.g. one kept across fresh clones in CI.
if [ -z "${ACT_LEROBOT_PYTHON:-}" ] && [ -x "${LEROBOT_VENV:-$_ACT_ROOT/.venv-lerobot}/bin/python" ]; then
  export ACT_LEROBOT_PYTHON="${LEROBOT_VENV:-$_ACT_ROOT/.venv-lerobot}/bin/python"
fi
# The CLIs (act-sim, act-policy, act-eval) are installed where `ros2 run` looks for
# executables (install/<pkg>/lib/<pkg>); put them on PATH too.
for _act_lib in "$_ACT_ROOT"/install/act_*/lib/act_*; do
  case ":$PATH:" in *":$_act_lib:"*) ;; *) PATH="$_act_lib:$PATH" ;; esac
done
export PATH
unset _act_lib
# Headless MuJoCo rendering on CPU (set MUJOCO_GL=egl to try EGL instead).
export MUJOCO_GL="${MUJOCO_GL:-osmesa}"
export PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-$MUJOCO_GL}"
# Images travel through Fast DDS shared memory with a segment big enough for 480x640 frames.
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$_ACT_ROOT/config/fastdds_profile.xml}"
# Discovery stays on this host unless you widen it on purpose (see docs/interfaces.md).
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# `ros2 run PKG EXE` for machines without the ros2 CLI (PyPI wheels ship none).
if ! command -v ros2 >/dev/null 2>&1 || [ "$(command -v ros2)" = "$_ACT_ROOT/scripts/bin/ros2" ]; then
  export PATH="$_ACT_ROOT/scripts/bin:$PATH"
fi
unset _ACT_ROOT
