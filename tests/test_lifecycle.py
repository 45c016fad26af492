"""Managed (lifecycle) policy nodes: configure loads, activate answers, deactivate stops
answering, cleanup + new parameters + configure serves another checkpoint from the same
process; `act-eval run` swaps (arm, seed) that way and records what a new process per (arm,
seed) records, byte for byte (scripts/compare_experiments.py)."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image, JointState
from std_srvs.srv import Trigger

from act_policy_node.core import numerics
from act_policy_node.core.execution import ExecutionConfig
from act_policy_node.core.inference import ActPolicy
from act_sim_node.contract import messages
from act_sim_node.contract.qos import CONTROLLER_QOS
from nodeproc import ROOT, wait_for
from tiny_policy import H, W, train_tiny

STEPS = 6
SIM_PARAMS = {"cameras": "[top]", "image_height_px": H, "image_width_px": W, "episode_length_steps": STEPS,
              "pose_seed": 0}
TRANSITIONS = {"configure": Transition.TRANSITION_CONFIGURE, "activate": Transition.TRANSITION_ACTIVATE,
               "deactivate": Transition.TRANSITION_DEACTIVATE, "cleanup": Transition.TRANSITION_CLEANUP}


class Manager:
    """The test's side: lifecycle and parameter calls to `act_policy`, the sim's reset, and
    every observation and command seen, by (episode, step)."""

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("lifecycle_test", context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.commands, self.qpos, self.images = {}, {}, {}
        self.node.create_subscription(JointState, "joint_command", self._on_command, CONTROLLER_QOS)
        self.node.create_subscription(JointState, "joint_states", self._on_joint_states, CONTROLLER_QOS)
        self.node.create_subscription(Image, "camera/top/image_raw", self._on_image, CONTROLLER_QOS)
        self.change = self.node.create_client(ChangeState, "/act_policy/change_state")
        self.get = self.node.create_client(GetState, "/act_policy/get_state")
        self.params = self.node.create_client(SetParameters, "/act_policy/set_parameters")
        self.reset_client = self.node.create_client(Trigger, "reset")

    def _on_command(self, msg):
        self.commands[messages.header_key(msg)] = np.array(msg.position)

    def _on_joint_states(self, msg):
        self.qpos[messages.header_key(msg)] = messages.joint_positions_from_msg(msg)

    def _on_image(self, msg):
        self.images[messages.header_key(msg)] = messages.image_to_array(msg)

    def spin(self, seconds):
        self.executor.spin_once(timeout_sec=seconds)

    def call(self, client, request, timeout=120):
        assert client.wait_for_service(timeout_sec=60), client.srv_name
        future = client.call_async(request)
        assert wait_for(future.done, timeout, self.spin), client.srv_name
        return future.result()

    def transition(self, name) -> bool:
        return self.call(self.change, ChangeState.Request(transition=Transition(id=TRANSITIONS[name]))).success

    def state(self) -> str:
        return self.call(self.get, GetState.Request()).current_state.label

    def set(self, **params):
        results = self.call(self.params, SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in params.items()])).results
        assert all(r.successful for r in results), results

    def reset(self) -> int:
        return json.loads(self.call(self.reset_client, Trigger.Request()).message)["episode"]

    def publishers(self, topic):
        return self.node.count_publishers(topic)

    def close(self):
        self.node.destroy_node()
        self.context.shutdown()


@pytest.fixture
def manager():
    m = Manager()
    yield m
    m.close()


def test_a_managed_policy_node_answers_only_when_active_and_serves_a_new_checkpoint_after_cleanup(
        tmp_path, start_node, manager):
    first, second = train_tiny(tmp_path, "encoder", 0), train_tiny(tmp_path, "no_encoder", 1)
    start_node("act_sim_node", "sim", SIM_PARAMS)
    policy = start_node("act_policy_node", "policy", {"checkpoint": str(first), "autostart": "false",
                                                      "execution": "chunked", "n_action_steps": 1})
    assert manager.state() == "unconfigured"
    assert manager.publishers("/joint_command") == 0      # nothing advertised before it can answer
    manager.reset()
    manager.spin(1.0)
    assert not manager.commands                            # unconfigured: no answer

    assert manager.transition("configure") and manager.state() == "inactive"
    assert wait_for(lambda: manager.publishers("/joint_command") == 1, 10, manager.spin)
    manager.reset()
    manager.spin(1.5)
    assert not manager.commands                            # inactive: still no answer

    def answers(checkpoint, episode, not_checkpoint=None):
        """The node's commands of `episode` are `checkpoint`'s: each step a fresh query (chunked,
        one action per chunk), so any step whose observation this test received can be checked
        alone (a busy test process may miss a sample the sim's depth-1 writer replaced)."""
        assert wait_for(lambda: (episode, STEPS - 1) in manager.commands, 60, manager.spin), policy.log()
        reference = ActPolicy(str(checkpoint), execution=ExecutionConfig(mode="chunked", n_action_steps=1))
        checked = 0
        for step in range(STEPS):
            key = (episode, step)
            if key in manager.qpos and key in manager.images and key in manager.commands:
                reference.reset()
                expected = reference.act(manager.qpos[key], {"top": manager.images[key]})
                np.testing.assert_array_equal(manager.commands[key], expected)
                if not_checkpoint is not None:   # and not the checkpoint served before
                    other = ActPolicy(str(not_checkpoint), execution=ExecutionConfig(mode="chunked", n_action_steps=1))
                    assert not np.array_equal(other.act(manager.qpos[key], {"top": manager.images[key]}), expected)
                checked += 1
        assert checked >= 1

    assert manager.transition("activate") and manager.state() == "active"
    answers(first, manager.reset())

    assert manager.transition("deactivate") and manager.state() == "inactive"
    manager.commands.clear()
    manager.reset()
    manager.spin(1.5)
    assert not manager.commands                            # deactivated: no answer

    assert manager.transition("cleanup") and manager.state() == "unconfigured"
    manager.set(checkpoint=str(tmp_path / "absent"))       # a bad checkpoint: configure fails, node lives
    assert not manager.transition("configure") and manager.state() == "unconfigured"
    assert policy.proc.poll() is None and "configure failed" in policy.log()
    manager.set(checkpoint=str(second))
    assert manager.transition("configure") and manager.transition("activate")
    answers(second, manager.reset(), not_checkpoint=first)   # the second checkpoint, same process
    manager.set(numerics="native" if numerics.requested_profile() == "portable" else "portable")
    assert manager.transition("deactivate") and manager.transition("cleanup")
    assert not manager.transition("configure")             # kernels are fixed per process
    assert "chosen once per process" in policy.log() and policy.proc.poll() is None


def _experiment(tmp_path):
    checkpoints = {(variant, seed): train_tiny(tmp_path, variant, seed)
                   for variant in ("encoder", "no_encoder") for seed in (0, 1)}
    (tmp_path / "sim.yaml").write_text(f"cameras: [top]\nimage_height_px: {H}\nimage_width_px: {W}\n")
    exp = {
        "name": "swaps", "task": "transfer_cube", "pose_suite": str(ROOT / "config/poses/transfer_cube_50.yaml"),
        "pose_indices": [0], "episode_length_steps": STEPS, "sim_config": str(tmp_path / "sim.yaml"),
        "arms": [
            {"name": "with_encoder", "policy": "act", "execution": "chunked", "n_action_steps": 2,
             "checkpoints": {s: str(checkpoints[("encoder", s)]) for s in (0, 1)}},
            {"name": "without_encoder", "policy": "act", "execution": "temporal_ensemble",
             "checkpoints": {s: str(checkpoints[("no_encoder", s)]) for s in (0, 1)}},
        ],
        "compare": ["with_encoder", "without_encoder"],
    }
    path = tmp_path / "swaps.yaml"
    path.write_text(json.dumps(exp))
    return path


def test_run_swaps_checkpoints_through_the_lifecycle_and_records_what_new_processes_record(tmp_path):
    config = _experiment(tmp_path)
    for mode in ("restart", "lifecycle"):
        run = subprocess.run(["act-eval", "run", str(config), "--bags", str(tmp_path / mode), "--quiet"],
                             env={**os.environ, "ACT_POLICY_SWAP": mode}, capture_output=True, text=True,
                             timeout=900)
        assert run.returncode == 0, run.stdout + run.stderr
    logs = {mode: sorted(p.name for p in (tmp_path / mode / "swaps" / "logs").glob("*.log")
                         if not p.name.startswith("sim.")) for mode in ("restart", "lifecycle")}
    assert len(logs["restart"]) == 4 and len(logs["lifecycle"]) == 1, logs   # one policy process served all four
    served = (tmp_path / "lifecycle" / "swaps" / "logs" / logs["lifecycle"][0]).read_text()
    assert served.count("serving ") == 4, served
    compare = subprocess.run([sys.executable, str(ROOT / "scripts/compare_experiments.py"),
                              str(tmp_path / "restart" / "swaps"), str(tmp_path / "lifecycle" / "swaps")],
                             capture_output=True, text=True, timeout=300)
    assert compare.returncode == 0 and "IDENTICAL" in compare.stdout, compare.stdout + compare.stderr
