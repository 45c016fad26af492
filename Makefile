# The two commands of the README. Each sets up what it needs (venv, pinned installs, colcon
# build) through scripts/setup_env.sh, then runs.
SHELL := /bin/bash
.PHONY: demo test setup bench clean

setup:
	@scripts/setup_env.sh

# The demo needs no LeRobot: its set-up leaves LeRobot's venv out (make test builds it).
demo:
	@ACT_SKIP_LEROBOT=1 scripts/setup_env.sh && source env.sh && scripts/demo.sh

test: setup
	@source env.sh && scripts/run_tests.sh

bench: setup
	@source env.sh && python scripts/bench_sim.py

clean:
	rm -rf build install log
