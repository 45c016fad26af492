"""ScriptedPolicy: the scripted planner as a policy object, equal to the demonstrations' targets."""
import numpy as np
import pytest

from act_policy_node.core.scripted import ScriptedPolicy


def test_scripted_policy_replays_the_demonstration_targets():
    from act_sim_node.core.config import SimConfig
    from act_sim_node.core.demos import scripted_joint_targets
    from act_sim_node.core.poses import sample_initial_pose
    from act_sim_node.core.sim import AlohaEESim

    pose = sample_initial_pose("transfer_cube", np.random.default_rng(3))
    want, want_reward = scripted_joint_targets(AlohaEESim(SimConfig(task="transfer_cube", cameras=[])),
                                               "transfer_cube", pose, 60)
    policy = ScriptedPolicy("transfer_cube", 60)
    with pytest.raises(RuntimeError, match="before reset"):
        policy.act(0)
    for _ in range(2):  # a second episode from the same pose plans the same commands
        policy.reset(pose)
        got = np.stack([policy.act(t) for t in range(60)])
        assert got.dtype == np.float64 and got.shape == (60, 14)
        np.testing.assert_array_equal(got, want)
    assert policy.ee_max_reward == want_reward
    np.testing.assert_array_equal(policy.act(500), want[-1])  # past the horizon: the last command
    policy.act(0)[:] = 99.0  # callers get copies
    np.testing.assert_array_equal(policy.act(0), want[0])


@pytest.mark.parametrize("bad", [0, -1, 2.5, True])
def test_bad_horizon_is_refused(bad):
    with pytest.raises(ValueError, match="horizon_steps"):
        ScriptedPolicy("transfer_cube", bad)


def test_bad_pose_and_step_are_refused():
    policy = ScriptedPolicy("transfer_cube", 5)
    with pytest.raises(ValueError, match="object pose"):
        policy.reset(np.full(7, np.nan))
    policy.reset(np.array([0.1, 0.5, 0.05, 1, 0, 0, 0.0]))
    with pytest.raises(ValueError, match="step"):
        policy.act(-1)
