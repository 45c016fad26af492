"""Repository-wide pytest set-up.

Import torch/torchvision BEFORE anything imports MuJoCo: with MUJOCO_GL=osmesa, `import mujoco`
loads Mesa's OSMesa (which carries its own LLVM) and a later `import torchvision` (through
torch._dynamo -> triton) then segfaults. Importing torch first is safe, and rendering still
works. Any process that uses both must keep this order (docs/known_issues.md).

Every test session also holds its own ROS_DOMAIN_ID (an flock'ed id in 1..100), so concurrent
test runs on one machine never see each other's topics.
"""
import os

import pytest

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

try:
    # The test process runs policies under the profile the harness's nodes use by default
    # (portable, or $ACT_NUMERICS): in-process rollouts and audits equal the nodes' bit for bit.
    from act_policy_node.core import numerics

    try:
        numerics.apply(numerics.requested_profile())
    except numerics.NumericsError as exc:   # e.g. a CPU without AVX2/FMA: say so, run native
        import sys

        print(f"conftest: {exc}; this test session runs numerics=native", file=sys.stderr)
        numerics.apply("native")
    import torch  # noqa: F401
    import torchvision  # noqa: F401
except ImportError:  # the sim-only tests do not need them
    pass


def pytest_configure(config):
    if "ACT_TEST_DOMAIN_ID" not in os.environ:
        from act_eval_orchestrator.launch import claim_ros_domain_id

        os.environ["ACT_TEST_DOMAIN_ID"] = str(claim_ros_domain_id())
    os.environ["ROS_DOMAIN_ID"] = os.environ["ACT_TEST_DOMAIN_ID"]


@pytest.fixture(scope="session")
def lerobot_export_run(tmp_path_factory):
    """Two tiny demos exported ONCE per session with `act-sim export-lerobot` (LeRobot's writer
    in ACT_LEROBOT_PYTHON): {"episodes": the demos' arrays, "dataset": the LeRobotDataset folder,
    "proc": the export's CompletedProcess}. Shared by the export round-trip
    (src/act_sim_node/test/test_lerobot_export.py) and the trainer smoke test
    (tests/test_lerobot_train.py): each LeRobot interpreter start costs its torch/lerobot import.
    Read-only for its users."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent / "src/act_sim_node/test"))
    from test_lerobot_export import HAVE_LEROBOT, LEROBOT_PYTHON, act_sim, make_demos

    if not HAVE_LEROBOT:
        pytest.fail(f"ACT_REQUIRE_LEROBOT=1 but ACT_LEROBOT_PYTHON={LEROBOT_PYTHON!r} is missing")
    tmp = tmp_path_factory.mktemp("lerobot_export")
    episodes = make_demos(tmp / "demos")
    proc = act_sim("export-lerobot", str(tmp / "demos"), "--out", str(tmp / "lr"), "--quiet")
    return {"episodes": episodes, "dataset": tmp / "lr", "proc": proc}


@pytest.fixture(scope="session")
def lerobot_reference_run(tmp_path_factory):
    """Every random LeRobot ACT of the LeRobot tests, made (and run by LeRobot on the
    equivalence observations) in ONE LeRobot interpreter per session: see
    src/act_policy_node/test/lerobot_cases.py. Fails under ACT_REQUIRE_LEROBOT=1 without
    LeRobot's Python, else skips."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent / "src/act_policy_node/test"))
    from lerobot_cases import make_reference

    python = os.environ.get("ACT_LEROBOT_PYTHON", "")
    if not (python and Path(python).is_file()):
        if os.environ.get("ACT_REQUIRE_LEROBOT") == "1":
            pytest.fail(f"ACT_REQUIRE_LEROBOT=1 but ACT_LEROBOT_PYTHON={python!r} is not a "
                        "Python (run scripts/setup_env.sh, which builds .venv-lerobot)")
        pytest.skip("ACT_LEROBOT_PYTHON not set")
    return make_reference(python, tmp_path_factory.mktemp("lerobot_reference"))
