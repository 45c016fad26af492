"""`act-eval run`: replay a pose suite across arms and seeds through the ROS 2 nodes.

Layering: `run_episode` (one reset + lockstep episode, recorded) -> `run_experiment` (the
grid: one sim process, one policy process per (arm, seed), resumable) -> `run_main` (CLI).
The runner never computes a command itself: it starts (or, with --attach, finds) the nodes,
sets each pose, resets the sim, and records what crosses ROS until the episode is done.
Finished episodes are skipped on a rerun; unfinished ones leave no bag and are redone.
"""
from __future__ import annotations

import functools
import json
import os
import pathlib
import signal
import subprocess
import time
from typing import Dict, List, Optional, Sequence

import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from std_srvs.srv import Trigger

from act_sim_node.core.config import load_sim_config
from act_sim_node.core.provenance import code_revision

from .core.bagfile import is_finished_episode, remove_staging, write_episode_bag
from .core.experiment import (episode_grid, episode_relpath, experiment_hash, load_experiment,
                              load_experiment_suite, parse_overrides, resolve_path)
from .core.scoring import score_episode
from .launch import NodeProcess, claim_ros_domain_id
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


class Controller:
    """Parameter + reset service calls to the sim, spinning the recorder meanwhile."""

    def __init__(self, recorder: EpisodeRecorder, sim_node_name: str = "act_sim"):
        self.recorder = recorder
        self.executor = SingleThreadedExecutor(context=recorder.context)
        self.executor.add_node(recorder)
        self.reset_client = recorder.create_client(Trigger, "reset")
        self.param_client = recorder.create_client(SetParameters, f"/{sim_node_name}/set_parameters")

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
        return json.loads(reply.message)


def run_episode(controller: Controller, pose, steps: int, processes: List[NodeProcess],
                first_step_timeout_s: float = FIRST_STEP_TIMEOUT_S,
                step_timeout_s: float = HANG_TIMEOUT_S, on_connected=None) -> dict:
    """Reset the sim to `pose` and record until step `steps` is observed.

    Returns the recorder's data for the episode plus "episode" (its id) and "wall_time_s".
    Raises EpisodeFailed if a process dies or no message arrives for `step_timeout_s`.
    """
    recorder = controller.recorder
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
    controller.set_pose(pose)
    started = time.monotonic()
    info = controller.reset()
    episode = int(info["episode"])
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
            raise EpisodeFailed(f"no progress for {limit} s at step {seen_steps - 1} of episode "
                                f"{episode}; missing {recorder.missing(episode, steps)}")
    data = recorder.take(episode)
    data.update(episode=episode, wall_time_s=round(time.monotonic() - started, 3))
    return data


def _policy_params(arm, seed: int, task: str, steps: int) -> Dict[str, object]:
    if arm.policy == "scripted":
        return {"task": task, "episode_length_steps": steps}
    return {"checkpoint": str(resolve_path(arm.checkpoints[seed])), "execution": arm.execution,
            "n_action_steps": int(arm.n_action_steps or 0), "ensemble_k": float(arm.ensemble_k),
            "device": arm.device, "num_threads": 1}


@functools.lru_cache(maxsize=None)
def _checkpoint_sha256_of(path: str) -> str:
    from act_policy_node.core.checkpoint import checkpoint_sha256

    return checkpoint_sha256(path)


def _checkpoint_sha256(arm, seed: int) -> Optional[str]:
    if arm.policy == "scripted":
        return None
    return _checkpoint_sha256_of(str(resolve_path(arm.checkpoints[seed])))


class NodeManager:
    """The sim process and the current policy process of a run, (re)started on demand."""

    def __init__(self, cfg, suite, steps: int, env: Dict[str, str], logs: pathlib.Path, first_pose):
        self.cfg, self.steps, self.env, self.logs = cfg, steps, env, logs
        self.first_pose = list(first_pose)
        self.arms = {a.name: a for a in cfg.arms}
        self.sim: Optional[NodeProcess] = None
        self.policy: Optional[NodeProcess] = None
        self.current = None
        self.starts = 0
        #: True until a node started last has served one whole episode: its first step may
        #: include checkpoint loading, so it gets FIRST_STEP_TIMEOUT_S instead of HANG_TIMEOUT_S.
        self.fresh = True

    @property
    def processes(self) -> List[NodeProcess]:
        return [p for p in (self.sim, self.policy) if p is not None]

    def use(self, arm_name: str, seed: int) -> None:
        """Make sure the sim runs and the policy process serves (arm, seed)."""
        if self.sim is None:
            self.sim = NodeProcess("act_sim_node", "sim", {
                "config": str(resolve_path(self.cfg.sim_config)), "task": self.cfg.task,
                "episode_length_steps": self.steps, "initial_pose": self.first_pose},
                self.logs / f"sim.{self.starts}.log", self.env)
            self.starts += 1
            self.fresh = True
        if self.current != (arm_name, seed):
            if self.policy is not None:
                self.policy.stop()
            arm = self.arms[arm_name]
            exe = "scripted_policy" if arm.policy == "scripted" else "policy"
            self.policy = NodeProcess("act_policy_node", exe, _policy_params(arm, seed, self.cfg.task, self.steps),
                                      self.logs / f"{arm_name}_seed{seed}.{self.starts}.log", self.env)
            self.starts += 1
            self.fresh = True
            self.current = (arm_name, seed)

    def remember_shm(self) -> None:
        for proc in self.processes:
            proc.remember_shm()

    def restart(self) -> None:
        """Kill both (a dead or hung one and its partner, whose episode state is now stale);
        the next `use` starts fresh ones. Orphaned shared-memory files are removed."""
        for proc in self.processes:
            proc.kill()
        self.sim = self.policy = self.current = None

    def stop(self) -> None:
        for proc in self.processes:
            proc.stop()
        self.sim = self.policy = self.current = None


def _write_experiment_record(cfg, folder: pathlib.Path) -> None:
    """bags/<experiment>/experiment.json: the resolved config and its hash. A rerun must use
    the same config: a different one under the same name would mix results, so it is refused."""
    record = {"experiment_hash": experiment_hash(cfg), **cfg.to_dict()}
    path = folder / "experiment.json"
    if path.is_file():
        old = json.loads(path.read_text())
        if old.get("experiment_hash") != record["experiment_hash"]:
            raise ValueError(f"{folder} holds episodes of a different config named {cfg.name!r} "
                             f"(hash {str(old.get('experiment_hash'))[:12]}); rename the experiment "
                             f"or use another --bags folder")
        return
    folder.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")


def selected_grid(cfg, suite, only_arms=None, only_seeds=None) -> list:
    """The experiment's grid restricted to the arms / training seeds given (None = all)."""
    return [e for e in episode_grid(cfg, suite)
            if (only_arms is None or e.arm in only_arms) and (only_seeds is None or e.seed in only_seeds)]


def run_experiment(cfg, suite, bags_root, attach: bool = False, progress: bool = True,
                   only_arms: Optional[Sequence[str]] = None, only_seeds: Optional[Sequence[int]] = None,
                   shard: Optional[tuple] = None) -> dict:
    """Run every unfinished (arm, seed, pose) of the grid; returns counts.

    Without `attach`, starts `act_sim_node sim` once and `act_policy_node policy` (or
    `scripted_policy`) per (arm, seed), in a ROS domain of this run's own. With `attach`,
    drives the nodes already running in the current ROS_DOMAIN_ID (one arm and seed).
    """
    from tqdm import tqdm

    bags_root = pathlib.Path(bags_root)
    sim_cfg = load_sim_config(resolve_path(cfg.sim_config), {"task": cfg.task})
    steps = int(cfg.episode_length_steps or sim_cfg.episode_steps)
    grid = selected_grid(cfg, suite, only_arms, only_seeds)
    if shard is not None:   # worker i of n takes every n-th cell (in grid order)
        grid = [e for j, e in enumerate(grid) if j % shard[1] == shard[0]]
    todo = [e for e in grid if not is_finished_episode(bags_root / episode_relpath(cfg.name, *e))]
    for folder in {(bags_root / episode_relpath(cfg.name, *e)).parent for e in todo}:
        remove_staging(folder)  # leftovers of an interrupted run never count
    summary = {"grid": len(grid), "skipped": len(grid) - len(todo), "recorded": 0, "bags": str(bags_root / cfg.name)}
    if not todo:
        return summary
    _write_experiment_record(cfg, bags_root / cfg.name)
    env = dict(os.environ)
    # Discovery stays on this host unless the user widened it on purpose (docs/interfaces.md).
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if not attach:
        env["ROS_DOMAIN_ID"] = str(claim_ros_domain_id())
    logs = bags_root / cfg.name / "logs"
    # A context of its own: the runner can live in a process that also uses rclpy otherwise.
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env.get("ROS_DOMAIN_ID", 0)))
    arms = {a.name: a for a in cfg.arms}
    exp_hash, revision = experiment_hash(cfg), code_revision(mark_dirty=False)  # audit wants a bare sha
    nodes = NodeManager(cfg, suite, steps, env, logs, suite["poses"][todo[0].pose_index])
    try:
        recorder = EpisodeRecorder(sim_cfg.cameras, cfg.record_images, cfg.record_every_k, context=context)
        controller = Controller(recorder)
        bar = tqdm(total=len(todo), desc=f"{cfg.name}", unit="ep", disable=not progress)
        for e in todo:
            arm = arms[e.arm]
            pose = suite["poses"][e.pose_index]
            for attempt in range(1, MAX_EPISODE_ATTEMPTS + 1):
                try:
                    if not attach:
                        nodes.use(e.arm, e.seed)
                    first_step_s = FIRST_STEP_TIMEOUT_S if nodes.fresh else HANG_TIMEOUT_S
                    data = run_episode(controller, pose, steps, nodes.processes, first_step_timeout_s=first_step_s,
                                       on_connected=nodes.remember_shm)
                    nodes.fresh = False
                    break
                except EpisodeFailed as exc:
                    where = f"{e.arm} seed {e.seed} pose {e.pose_index}"
                    if attempt == MAX_EPISODE_ATTEMPTS or attach:
                        raise EpisodeFailed(f"{where}: failed {attempt} time(s), giving up; last: "
                                            f"{' '.join(str(exc).split())[:300]}") from None
                    bar.write(f"{where}: {' '.join(str(exc).split())[:200]}; discarded, restarting the "
                              f"nodes and rerunning it (attempt {attempt + 1} of {MAX_EPISODE_ATTEMPTS})")
                    summary["restarts"] = summary.get("restarts", 0) + 1
                    if not isinstance(exc, IncompleteRecording):
                        nodes.restart()
                    recorder.clear()
            rewards = [int(data["rewards"][k]["reward"]) for k in range(1, steps + 1)]
            score = score_episode(rewards)
            episode = {
                "format": "act-episode/1", "experiment": cfg.name, "experiment_hash": exp_hash,
                "task": cfg.task, "arm": e.arm, "seed": e.seed, "pose_index": e.pose_index,
                "initial_pose": [float(v) for v in pose], "pose_suite": cfg.pose_suite,
                "pose_suite_hash": suite["content_hash"], "policy": arm.policy,
                "checkpoint": arm.checkpoints.get(e.seed) if arm.policy != "scripted" else None,
                "checkpoint_sha256": _checkpoint_sha256(arm, e.seed),
                "execution": arm.execution if arm.policy != "scripted" else "scripted",
                "n_action_steps": arm.n_action_steps, "ensemble_k": arm.ensemble_k,
                "episode_length_steps": steps, "code_revision": revision, "rewards": rewards,
                "max_reward": score["max_reward"], "success": score["success"],
                "stages_reached": score["stages_reached"], "wall_time_s": data["wall_time_s"],
                "sim_episode_id": data["episode"], "record_images": cfg.record_images,
                "record_every_k": cfg.record_every_k, "frame_sha256": {
                    cam: [hashes.get(k) for k in range(steps + 1)] for cam, hashes in data["frame_sha256"].items()},
                "sim_config": sim_cfg.to_dict(),
            }
            messages = sorted(data["messages"], key=lambda m: m[2])
            write_episode_bag(bags_root / episode_relpath(cfg.name, *e), messages, episode)
            summary["recorded"] += 1
            bar.update(1)
            bar.set_postfix(arm=e.arm, seed=e.seed, success=score["success"])
        bar.close()
    finally:
        nodes.stop()
        if context.ok():
            context.shutdown()
    return summary


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _parse_shard(text: Optional[str]):
    if text is None:
        return None
    index, sep, count = text.partition("/")
    if not sep or not index.isdigit() or not count.isdigit() or not 0 <= int(index) < int(count):
        raise ValueError(f"--shard {text!r}: expected I/N with 0 <= I < N")
    return int(index), int(count)


def run_workers(args, cfg, suite, bags_root: pathlib.Path, workers: int) -> dict:
    """`--workers N`: N `act-eval run --shard i/N` processes, each claiming a ROS domain of its
    own and starting its own sim and policy nodes. The grid cells are disjoint, and episodes
    are deterministic, so the bags equal those of one worker."""
    import sys

    from tqdm import tqdm

    only_arms, only_seeds = getattr(args, "arm", None), getattr(args, "seed", None)
    grid = selected_grid(cfg, suite, only_arms, only_seeds)
    _write_experiment_record(cfg, bags_root / cfg.name)
    base = [sys.executable, "-m", "act_eval_orchestrator.cli", "run", str(args.config), "--bags", str(bags_root),
            "--no-report", "--quiet"] + [f"--set={item}" for item in (getattr(args, "set", None) or [])]
    base += [f"--arm={a}" for a in only_arms or []] + [f"--seed={k}" for k in only_seeds or []]
    logs = bags_root / cfg.name / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    def done() -> int:
        return sum(is_finished_episode(bags_root / episode_relpath(cfg.name, *e)) for e in grid)

    finished_before = done()
    children = []
    try:
        for i in range(workers):
            log = open(logs / f"worker{i}.log", "w")
            children.append((subprocess.Popen(base + ["--shard", f"{i}/{workers}"], stdout=log,
                                              stderr=subprocess.STDOUT), log))
        with tqdm(total=len(grid), initial=done(), desc=f"{cfg.name} x{workers}", unit="ep",
                  disable=getattr(args, "quiet", False)) as bar:
            while any(p.poll() is None for p, _ in children):
                time.sleep(0.5)
                bar.update(done() - bar.n)
        failed = [i for i, (p, _) in enumerate(children) if p.returncode != 0]
        if failed:
            tail = (logs / f"worker{failed[0]}.log").read_text().strip().splitlines()[-1:]
            raise EpisodeFailed(f"worker {failed[0]} failed: {' '.join(tail)}")
    finally:
        for proc, log in children:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
            log.close()
    return {"grid": len(grid), "skipped": finished_before, "recorded": done() - finished_before,
            "bags": str(bags_root / cfg.name)}


def run_main(args) -> int:
    """CLI entry (`act-eval run CONFIG [--attach --arm A --seed S] [--bags DIR] [--set k=v]`)."""
    only_arms, only_seeds = getattr(args, "arm", None), getattr(args, "seed", None)
    cfg = load_experiment(args.config, parse_overrides(getattr(args, "set", None)),
                          arms=only_arms, seeds=only_seeds)
    suite = load_experiment_suite(cfg)
    bags_root = pathlib.Path(args.bags) if getattr(args, "bags", None) else resolve_path("bags")
    attach = bool(getattr(args, "attach", False))
    if attach and len({(e.arm, e.seed) for e in selected_grid(cfg, suite, only_arms, only_seeds)}) > 1:
        raise ValueError("--attach drives the nodes you started: name the one --arm and --seed they serve")
    started = time.time()
    # SIGTERM behaves like Ctrl-C: nodes are stopped, only complete bags remain.
    signal.signal(signal.SIGTERM, _interrupt)
    workers = int(getattr(args, "workers", 1) or 1)
    if workers > 1:
        if attach:
            raise ValueError("--workers starts its own nodes; it cannot be combined with --attach")
        summary = run_workers(args, cfg, suite, bags_root, workers)
    else:
        summary = run_experiment(cfg, suite, bags_root, attach=attach, only_arms=only_arms, only_seeds=only_seeds,
                                 progress=not getattr(args, "quiet", False),
                                 shard=_parse_shard(getattr(args, "shard", None)))
    print(f"{cfg.name}: recorded {summary['recorded']} episode(s), skipped {summary['skipped']} "
          f"already finished, of {summary['grid']} in {time.time() - started:.0f} s -> {summary['bags']}")
    if not getattr(args, "no_report", False):
        from .core.report import build_results, write_report

        folder = pathlib.Path(summary["bags"])
        results = build_results([folder], warn=lambda m: print(f"act-eval run: warning: {m}"))
        json_path, md_path, png_path = write_report(results, folder)
        print(md_path.read_text(encoding="utf-8").split("\n## Per seed")[0].rstrip())
        print(f"\nreport: {md_path}\nresults: {json_path}\nplot: {png_path}")
    return 0
