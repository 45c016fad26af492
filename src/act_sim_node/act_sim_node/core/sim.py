"""The simulated ALOHA tasks: reset to a pose, step with a 14-d joint command, observe.

`AlohaSim` is the joint-space scene that policies are evaluated in; `AlohaEESim` is the
end-effector (mocap) scene the scripted demonstrations are generated in. Both are plain
Python around MuJoCo: no ROS, no clocks, no global state. Same pose + same commands gives
bit-identical states and images, in one process or another.
"""
from __future__ import annotations

import dataclasses
from typing import Dict, Optional

import mujoco
import numpy as np

from . import constants as C
from .config import SimConfig
from .fixed_order import normalized
from .poses import validate_initial_pose
from .render import CameraRenderer
from .rewards import contact_pairs
from .scenes import load_model
from .tasks import get_task

#: What `full_state` captures: time, qpos, qvel, act, ctrl, mocap, warm-start... everything
#: MuJoCo needs to continue a simulation bit-identically.
FULL_STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION


@dataclasses.dataclass
class Observation:
    """What the simulation shows after reset (step 0) or after control step `step`.

    Attributes:
        step: control step index k; sim time is k * CONTROL_PERIOD_S.
        qpos: (14,) float64 joint positions, rad; grippers normalized (0 closed, 1 open).
        qvel: (14,) float64 joint velocities, rad/s; grippers normalized per second.
        images: {camera: (H, W, 3) uint8 RGB}; {} at a step the config does not render
            (SimConfig.image_period_steps).
        reward: reward stage 0-4 of the current state (the task's reward_fn).
        max_reward: maximum reward over steps 1..k (0 at reset: the reset state never counts).
    """

    step: int
    qpos: np.ndarray
    qvel: np.ndarray
    images: Dict[str, np.ndarray]
    reward: int
    max_reward: int

    @property
    def time_s(self) -> float:
        return self.step * C.CONTROL_PERIOD_S


class _AlohaScene:
    """Shared reset/observe/render logic of the two scene variants.

    Attributes:
        task: the task name (config.task); spec: its registry entry (tasks.Task).
    """

    end_effector = False

    def __init__(self, config: SimConfig):
        self.config = config
        self.task = config.task
        self.spec = get_task(self.task)
        self.model = load_model(self.spec, end_effector=self.end_effector)
        self.data = mujoco.MjData(self.model)
        self._reward_fn = self.spec.reward_fn
        self._renderer: Optional[CameraRenderer] = None
        if config.cameras:
            self._renderer = CameraRenderer(
                self.model, config.cameras, config.image_height_px, config.image_width_px,
                shadows=config.render_shadows, offscreen_samples=config.render_offscreen_samples)
        self.step_index = 0
        self.max_reward = 0
        self.initial_pose: Optional[np.ndarray] = None

    # ----------------------------------------------------------------- reset
    def _reset_robot(self) -> None:
        raise NotImplementedError

    def reset(self, initial_pose) -> Observation:
        """Start an episode with the objects at `initial_pose` ((pose_length,), see poses.py).

        Raises PoseError for a malformed or out-of-range pose, leaving the state unchanged.
        """
        pose = validate_initial_pose(self.task, initial_pose)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:C.ROBOT_QPOS_SIZE] = np.array(C.START_ARM_POSE * 2)
        self._reset_robot()
        self.data.qpos[self.spec.object_qpos_slice] = pose
        mujoco.mj_forward(self.model, self.data)
        self.initial_pose = pose
        self.step_index = 0
        self.max_reward = 0
        return self.observe()

    # --------------------------------------------------------------- observe
    def joint_positions(self) -> np.ndarray:
        """(14,) joint positions: arm joints in rad, grippers normalized."""
        q = self.data.qpos
        return np.concatenate([
            q[0:6], [C.normalize_gripper_position(q[6])],
            q[8:14], [C.normalize_gripper_position(q[14])],
        ])

    def joint_velocities(self) -> np.ndarray:
        """(14,) joint velocities: arm joints in rad/s, grippers normalized per second."""
        v = self.data.qvel
        return np.concatenate([
            v[0:6], [C.normalize_gripper_velocity(v[6])],
            v[8:14], [C.normalize_gripper_velocity(v[14])],
        ])

    def joint_efforts(self) -> np.ndarray:
        """(14,) actuator forces on the joints: arms in N m, grippers (one finger) in N."""
        f = self.data.qfrc_actuator
        return np.concatenate([f[0:7], f[8:15]])

    def reward(self) -> int:
        return self._reward_fn(contact_pairs(self.model, self.data))

    def render(self) -> Dict[str, np.ndarray]:
        return self._renderer.render(self.data) if self._renderer is not None else {}

    def step_images(self) -> Dict[str, np.ndarray]:
        """The current step's images: rendered at the steps `config.renders_at`, {} otherwise."""
        return self.render() if self.config.renders_at(self.step_index) else {}

    def observe(self) -> Observation:
        return Observation(step=self.step_index, qpos=self.joint_positions(),
                           qvel=self.joint_velocities(), images=self.step_images(),
                           reward=self.reward() if self.step_index > 0 else 0,
                           max_reward=self.max_reward)

    def full_state(self) -> np.ndarray:
        """(n,) float64 MuJoCo integration state (mjSTATE_INTEGRATION) of the current step."""
        state = np.empty(mujoco.mj_stateSize(self.model, FULL_STATE_SPEC))
        mujoco.mj_getState(self.model, self.data, state, FULL_STATE_SPEC)
        return state

    def object_poses(self) -> np.ndarray:
        """(pose_length,) current object poses (xyz m + quat wxyz), in pose order."""
        return self.data.qpos[self.spec.object_qpos_slice].copy()

    # ------------------------------------------------------------------ step
    def _apply(self, command: np.ndarray) -> None:
        raise NotImplementedError

    def _advance(self, command: np.ndarray) -> Observation:
        if self.initial_pose is None:
            raise RuntimeError("reset() must be called before step()")
        self._apply(command)
        mujoco.mj_step(self.model, self.data, nstep=C.PHYSICS_STEPS_PER_CONTROL)
        # Recompute derived quantities (contacts) of the new state; no state is changed.
        mujoco.mj_forward(self.model, self.data)
        self.step_index += 1
        reward = self.reward()
        self.max_reward = max(self.max_reward, reward)
        return Observation(step=self.step_index, qpos=self.joint_positions(),
                           qvel=self.joint_velocities(), images=self.step_images(),
                           reward=reward, max_reward=self.max_reward)

    @property
    def done(self) -> bool:
        return self.step_index >= self.config.episode_steps

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class CommandError(ValueError):
    """A joint command that cannot be applied (wrong length or non-finite values)."""


def check_joint_command(command) -> np.ndarray:
    """Validate a 14-d joint command; returns it as (14,) float64 or raises CommandError."""
    try:
        arr = np.asarray(command, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise CommandError("joint command is not a list of numbers") from None
    if arr.size != C.N_JOINTS:
        raise CommandError(f"joint command needs {C.N_JOINTS} values, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise CommandError(f"joint command has non-finite values: {arr.tolist()}")
    return arr


class AlohaSim(_AlohaScene):
    """Joint-space ALOHA scene: position-controlled arms, 14-d commands.

    A command is (14,): per arm 6 joint targets (rad) then the normalized gripper target
    (0 closed, 1 open), left arm first. One `step` = 10 physics steps = 0.02 s.
    """

    def _reset_robot(self) -> None:
        # One position actuator per robot joint, in qpos order.
        self.data.ctrl[:C.ROBOT_QPOS_SIZE] = np.array(C.START_ARM_POSE * 2)

    def _apply(self, command: np.ndarray) -> None:
        left_finger = C.unnormalize_gripper_position(command[6])
        right_finger = C.unnormalize_gripper_position(command[13])
        self.data.ctrl[:C.ROBOT_QPOS_SIZE] = np.concatenate([
            command[0:6], [left_finger, -left_finger], command[7:13], [right_finger, -right_finger]])

    def step(self, command) -> Observation:
        """Apply a (14,) joint command for one control step; raises CommandError if malformed."""
        return self._advance(check_joint_command(command))


class AlohaEESim(_AlohaScene):
    """End-effector ALOHA scene: each gripper welded to a mocap body.

    A command is (16,): per arm mocap xyz (m), mocap quaternion (w, x, y, z), normalized
    gripper target; left arm first.
    """

    end_effector = True

    def _reset_robot(self) -> None:
        self.data.mocap_pos[0] = C.MOCAP_LEFT_START_XYZ
        self.data.mocap_quat[0] = C.MOCAP_START_QUAT
        self.data.mocap_pos[1] = C.MOCAP_RIGHT_START_XYZ
        self.data.mocap_quat[1] = C.MOCAP_START_QUAT
        closed = C.PUPPET_GRIPPER_POSITION_CLOSE_M
        self.data.ctrl[:4] = [closed, -closed, closed, -closed]

    def gripper_commands(self) -> np.ndarray:
        """(2,) the normalized gripper targets last applied (left, right)."""
        return C.normalize_gripper_position(self.data.ctrl[[0, 2]])

    def _apply(self, command: np.ndarray) -> None:
        self.data.mocap_pos[0] = command[0:3]
        self.data.mocap_quat[0] = normalized(command[3:7])
        self.data.mocap_pos[1] = command[8:11]
        self.data.mocap_quat[1] = normalized(command[11:15])
        left_finger = C.unnormalize_gripper_position(command[7])
        right_finger = C.unnormalize_gripper_position(command[15])
        self.data.ctrl[:4] = [left_finger, -left_finger, right_finger, -right_finger]

    def step(self, command) -> Observation:
        """Apply a (16,) end-effector command for one control step; CommandError if malformed."""
        arr = np.asarray(command, dtype=np.float64).reshape(-1)
        if arr.size != C.EE_COMMAND_SIZE or not np.all(np.isfinite(arr)):
            raise CommandError(f"end-effector command needs {C.EE_COMMAND_SIZE} finite values")
        return self._advance(arr)
