"""`policy`: serves an ACT checkpoint as a lockstep ROS 2 controller of the sim node.

    ros2 run act_policy_node policy --ros-args -p checkpoint:=runs/x/best \
        -p execution:=temporal_ensemble -p ensemble_k:=0.01 -p device:=cpu

Parameters: checkpoint (our path stem, or a LeRobot pretrained_model folder: docs/lerobot.md);
execution (chunked | temporal_ensemble), n_action_steps
(chunked; 0 = chunk size) and ensemble_k - the ExecutionConfig fields, declared with its
defaults (`ExecutionConfig().to_ros_params()`) and read back with `from_ros_params`; device
(cpu | cuda); num_threads (CPU intra-op threads, 1..MAX_POLICY_THREADS: part of the numerics, so commands are
bit-identical to the in-process policy at the same count, and 1 and 2 threads differ in the
last bits; an experiment arm's `num_threads`); torch_compile (eager | inductor_frozen: the model
query compiled by torch.compile with freezing, CPU only, compiled before the node serves - up
to a minute for the cpu preset on 2 cores; part of the numerics too, an arm's `torch_compile`);
image_period_steps (the sim's: images arrive at the steps divisible by it only, so the node
waits for them only there; refused unless it divides the policy's query period); numerics
(portable | native, default $ACT_NUMERICS or portable: the float32 kernels, core/numerics.py;
applied before torch is loaded, which this module therefore imports only then, and checked
against what the libraries report before the node serves).
A bad checkpoint or setting: one line, exit 2. Managed (lifecycle) with `autostart:=false`:
configure loads the checkpoint the parameters name then, cleanup lets it go, so one process
serves checkpoint after checkpoint (numerics stays the process's).
"""
from __future__ import annotations

from act_sim_node.contract.spin import spin_node
from act_sim_node.contract.timing import now_ns

from .core import numerics
from .core.execution import ExecutionConfig, check_num_threads, check_torch_compile
from .lockstep import LockstepController


class ActPolicyNode(LockstepController):
    def __init__(self):
        super().__init__("act_policy", start=False)
        self.profile = self.declare_parameter("numerics", numerics.requested_profile()).value
        numerics.apply(self.profile)      # before torch loads its kernels: once per process
        self.declare_parameter("checkpoint", "")
        for name, default in ExecutionConfig().to_ros_params().items():
            self.declare_parameter(name, default)
        self.declare_parameter("device", "cpu")
        self.declare_parameter("num_threads", 1)
        self.declare_parameter("torch_compile", "eager")
        self.declare_parameter("image_period_steps", 1)
        self.policy = None
        self._timing_key = None
        self.start()

    def configure_controller(self) -> None:
        """Load, check and warm up the checkpoint the parameters name (one-line errors)."""
        import torch

        from .core.checkpoint import CheckpointError
        from .core.policy_loader import load_policy

        value = lambda name: self.get_parameter(name).value   # noqa: E731
        if value("numerics") != self.profile:
            raise ValueError(f"parameter numerics: {value('numerics')!r} after the process started with "
                             f"{self.profile!r}; the float32 kernels are chosen once per process (start a new node)")
        checkpoint = value("checkpoint")
        execution = ExecutionConfig.from_ros_params({name: value(name) for name in ExecutionConfig().to_ros_params()})
        if not checkpoint:
            raise CheckpointError("parameter 'checkpoint' is required (path of a checkpoint stem "
                                  "or of a LeRobot pretrained_model folder)")
        try:
            torch.set_num_threads(check_num_threads(value("num_threads")))
            check_torch_compile(value("torch_compile"))
        except ValueError as exc:
            raise ValueError(f"parameter {exc}") from None
        policy = load_policy(checkpoint, execution=execution, device=value("device"))  # ours or LeRobot's
        image_period = value("image_period_steps")
        try:
            policy.check_image_period(image_period)
        except ValueError as exc:
            raise ValueError(f"parameter {exc}") from None
        policy.compile_model(value("torch_compile"))    # before the first step arrives
        self.kernels = numerics.check(self.profile)
        self.execution, self.policy, self.image_period_steps = execution, policy, image_period
        self.await_cameras(policy.camera_names)
        if self.timing.enabled:  # split `compute` into the model query and the rest
            policy.model_query = self._timed(policy.model_query)
        self.get_logger().info(
            f"serving {checkpoint} (sha256 {policy.sha256[:12]}, variant "
            f"{policy.config.variant}) with {execution.mode} (n_action_steps "
            f"{execution.n_action_steps}, ensemble_k {execution.ensemble_k}); "
            f"cameras {policy.camera_names} (every {image_period} step(s)); "
            f"num_threads {torch.get_num_threads()}; "
            f"torch_compile {policy.torch_compile}; numerics {self.profile} (torch "
            f"{self.kernels['torch_cpu_capability']}, oneDNN {self.kernels['onednn_isa']}, MKL CNR "
            f"{self.kernels['mkl_cnr']})")

    def cleanup_controller(self) -> None:
        self.policy = None

    def _timed(self, predict_chunk):
        def timed_predict_chunk(*args, **kwargs):
            started = now_ns()
            chunk = predict_chunk(*args, **kwargs)
            self.timing.add("policy model", self._timing_key, now_ns() - started)
            return chunk
        return timed_predict_chunk

    def reset_episode(self) -> None:
        self.policy.reset()

    def compute_command(self, episode, step, qpos, images, sim_state):
        self._timing_key = (episode, step)
        return self.policy.act(qpos, images)


def main(args=None) -> int:
    return spin_node(ActPolicyNode, "policy", args,
                     config_errors=(ValueError, FileNotFoundError))   # CheckpointError, NumericsError too


if __name__ == "__main__":
    raise SystemExit(main())
