"""SimClient: drives a running sim node in lockstep from another process (plain rclpy).

Used by the tests, the demo and (later) the orchestrator. It keeps every observation it
receives keyed by (episode, step), sets the pose parameter, calls reset and sends commands
that echo the observation's stamp and frame_id (docs/interfaces.md). Messages whose key does
not parse, or that break the contract, are not kept; `malformed` counts them per topic.
"""
import time

import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray, Int32MultiArray
from std_srvs.srv import Trigger

from .contract import messages as convert
from .contract.qos import COMMAND_QOS, CONTROLLER_QOS


class SimClient:
    def __init__(self, name="test_client", sim_node="act_sim", cameras=("top",)):
        self.node = Node(name)
        self.joint_states = {}
        self.images = {}
        self.rewards = {}
        self.states = {}
        self.malformed = {}
        self.node.create_subscription(JointState, "joint_states", self._on_js, CONTROLLER_QOS)
        for cam in cameras:
            self.node.create_subscription(Image, f"camera/{cam}/image_raw",
                                          lambda m, c=cam: self._on_image(c, m), CONTROLLER_QOS)
        self.node.create_subscription(Int32MultiArray, "reward", self._on_reward, CONTROLLER_QOS)
        self.node.create_subscription(Float64MultiArray, "sim_state", self._on_state, CONTROLLER_QOS)
        self.pub = self.node.create_publisher(JointState, "joint_command", COMMAND_QOS)
        self.reset_cli = self.node.create_client(Trigger, "reset")
        self.param_cli = self.node.create_client(SetParameters, f"/{sim_node}/set_parameters")

    @staticmethod
    def key(msg):
        """(episode, step) of a stamped message, or None."""
        return convert.header_key(msg)

    def _bad(self, topic):
        self.malformed[topic] = self.malformed.get(topic, 0) + 1

    def _on_js(self, msg):
        key = self.key(msg)
        if key is None:
            return self._bad("joint_states")
        self.joint_states[key] = msg

    def _on_image(self, cam, msg):
        key = self.key(msg)
        if key is None:
            return self._bad(f"camera/{cam}/image_raw")
        self.images[(cam,) + key] = msg

    def _on_reward(self, msg):
        try:
            r = convert.reward_from_msg(msg)
        except convert.MalformedMessage:
            return self._bad("reward")
        self.rewards[(r["episode"], r["step"])] = r

    def _on_state(self, msg):
        try:
            key, state = convert.sim_state_from_msg(msg)
        except convert.MalformedMessage:
            return self._bad("sim_state")
        self.states[key] = state

    def spin(self, seconds=0.05):
        rclpy.spin_once(self.node, timeout_sec=seconds)

    def wait_obs(self, episode, step, timeout=10.0):
        """The joint state of (episode, step), or None after `timeout` seconds."""
        deadline = time.time() + timeout
        while time.time() < deadline:
            if (episode, step) in self.joint_states:
                return self.joint_states[(episode, step)]
            self.spin(0.05)
        return None

    def _call(self, client, request, timeout=10.0):
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service {client.srv_name} not available after {timeout} s")
        future = client.call_async(request)
        rclpy.spin_until_future_complete(self.node, future, timeout_sec=timeout)
        if not future.done():
            raise TimeoutError(f"service {client.srv_name} did not answer within {timeout} s")
        return future.result()

    def set_pose(self, pose):
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                               double_array_value=[float(v) for v in pose])
        request = SetParameters.Request(parameters=[Parameter(name="initial_pose", value=value)])
        return self._call(self.param_cli, request).results[0]

    def reset(self):
        return self._call(self.reset_cli, Trigger.Request())

    def send(self, episode, step, command, frame_id=None):
        msg = convert.command_msg(episode, step, command)
        if frame_id is not None:
            msg.header.frame_id = frame_id
        self.pub.publish(msg)

    def close(self):
        self.node.destroy_node()
