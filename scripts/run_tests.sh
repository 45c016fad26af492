#!/usr/bin/env bash
# The test suite: package core tests (plain pytest, no ROS) and cross-package tests with real
# node processes. Each run gets its own ROS_DOMAIN_ID (tests/conftest.py) so runs never cross.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export PYTHONHASHSEED=0
# One OpenMP thread per process: the tests start several processes at once (nodes, CLIs,
# a recorder) on 2 cores, where a second thread per process only waits for a core. Tiny
# models gain nothing from it; the policy nodes run with 1 thread anyway.
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
# The LeRobot tests fail (not skip) when LeRobot's venv is missing, unless the set-up was told
# to skip it (ACT_SKIP_LEROBOT=1).
if [ "${ACT_SKIP_LEROBOT:-0}" = "1" ]; then
  echo "[tests] ACT_SKIP_LEROBOT=1: the LeRobot equivalence/export tests will be skipped" >&2
else
  export ACT_REQUIRE_LEROBOT=1
fi
# The linter first (ruff.toml): a finding fails the run before the slow tests start.
ruff check --quiet src tests scripts conftest.py
paths=()
for d in src/act_sim_node/test src/act_policy_node/test src/act_eval_orchestrator/test tests; do
  [ -d "$d" ] && paths+=("$d")
done
exec python -m pytest -q -p no:cacheprovider --timeout=900 "${paths[@]}" "$@"
