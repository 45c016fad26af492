"""The policy-kind table: node executables and ROS parameters as the runner always passed them."""
import pytest

from act_eval_orchestrator.core.experiment import POLICIES, ArmConfig, resolve_path
from act_eval_orchestrator.core.policy_kinds import POLICY_KINDS, policy_kind, policy_names


def test_table_names_the_kinds_experiments_accept():
    assert policy_names() == ("act", "scripted")
    assert set(POLICIES) == set(POLICY_KINDS)
    assert policy_kind("act").executable == "policy" and policy_kind("act").needs_checkpoint
    assert policy_kind("scripted").executable == "scripted_policy"
    assert not policy_kind("scripted").needs_checkpoint
    with pytest.raises(ValueError, match="known policy kind"):
        policy_kind("random")


def test_node_params_are_the_runners():
    arm = ArmConfig(name="a", policy="act", execution="chunked", n_action_steps=None,
                    checkpoints={0: "zoo/x/best"})
    assert policy_kind("act").node_params(arm, 0, "transfer_cube", 400) == {
        "checkpoint": str(resolve_path("zoo/x/best")), "execution": "chunked", "n_action_steps": 0,
        "ensemble_k": 0.01, "device": "cpu", "num_threads": 1, "torch_compile": "eager"}
    assert policy_kind("act").execution_record(arm) == "chunked"
    threaded = ArmConfig(name="t", policy="act", num_threads=2, checkpoints={0: "zoo/x/best"})
    assert policy_kind("act").node_params(threaded, 0, "transfer_cube", 400)["num_threads"] == 2
    compiled = ArmConfig(name="c", policy="act", torch_compile="inductor_frozen", checkpoints={0: "zoo/x/best"})
    assert policy_kind("act").node_params(compiled, 0, "transfer_cube", 400)["torch_compile"] == "inductor_frozen"
    assert policy_kind("act").checkpoint(arm, 0) == "zoo/x/best"
    scripted = ArmConfig(name="s", policy="scripted")
    assert policy_kind("scripted").node_params(scripted, 0, "insertion", 400) == {
        "task": "insertion", "episode_length_steps": 400}
    assert policy_kind("scripted").execution_record(scripted) == "scripted"
    assert policy_kind("scripted").checkpoint(scripted, 0) is None
