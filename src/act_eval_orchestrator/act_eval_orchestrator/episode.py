"""One episode through the ROS 2 nodes: set the pose, reset the sim, record until the end.

The lowest layer of `act-eval run` (LeRobot's `rollout`): `Controller` makes the sim's
parameter and reset service calls while spinning the recorder; `run_episode` runs one
episode in lockstep and returns what crossed ROS. The runner never computes a command.
Layers above: grid.py (the many episodes of one run, resumable), workers.py (parallel
processes), runner.py (the `act-eval run` command).
"""
from __future__ import annotations

import time
from typing import List, Optional

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter as RclpyParameter
from std_srvs.srv import Trigger

from act_sim_node.contract import stamps
from act_sim_node.contract.spin import make_executor
from act_sim_node.core import safe_files

from .launch import NodeProcess
from .recorder import EpisodeRecorder


class EpisodeFailed(RuntimeError):
    """An episode that could not be completed (a node died or stopped answering)."""


class IncompleteRecording(EpisodeFailed):
    """The episode ran to its end but the recorder missed messages (a stalled observer
    process can lose samples the writers no longer hold): the episode is rerun."""


#: Attempts of one episode before the run stops with an error.
MAX_EPISODE_ATTEMPTS = 3
#: No message for this long in the middle of an episode means a node hangs (seconds).
HANG_TIMEOUT_S = 5.0
#: Allowance for the first step after a (re)start: checkpoint loading, first inference.
FIRST_STEP_TIMEOUT_S = 60.0
#: Added to it when the policy node compiles its model first (an arm's `torch_compile`): 35-51 s
#: for the cpu preset on an idle 2-core machine, longer beside other workers.
TORCH_COMPILE_ALLOWANCE_S = 300.0


class Controller:
    """Parameter + reset service calls to the sim, spinning the recorder meanwhile."""

    def __init__(self, recorder: EpisodeRecorder, sim_node_name: str = "act_sim"):
        self.recorder = recorder
        self.executor = make_executor(context=recorder.context)
        self.executor.add_node(recorder)
        self.reset_client = recorder.create_client(Trigger, "reset")
        self.param_client = recorder.create_client(SetParameters, f"/{sim_node_name}/set_parameters")
        #: The episode id of the sim's last answered reset (None: none yet).
        self.last_episode_id: Optional[int] = None
        self._clients = {}

    def _call(self, client, request, timeout_s: float, try_s: float = 2.0):
        """Call a service, retrying every `try_s` seconds until `timeout_s`: right after a
        node restart the graph may still list the dead server, and a request sent before the
        new one is matched is lost (the calls used here may safely be repeated)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not client.wait_for_service(timeout_sec=min(try_s, max(0.0, deadline - time.monotonic()))):
                continue
            future = client.call_async(request)
            self.executor.spin_until_future_complete(future, timeout_sec=try_s)
            if future.done() and future.result() is not None:
                return future.result()
            client.remove_pending_request(future)
        raise EpisodeFailed(f"service {client.srv_name} did not answer within {timeout_s} s")

    def _call_once(self, client, request, timeout_s: float):
        """One call of a service that must not be repeated (a lifecycle transition)."""
        deadline = time.monotonic() + timeout_s
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise EpisodeFailed(f"service {client.srv_name} is not offered")
        future = client.call_async(request)
        while not future.done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        if not future.done() or future.result() is None:
            client.remove_pending_request(future)
            raise EpisodeFailed(f"service {client.srv_name} did not answer within {timeout_s} s")
        return future.result()

    def _client(self, srv_type, name: str):
        key = (srv_type, name)
        if key not in self._clients:
            self._clients[key] = self.recorder.create_client(srv_type, name)
        return self._clients[key]

    def set_node_parameters(self, node: str, params: dict, timeout_s: float = 30.0) -> None:
        """Set parameters of node `node` (its /<node>/set_parameters); EpisodeFailed on refusal."""
        request = SetParameters.Request(parameters=[RclpyParameter(k, value=v).to_parameter_msg()
                                                    for k, v in params.items()])
        results = self._call(self._client(SetParameters, f"/{node}/set_parameters"), request, timeout_s).results
        refused = [f"{k}: {r.reason}" for k, r in zip(params, results, strict=False) if not r.successful]
        if refused or len(results) != len(params):
            raise EpisodeFailed(f"{node} refused parameters: {'; '.join(refused) or 'no answer for some'}")

    def change_state(self, node: str, transition: str, timeout_s: float = 600.0) -> None:
        """Lifecycle transition `transition` ("configure", "activate", "deactivate", "cleanup")
        of managed node `node`; EpisodeFailed if it does not succeed. A configure loads a
        checkpoint (and may compile it), hence the long default."""
        ids = {"configure": Transition.TRANSITION_CONFIGURE, "activate": Transition.TRANSITION_ACTIVATE,
               "deactivate": Transition.TRANSITION_DEACTIVATE, "cleanup": Transition.TRANSITION_CLEANUP}
        reply = self._call_once(self._client(ChangeState, f"/{node}/change_state"),
                                ChangeState.Request(transition=Transition(id=ids[transition])), timeout_s)
        if not reply.success:
            raise EpisodeFailed(f"{node}: lifecycle transition {transition} failed (its log says why)")

    def spin_once(self, timeout_s: float = 0.05) -> None:
        self.executor.spin_once(timeout_sec=timeout_s)

    def set_pose(self, pose, timeout_s: float = 30.0) -> None:
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                               double_array_value=[float(v) for v in pose])
        result = self._call(self.param_client, SetParameters.Request(
            parameters=[Parameter(name="initial_pose", value=value)]), timeout_s).results[0]
        if not result.successful:
            raise ValueError(f"sim refused the pose: {result.reason}")

    def reset(self, timeout_s: float = 30.0) -> dict:
        reply = self._call(self.reset_client, Trigger.Request(), timeout_s)
        if not reply.success:
            raise ValueError(f"sim refused the reset: {reply.message}")
        try:
            info = safe_files.parse_json(reply.message, "the sim's reset answer", ValueError)
        except ValueError:
            info = None
        episode = info.get("episode") if isinstance(info, dict) else None
        if type(episode) is not int or not 0 <= episode <= stamps.MAX_EPISODE:
            raise EpisodeFailed(f"the sim's reset answer names no episode id: {reply.message[:200]!r}")
        self.last_episode_id = episode
        return info


def run_episode(controller: Controller, pose, steps: int, processes: List[NodeProcess],
                first_step_timeout_s: float = FIRST_STEP_TIMEOUT_S,
                step_timeout_s: float = HANG_TIMEOUT_S, on_connected=None) -> dict:
    """Reset the sim to `pose` and record until step `steps` is observed.

    Returns the recorder's data for the episode plus "episode" (its id) and "wall_time_s".
    Raises EpisodeFailed if a process dies or no message arrives for `step_timeout_s`.
    """
    recorder = controller.recorder
    timing = recorder.timing
    called = time.monotonic()
    deadline = time.monotonic() + first_step_timeout_s
    while not recorder.connected():   # the recorder must hear every publisher from step 0 on
        controller.spin_once()
        if time.monotonic() > deadline:
            raise EpisodeFailed(f"recorder could not connect to every topic within {first_step_timeout_s} s")
        for proc in processes:
            if not proc.alive():
                raise EpisodeFailed(f"{proc.name} exited (code {proc.proc.returncode}):\n{proc.log_tail()}")
    if on_connected is not None:
        on_connected()
    connected = time.monotonic()
    controller.set_pose(pose)
    started = time.monotonic()
    info = controller.reset()
    episode = int(info["episode"])
    timing.value("connect s", connected - called)
    timing.value("set_pose s", started - connected)
    timing.value("reset s", time.monotonic() - started)
    recorder.discard_before(episode)
    done_at = None
    while not recorder.finished(episode, steps):
        controller.spin_once()
        final = recorder.rewards.get(episode, {}).get(steps)
        if final and final["done"]:
            done_at = done_at or time.monotonic()
            if time.monotonic() - done_at > 3.0:
                raise IncompleteRecording(f"episode {episode} finished but the recording lacks "
                                          f"{ {t: s[:5] for t, s in recorder.missing(episode, steps).items()} }")
        for proc in processes:
            if not proc.alive():
                raise EpisodeFailed(f"{proc.name} exited (code {proc.proc.returncode}):\n{proc.log_tail()}")
        seen_steps = len(recorder.rewards.get(episode, {}))
        limit = first_step_timeout_s if seen_steps <= 1 else step_timeout_s
        if time.monotonic() - recorder.last_activity > limit:
            # A policy that fails on a step stays up (it logs and counts the failure), so the
            # nodes' last log lines are the only word of why nothing moves.
            logs = "; ".join(f"{p.name}: {' | '.join(p.log_tail(2).splitlines())}" for p in processes)
            raise EpisodeFailed(f"no progress for {limit} s at step {seen_steps - 1} of episode "
                                f"{episode}; last log lines: {logs}; missing "
                                f"{ {t: s[:5] for t, s in recorder.missing(episode, steps).items()} }")
    data = recorder.take(episode)
    data.update(episode=episode, wall_time_s=round(time.monotonic() - started, 3))
    if done_at is not None:
        timing.value("final step to complete recording s", time.monotonic() - done_at)
    return data
