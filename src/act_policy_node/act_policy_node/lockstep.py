"""LockstepController: the ROS side every policy node shares (contract: docs/interfaces.md).

It assembles each observation from its topics - `joint_states`, `reward`, every camera a
policy needs (at the steps the sim renders: `image_period_steps`) and (if wanted)
`sim_state`, all with the same (episode, step) - and once
complete, and not yet answered, calls `compute_command(episode, step, qpos, images, sim_state)`
and publishes the command with the observation's stamp and frame_id. Step 0 of an episode (or
a change of episode) triggers `reset_episode()` first. The final observation (`done`) is not
answered.

No message can end or wedge it:

- Malformed messages (see `contract.messages`) are dropped before their key is looked at.
- The episode rule: once it follows episode E (last answered step a), it collects only
  (E, a+1 .. a+PENDING_WINDOW_STEPS) and (E+1, 0) - the next episode after a reset. Every
  other key is dropped as foreign/stale/beyond the window, but the few smallest of them
  (MAX_OUTSIDE_KEYS) are kept aside: if one of them becomes complete and the followed episode
  then gets no message for RESYNC_AFTER_S, the controller follows that one instead (the sim
  never repeats an observation, so a stream that went quiet was not the sim's, or the sim was
  restarted). Before its first answer it follows the first complete observation at once
  (joining a sim that is already at episode N, step k). A key kept aside that the rule comes
  to accept after an answer keeps what it collected (and is answered at once if complete).
- Pending state is thus bounded: at most PENDING_WINDOW_STEPS + 1 + MAX_OUTSIDE_KEYS keys.
- A failing `compute_command` / `reset_episode` is logged (the first with its traceback) and
  counted; that step stays unanswered, so the sim waits and the orchestrator's no-progress
  watchdog restarts the run, while a failure caused by a hostile message does not end the node.

Every drop is counted per kind in `drops.counts` and logged once per kind (and at 10, 100, ...).

It is a managed (lifecycle) node: `configure` runs the subclass's `configure_controller()`
(read the parameters, load and warm up a checkpoint) and advertises `joint_command`;
`activate` starts answering, joining the running episode as at start; `deactivate` stops
answering and forgets the followed episode; `cleanup` runs `cleanup_controller()`. With the
parameter `autostart` (default true) the node configures and activates itself at start, so
`ros2 run` gives a node that answers at once, and a configuration error ends it with one line
and exit code 2 as before; with `autostart:=false` it waits, unconfigured, for a manager
(`act-eval run` swaps checkpoints this way: docs/interfaces.md, Managed policy nodes).
"""
from __future__ import annotations

import time
import traceback
from typing import Dict, Optional, Sequence, Tuple

import numpy as np
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray, Int32MultiArray

from act_sim_node.contract import cdr, messages
from act_sim_node.contract.drops import DropLog
from act_sim_node.contract.qos import COMMAND_QOS, CONTROLLER_QOS
from act_sim_node.contract.spin import guard
from act_sim_node.contract.timing import now_ns, process_timing

Key = Tuple[int, int]
#: Images larger than this on either side are refused (a guard against hostile publishers).
MAX_IMAGE_SIDE_PX = messages.MAX_IMAGE_SIDE_PX
#: Steps of the followed episode after the last answered one whose messages are collected.
PENDING_WINDOW_STEPS = 4
#: Keys outside the episode rule kept aside as resync candidates (the largest goes first).
MAX_OUTSIDE_KEYS = 4
#: Quiet time of the followed episode, seconds, after which a complete observation kept aside
#: is followed instead.
RESYNC_AFTER_S = 1.0


def _new_slot() -> dict:
    return {"images": {}}


class LockstepController(LifecycleNode):
    """Base class: subclasses implement `reset_episode()` and `compute_command(...)`, and may
    implement `configure_controller()` / `cleanup_controller()`."""

    def __init__(self, name: str, cameras: Sequence[str] = (), want_sim_state: bool = False,
                 start: bool = True):
        """`start=False`: the subclass calls `start()` at the end of its own __init__, once it
        has declared the parameters its `configure_controller()` reads. `joint_command` is
        advertised at the first successful configure, once the policy can answer (a checkpoint
        loaded and compiled), so that a recorder, which waits until every recorded topic has
        a publisher, starts an episode only then."""
        super().__init__(name)
        self.cameras = []
        self._camera_subscriptions = set()
        #: Answering only while the lifecycle state is active.
        self.active = False
        #: The exception of the last failed configure (None: it succeeded or none ran).
        self.configure_error: Optional[BaseException] = None
        #: Messages ignored because the node was not active.
        self.ignored_inactive = 0
        self._autostarting = False
        self._pending: Dict[Key, dict] = {}   # keys the episode rule accepts
        self._outside: Dict[Key, dict] = {}   # other keys, kept aside (at most MAX_OUTSIDE_KEYS)
        self._answered: Optional[Key] = None  # last key answered (or seen done) ...
        self._episode: Optional[int] = None   # ... in the followed episode
        self._progress_at = time.monotonic()  # last message accepted or observation answered
        #: Dropped messages per kind ("malformed reward", "foreign episode", ...).
        self.drops = DropLog(self.get_logger(), "ignored", severity="error")
        #: Failures of compute_command / reset_episode ("policy failed").
        self.failures = DropLog(self.get_logger(), "episode step unanswered:", severity="error")
        #: How many resyncs to an observation kept aside happened (each is logged).
        self.resyncs = 0
        self.want_sim_state = want_sim_state
        #: Images are awaited at the steps divisible by this only (the sim's
        #: SimConfig.image_period_steps; a subclass sets it from its parameter).
        self.image_period_steps = 1
        #: Per-step timing, kept only when ACT_TIMING_DIR is set (scripts/bench_eval.py).
        self.timing = process_timing("policy")
        self._subscribe(JointState, "joint_states", self._on_joint_states)
        self._subscribe(Int32MultiArray, "reward", self._on_reward)
        self.await_cameras(cameras)
        if want_sim_state:
            self._subscribe(Float64MultiArray, "sim_state", self._on_sim_state)
        self.pub_command = None
        self.create_timer(RESYNC_AFTER_S / 4, guard(self._resync_if_quiet, self.drops, "internal error (resync)"))
        if start:
            self.start()

    def start(self) -> None:
        """Declare `autostart` and, if true, configure and activate now; a failed configure
        then raises its exception (spin_node: one line, exit code 2)."""
        if self.declare_parameter("autostart", True).value:
            self._autostarting = True   # the error is raised, not logged: one line (spin_node)
            try:
                configured = self.trigger_configure()
            finally:
                self._autostarting = False
            if configured != TransitionCallbackReturn.SUCCESS:
                raise self.configure_error or RuntimeError("configure failed")
            self.trigger_activate()

    # Lifecycle ------------------------------------------------------------------------------
    def configure_controller(self) -> None:
        """Subclass hook of `configure`: read the parameters and get ready to answer (raise
        ValueError / FileNotFoundError with a one-line message if they are unusable)."""

    def cleanup_controller(self) -> None:
        """Subclass hook of `cleanup`: let go of what configure made."""

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.configure_error = None
        try:
            self.configure_controller()
        except Exception as exc:  # a bad parameter or checkpoint: the node stays unconfigured
            self.configure_error = exc
            if not self._autostarting:
                self.get_logger().error(f"configure failed: {' '.join(str(exc).split())[:500]}")
            return TransitionCallbackReturn.FAILURE
        if self.pub_command is None:
            self.pub_command = self.create_publisher(JointState, "joint_command", COMMAND_QOS)
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._forget_episode()
        self.active = True
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self._forget_episode()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.cleanup_controller()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        return TransitionCallbackReturn.SUCCESS

    def _forget_episode(self) -> None:
        """Follow no episode: the next complete observation is joined, as at start."""
        self._pending.clear()
        self._outside.clear()
        self._answered = self._episode = None
        self._progress_at = time.monotonic()

    def _subscribe(self, msg_type, topic: str, callback) -> None:
        self.create_subscription(msg_type, topic, guard(callback, self.drops, f"internal error ({topic})"),
                                 CONTROLLER_QOS)

    def await_cameras(self, cameras: Sequence[str]) -> None:
        """Wait for exactly these cameras' images before answering a step (subscribing to any
        not subscribed yet; a camera no longer awaited keeps its subscription, unread)."""
        for cam in cameras:
            if cam not in self._camera_subscriptions:
                self._camera_subscriptions.add(cam)
                self._subscribe(Image, f"camera/{cam}/image_raw", lambda m, c=cam: self._on_image(c, m))
        self.cameras = list(dict.fromkeys(cameras))

    @property
    def refused_messages(self) -> int:
        """How many malformed observation messages were dropped (each kind is also logged)."""
        return sum(n for kind, n in self.drops.counts.items() if kind.startswith("malformed"))

    # Subclass interface ----------------------------------------------------------------
    def reset_episode(self) -> None:
        raise NotImplementedError

    def compute_command(self, episode: int, step: int, qpos: np.ndarray,
                        images: Dict[str, np.ndarray], sim_state: Optional[np.ndarray]) -> np.ndarray:
        raise NotImplementedError

    # Assembly ----------------------------------------------------------------------------
    @staticmethod
    def _key(msg) -> Optional[Key]:
        return messages.header_key(msg)

    def _accepts(self, key: Key) -> bool:
        """The episode rule (module docstring); nothing before the first answer."""
        if self._episode is None:
            return False
        episode, step = key
        if episode == self._episode:
            last = self._answered[1]
            return last < step <= last + PENDING_WINDOW_STEPS
        return episode == self._episode + 1 and step == 0

    def _outside_kind(self, key: Key) -> str:
        episode, step = key
        if episode == self._episode:
            return "stale step" if step <= self._answered[1] else "step beyond the window"
        if episode == self._episode + 1:
            return "next episode not at step 0"
        return "foreign episode"

    def _slot(self, key: Optional[Key], topic: str) -> Optional[dict]:
        """The slot collecting `key`'s messages, or None when the message is dropped."""
        if key is None:
            self.drops.drop(f"malformed {topic}", "frame_id / stamp is no (episode, step)")
            return None
        if key in self._pending or self._accepts(key):
            self._progress_at = time.monotonic()
            return self._pending.setdefault(key, _new_slot())
        if self._episode is not None:
            self.drops.drop(self._outside_kind(key), f"{topic} of episode {key[0]} step {key[1]} while "
                            f"following episode {self._answered[0]} after step {self._answered[1]}")
        if key in self._outside:
            return self._outside[key]
        if len(self._outside) >= MAX_OUTSIDE_KEYS:
            largest = max(self._outside)
            if key > largest:
                return None
            del self._outside[largest]
        return self._outside.setdefault(key, _new_slot())

    # Malformed messages are refused (and logged) before their stamp is looked at, so a bad
    # message is reported whatever step it claims, even one that arrives after that step.
    def _on_joint_states(self, msg: JointState) -> None:
        received = now_ns()
        try:
            qpos = messages.joint_positions_from_msg(msg)
        except messages.MalformedMessage as exc:
            return self.drops.drop("malformed joint_states", str(exc))
        self._fill(self._key(msg), "joint_states", "qpos", qpos, received)

    def _on_image(self, camera: str, msg: Image) -> None:
        received = now_ns()
        try:
            image = messages.image_to_array(msg)
        except messages.MalformedMessage as exc:  # size, encoding, or data length not height*step
            return self.drops.drop(f"malformed {camera} image", str(exc))
        self._fill(self._key(msg), f"{camera} image", ("images", camera), image, received)

    def _on_reward(self, msg: Int32MultiArray) -> None:
        received = now_ns()
        try:
            reward = messages.reward_from_msg(msg)
        except messages.MalformedMessage as exc:
            return self.drops.drop("malformed reward", str(exc))
        self._fill((reward["episode"], reward["step"]), "reward", "done", bool(reward["done"]), received)

    def _on_sim_state(self, msg: Float64MultiArray) -> None:
        received = now_ns()
        try:
            key, state = messages.sim_state_from_msg(msg)
        except messages.MalformedMessage as exc:
            return self.drops.drop("malformed sim_state", str(exc))
        self._fill(key, "sim_state", "sim_state", state, received)

    def _fill(self, key: Optional[Key], topic: str, field, value, received_ns: int = 0) -> None:
        if not self.active:
            self.ignored_inactive += 1
            return
        if self.timing.enabled:
            self.timing.mark(f"policy received {topic}", key, received_ns)
            self.timing.add("policy read messages", key, now_ns() - received_ns)
        slot = self._slot(key, topic)
        if slot is None:
            return
        if isinstance(field, tuple):
            slot[field[0]][field[1]] = value
        else:
            slot[field] = value
        slot["filled_at"] = time.monotonic()
        if not self._complete(key, slot):
            return
        if key in self._pending:
            self._answer(key)
        elif self._episode is None:
            self._adopt(key)  # the first complete observation: join the sim where it is
        else:
            slot["completed_at"] = time.monotonic()

    def _complete(self, key: Key, slot: dict) -> bool:
        images_due = key[1] % self.image_period_steps == 0
        return ("qpos" in slot and "done" in slot
                and (not images_due or all(c in slot["images"] for c in self.cameras))
                and (not self.want_sim_state or "sim_state" in slot))

    # Resync --------------------------------------------------------------------------------
    def _report_missing_images(self, now: float) -> None:
        """Log (once per step, counted as `images not published`) a pending observation that
        has everything but its images for RESYNC_AFTER_S: the sim renders less often than this
        node's `image_period_steps` says (docs/interfaces.md), and the step would wait forever."""
        for (episode, step), slot in self._pending.items():
            if ("qpos" in slot and "done" in slot and not slot["done"] and "images_reported" not in slot
                    and now - slot["filled_at"] >= RESYNC_AFTER_S and not self._complete((episode, step), slot)
                    and (not self.want_sim_state or "sim_state" in slot)):
                slot["images_reported"] = True
                lacking = [c for c in self.cameras if c not in slot["images"]]
                self.drops.drop("images not published", f"episode {episode} step {step} has joint_states "
                                f"but no {', '.join(lacking)} image after {RESYNC_AFTER_S} s: this node awaits "
                                f"images every {self.image_period_steps} step(s); does the sim render less "
                                f"often (its image_period_steps)?")

    def _resync_if_quiet(self) -> None:
        """Follow the smallest complete key kept aside once the followed episode was quiet for
        RESYNC_AFTER_S after that key completed."""
        if not self.active:
            return
        now = time.monotonic()
        self._report_missing_images(now)
        ready = [k for k, s in self._outside.items() if "completed_at" in s
                 and now - max(s["completed_at"], self._progress_at) >= RESYNC_AFTER_S]
        if ready:
            key = min(ready)
            self.resyncs += 1
            self.get_logger().warn(
                f"no observation of episode {self._answered[0]} after step {self._answered[1]} for "
                f"{RESYNC_AFTER_S} s; following episode {key[0]} step {key[1]} instead (resync {self.resyncs})")
            self._adopt(key)

    def _adopt(self, key: Key) -> None:
        self._pending[key] = self._outside.pop(key)
        self._answer(key, adopted=True)

    # Answer ----------------------------------------------------------------------------------
    def _answer(self, key: Key, adopted: bool = False) -> None:
        slot = self._pending.pop(key)
        episode, step = key
        new_episode = episode != self._episode or step == 0
        self._episode, self._answered = episode, key
        self._progress_at = time.monotonic()
        # Everything the rule no longer accepts is moot now. Keys kept aside that the rule now
        # accepts join the pending ones with what they already collected: at a sim's start the
        # latched step 0 of its unused episode 0 and the first step of episode 1 can arrive
        # interleaved, and if (0, 0) completes first, (1, 0)'s earlier messages sit aside;
        # dropping them would leave (1, 0) waiting for messages the sim never repeats.
        # (A key is never in both: the rule changes only here, and this moves every key it
        # now accepts, so later messages of that key go to its one pending slot.)
        self._pending = {k: v for k, v in self._pending.items() if self._accepts(k)}
        for k in [k for k in self._outside if k != key and self._accepts(k)]:
            self._pending[k] = self._outside.pop(k)
            self._pending[k].pop("completed_at", None)
        # After an answer through the rule the followed stream is alive, so complete
        # observations still kept aside are superseded.
        for k in [k for k, s in self._outside.items() if k == key or (not adopted and "completed_at" in s)]:
            del self._outside[k]
        if not slot["done"]:
            self._compute_and_publish(key, slot, new_episode)
        ready = [k for k, s in self._pending.items() if self._complete(k, s)]
        if ready:   # a promoted key that was already complete: answer it now (smallest first)
            self._answer(min(ready))

    def _compute_and_publish(self, key: Key, slot: dict, new_episode: bool) -> None:
        """compute_command for the complete observation `slot` of `key` (after reset_episode if
        `new_episode`) and publish the command; a failure is logged and counted."""
        episode, step = key
        started = now_ns()
        try:
            if new_episode:
                self.reset_episode()
            command = self.compute_command(episode, step, slot["qpos"], slot["images"], slot.get("sim_state"))
        except Exception as exc:  # visible (log + counter), and the step stays unanswered
            if not self.failures.counts:
                self.get_logger().error(f"policy failed at episode {episode} step {step}:\n"
                                        f"{traceback.format_exc()}")
            self.failures.drop("policy failed", f"episode {episode} step {step}: {type(exc).__name__}: "
                               f"{' '.join(str(exc).split())}")
            return
        computed = now_ns()
        data = cdr.command_cdr(episode, step, command)   # messages.command_msg's fields, as bytes
        self.timing.mark("policy publishes command", key)
        self.pub_command.publish(data)
        if self.timing.enabled:
            self.timing.add("policy compute", key, computed - started)
            self.timing.add("policy publish", key, now_ns() - computed)

    def close(self) -> None:
        """Log what was dropped (spin_node calls this on shutdown)."""
        if self.drops.counts or self.failures.counts or self.resyncs:
            self.get_logger().info(f"dropped: {self.drops.summary()}; failures: {self.failures.summary()}; "
                                   f"resyncs: {self.resyncs}")
        self.timing.write()
