import pytest

from act_sim_node.core.config import SimConfig
from act_sim_node.core.rewards import (CUBE, LEFT_FINGER, PEG, PIN, RIGHT_FINGER, TABLE,
                                       insertion_reward, is_success, transfer_cube_reward)
from act_sim_node.core.sim import AlohaSim


def pairs(*items):
    return {frozenset(p) for p in items}


@pytest.mark.parametrize("contacts, stage", [
    (pairs(), 0),
    (pairs((CUBE, TABLE)), 0),
    (pairs((CUBE, RIGHT_FINGER), (CUBE, TABLE)), 1),
    (pairs((RIGHT_FINGER, CUBE)), 2),                      # order of a pair does not matter
    (pairs((CUBE, RIGHT_FINGER), (CUBE, LEFT_FINGER), (CUBE, TABLE)), 3),
    (pairs((CUBE, LEFT_FINGER), (CUBE, TABLE)), 3),
    (pairs((CUBE, RIGHT_FINGER), (CUBE, LEFT_FINGER)), 4),
    (pairs((CUBE, LEFT_FINGER)), 4),
    (pairs((CUBE, "vx300s_left/10_right_gripper_finger")), 0),  # only the original's finger counts
])
def test_transfer_cube_stages(contacts, stage):
    assert transfer_cube_reward(contacts) == stage


@pytest.mark.parametrize("contacts, stage", [
    (pairs(), 0),
    (pairs((LEFT_FINGER, "socket-2"), (PEG, TABLE)), 0),
    (pairs((LEFT_FINGER, "socket-2"), (PEG, RIGHT_FINGER), (PEG, TABLE)), 1),
    (pairs((LEFT_FINGER, "socket-1"), (PEG, RIGHT_FINGER), ("socket-3", TABLE)), 1),
    (pairs((LEFT_FINGER, "socket-4"), (PEG, RIGHT_FINGER)), 2),
    (pairs((PEG, "socket-3")), 3),
    (pairs((PEG, "socket-3"), ("socket-1", TABLE)), 0),
    (pairs((PEG, PIN), (PEG, TABLE)), 4),
])
def test_insertion_stages(contacts, stage):
    assert insertion_reward(contacts) == stage


def test_success_is_max_reward_four():
    assert is_success(4) and not is_success(3)


def test_constructed_physical_states():
    """Real MuJoCo states: cube resting on the table scores 0; cube placed between the right
    gripper's fingers in the air scores 2; between the left gripper's fingers, 4."""
    import mujoco

    sim = AlohaSim(SimConfig(task="transfer_cube", cameras=[]))
    sim.reset([0.1, 0.5, 0.05, 1, 0, 0, 0])
    for _ in range(5):
        obs = sim.step(sim.joint_positions())
    assert obs.reward == 0
    m, d = sim.model, sim.data

    def between_fingers(side):
        gid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"vx300s_{side}/10_{f}_gripper_finger")
               for f in ("left", "right")]
        return (d.geom_xpos[gid[0]] + d.geom_xpos[gid[1]]) / 2

    d.qpos[16:19] = between_fingers("right")
    mujoco.mj_forward(m, d)
    assert sim.reward() == 2
    d.qpos[16:19] = between_fingers("left")
    mujoco.mj_forward(m, d)
    assert sim.reward() == 4
