"""The many episodes of one run: the grid of (arm, seed, pose), resumable, through one set of nodes.

Middle layer of `act-eval run` (LeRobot's `eval_policy`): `Selection` says which cells of the
experiment's grid a process runs (arms, training seeds, a shard); `run_experiment` starts one
sim process and one policy process per (arm, seed) in a ROS domain of its own (or drives
nodes the user started, `attach`), runs every unfinished cell with `episode.run_episode`,
retries failed episodes on fresh nodes and writes each as a bag. Finished episodes are
skipped on a rerun; unfinished ones left only a `.staging-*` folder, removed here.
"""
from __future__ import annotations

import dataclasses
import functools
import os
import pathlib
import time
from typing import Callable, Dict, List, Optional, Tuple

import rclpy

from act_policy_node.core import numerics
from act_policy_node.core.host import this_host
from act_sim_node.core.config import load_sim_config
from act_sim_node.core.provenance import code_revision

from .core.bagfile import is_finished_episode, remove_staging, write_episode_bag
from .core.episode_record import FORMAT, EpisodeRecordError, make_episode_record, read_episode_record
from .core.experiment import (Episode, episode_grid, episode_relpath, experiment_hash, resolve_path,
                              selected_pose_indices)
from .core.experiment_record import check_experiment_record, write_experiment_record
from .core.policy_kinds import policy_kind
from .core.scoring import score_episode
from .episode import (FIRST_STEP_TIMEOUT_S, HANG_TIMEOUT_S, MAX_EPISODE_ATTEMPTS, TORCH_COMPILE_ALLOWANCE_S, Controller,
                      EpisodeFailed, IncompleteRecording, run_episode)
from .launch import DomainLock, NodeProcess, claim_ros_domain, remove_orphaned_shm
from .recorder import EpisodeRecorder


@dataclasses.dataclass(frozen=True)
class Shard:
    """Worker `index` of `count` runs the cells j with j % count == index (in grid order)."""

    index: int
    count: int

    def __post_init__(self):
        if not 0 <= self.index < self.count:
            raise ValueError(f"shard {self.index}/{self.count}: expected I/N with 0 <= I < N")

    @classmethod
    def parse(cls, text: str) -> "Shard":
        """From "I/N" (the --shard option); ValueError (one line) otherwise."""
        index, sep, count = str(text).partition("/")
        if not sep or not index.isdigit() or not count.isdigit() or not 0 <= int(index) < int(count):
            raise ValueError(f"--shard {text!r}: expected I/N with 0 <= I < N")
        return cls(int(index), int(count))


@dataclasses.dataclass(frozen=True)
class Selection:
    """Which cells of the grid to run: arms, training seeds and poses (None = all), then a
    shard. `poses` (pose indices) is how --stop-when-decided runs one round at a time."""

    arms: Optional[Tuple[str, ...]] = None
    seeds: Optional[Tuple[int, ...]] = None
    shard: Optional[Shard] = None
    poses: Optional[Tuple[int, ...]] = None
    #: Only these cells (a local worker's block: workers.py), None = no such limit.
    only: Optional[Tuple[Episode, ...]] = None

    def cells(self, cfg, suite) -> List[Episode]:
        """The selected cells, in grid order (see core/experiment.py `episode_grid`)."""
        only = None if self.only is None else set(self.only)
        grid = [e for e in episode_grid(cfg, suite)
                if (self.arms is None or e.arm in self.arms) and (self.seeds is None or e.seed in self.seeds)
                and (self.poses is None or e.pose_index in self.poses) and (only is None or e in only)]
        if self.shard is not None:
            grid = [e for j, e in enumerate(grid) if j % self.shard.count == self.shard.index]
        return grid


def episode_folder(bags_root, cfg, cell: Episode) -> pathlib.Path:
    """bags_root/<experiment>/<arm>/seed<k>/pose<i>."""
    return pathlib.Path(bags_root) / episode_relpath(cfg.name, *cell)


def unfinished(cells: List[Episode], bags_root, cfg) -> List[Episode]:
    """The cells that have no finished bag yet."""
    return [e for e in cells if not is_finished_episode(episode_folder(bags_root, cfg, e))]


def remove_stale_staging(cells: List[Episode], bags_root, cfg) -> None:
    """Drop the `.staging-*` leftovers of interrupted writes beside these cells (never a
    finished bag). Only while no other process of this run writes there."""
    for folder in {episode_folder(bags_root, cfg, e).parent for e in cells}:
        remove_staging(folder)


@functools.lru_cache(maxsize=None)
def _checkpoint_sha256_of(path: str) -> str:
    """checkpoint_sha256, hashed once per file version (size, mtime, inode of each file):
    every episode record names it, and hashing the cpu preset's 37 MB took 0.1-0.9 s an episode."""
    from act_policy_node.core.checkpoint import checkpoint_paths

    if os.path.isdir(path):   # a LeRobot pretrained_model folder: every file in it
        files = sorted(str(f) for f in pathlib.Path(path).iterdir() if f.is_file())
    else:
        files = checkpoint_paths(path)
    version = tuple((str(f), st.st_size, st.st_mtime_ns, st.st_ino) for f, st in ((f, os.stat(f)) for f in files))
    return _checkpoint_sha256_cached(str(path), version)


@functools.lru_cache(maxsize=64)
def _checkpoint_sha256_cached(path: str, version: tuple) -> str:
    from act_policy_node.core.checkpoint import checkpoint_sha256

    return checkpoint_sha256(path)


def check_recorded_checkpoints(cfg, suite, bags_root, cells: List[Episode]) -> None:
    """Refuse (ValueError, one line) to record `cells` of an (arm, seed) whose checkpoint file
    is not the one its finished episodes served: the file's sha256 now (as episode records
    name it) must equal the checkpoint_sha256 of every finished episode of that (arm, seed)
    in bags_root/<experiment>, at any pose of the grid (those of other shards and earlier
    runs included). Records that do not read are left to the report and the audit."""
    pairs = sorted({(e.arm, e.seed) for e in unfinished(cells, bags_root, cfg)})
    grid = episode_grid(cfg, suite)
    for arm_name, seed in pairs:
        arm = cfg.arm(arm_name)
        checkpoint = policy_kind(arm.policy).checkpoint(arm, seed)
        if checkpoint is None:
            continue
        served: Dict[str, int] = {}     # recorded sha256 -> first pose recorded with it
        for e in grid:
            folder = episode_folder(bags_root, cfg, e)
            if (e.arm, e.seed) != (arm_name, seed) or not is_finished_episode(folder):
                continue
            try:
                served.setdefault(read_episode_record(folder)["checkpoint_sha256"], e.pose_index)
            except EpisodeRecordError:
                continue
        if not served:
            continue
        actual = _checkpoint_sha256_of(str(resolve_path(checkpoint)))
        other = sorted((sha for sha in served if sha != actual), key=str)
        if other:
            raise ValueError(f"{arm_name} seed {seed}: checkpoint {checkpoint} has sha256 {actual[:12]} now, "
                             f"but its recorded episodes (pose {served[other[0]]}) served {str(other[0])[:12]}: "
                             f"the file was replaced since; restore it, or record into another --bags folder")


#: "lifecycle" (default): a policy process is reconfigured for the next (arm, seed) where it
#: can be (NodeManager.use); "restart": a new process for each, as before lifecycle nodes.
SWAP_ENV = "ACT_POLICY_SWAP"


class NodeManager:
    """The sim process and the current policy process of a run, (re)started on demand; each
    node holds the run's domain lock (`hold`) and dies with this process."""

    def __init__(self, cfg, steps: int, env: Dict[str, str], logs: pathlib.Path, first_pose,
                 hold: Tuple[int, ...] = ()):
        self.cfg, self.steps, self.env, self.logs, self.hold = cfg, steps, env, logs, hold
        self.first_pose = list(first_pose)
        self.arms = {a.name: a for a in cfg.arms}
        self.sim: Optional[NodeProcess] = None
        self.policy: Optional[NodeProcess] = None
        self.current = None
        self.starts = 0
        #: The id the next sim started publishes first (its `first_episode_id`): 0 for the
        #: first sim, above every id a replaced one may have used after a restart.
        self.first_episode_id = 0
        #: True until a node started last has served one whole episode: its first step may
        #: include checkpoint loading (and compiling): see `step_timeout_s`.
        self.fresh = True
        #: Fast DDS files every node process of this run mapped (NodeProcess.remember_shm):
        #: those of a killed node that a live process still mapped when it died (this
        #: process's recorder reads from them) are left then, and removed at close.
        self.remembered_shm: set = set()
        #: The running policy process's kind, parameters and environment (for swaps).
        self.policy_kind, self.policy_params, self.policy_env = None, {}, {}
        #: Lifecycle swaps done / failed (then a new process served), and each swap's seconds.
        self.swaps = self.failed_swaps = 0
        self.swap_seconds: List[float] = []

    @property
    def step_timeout_s(self) -> float:
        """How long the episode may go without a message: HANG_TIMEOUT_S, or for fresh nodes
        FIRST_STEP_TIMEOUT_S, plus TORCH_COMPILE_ALLOWANCE_S when the policy compiles first."""
        if not self.fresh:
            return HANG_TIMEOUT_S
        compiles = self.current is not None and self.arms[self.current[0]].torch_compile != "eager"
        return FIRST_STEP_TIMEOUT_S + (TORCH_COMPILE_ALLOWANCE_S if compiles else 0.0)

    @property
    def processes(self) -> List[NodeProcess]:
        return [p for p in (self.sim, self.policy) if p is not None]

    def _policy_launch(self, arm_name: str, seed: int):
        """(policy kind, node parameters, environment) of (arm, seed)'s policy node."""
        arm = self.arms[arm_name]
        kind = policy_kind(arm.policy)
        params = kind.node_params(arm, seed, self.cfg.task, self.steps)
        env = self.env
        if kind.reads_images and self.cfg.image_period_steps != 1:
            params["image_period_steps"] = self.cfg.image_period_steps
        if kind.needs_checkpoint:     # a torch policy: its kernels are the experiment's profile
            params["numerics"] = self.cfg.numerics
            env = numerics.environment(self.cfg.numerics, self.env)
        return kind, params, env

    def _swap(self, controller, kind, params: Dict[str, object]) -> None:
        """Serve new parameters from the running policy process through its lifecycle:
        deactivate, cleanup, set the changed parameters, configure (loads), activate."""
        changed = {k: v for k, v in params.items() if self.policy_params.get(k) != v}
        started = time.monotonic()
        controller.change_state(kind.node_name, "deactivate")
        controller.change_state(kind.node_name, "cleanup")
        controller.set_node_parameters(kind.node_name, changed)
        controller.change_state(kind.node_name, "configure")
        controller.change_state(kind.node_name, "activate")
        self.swap_seconds.append(time.monotonic() - started)

    def _can_swap(self, kind, params: Dict[str, object], env: Dict[str, str]) -> bool:
        if self.policy is None or not self.policy.alive() or os.environ.get(SWAP_ENV, "lifecycle") != "lifecycle":
            return False
        if not kind.reconfigurable or kind.executable != self.policy_kind.executable or env != self.policy_env:
            return False
        changed = {k for k in set(params) | set(self.policy_params) if params.get(k) != self.policy_params.get(k)}
        return changed <= set(kind.reconfigurable) and set(params) == set(self.policy_params)

    def use(self, arm_name: str, seed: int, controller=None) -> None:
        """Make sure the sim runs and the policy process serves (arm, seed): a running policy
        process of the same kind is reconfigured through its lifecycle when only its
        `reconfigurable` parameters differ (with `controller`, and unless $ACT_POLICY_SWAP is
        "restart"); otherwise, or if that fails, a new process is started."""
        if self.sim is None:
            self.sim = NodeProcess("act_sim_node", "sim", {
                "config": str(resolve_path(self.cfg.sim_config)), **self.cfg.sim_overrides(),
                "episode_length_steps": self.steps, "initial_pose": self.first_pose,
                "first_episode_id": self.first_episode_id},
                self.logs / f"sim.{self.starts}.log", self.env, hold=self.hold)
            self.starts += 1
            self.fresh = True
        if self.current != (arm_name, seed):
            kind, params, env = self._policy_launch(arm_name, seed)
            if controller is not None and self._can_swap(kind, params, env):
                try:
                    self._swap(controller, kind, params)
                    self.swaps += 1
                    self.policy_params, self.current, self.fresh = params, (arm_name, seed), True
                    return
                except EpisodeFailed:   # its log tells why; a new process serves it instead
                    self.failed_swaps += 1
            if self.policy is not None:
                self.policy.stop()
            self.policy = NodeProcess("act_policy_node", kind.executable, params,
                                      self.logs / f"{arm_name}_seed{seed}.{self.starts}.log", env,
                                      hold=self.hold)
            self.policy_kind, self.policy_params, self.policy_env = kind, params, env
            self.starts += 1
            self.fresh = True
            self.current = (arm_name, seed)

    def remember_shm(self) -> None:
        for proc in self.processes:
            proc.remember_shm()

    def restart(self, last_episode_id: Optional[int]) -> None:
        """Kill both (a dead or hung one and its partner, whose episode state is now stale);
        the next `use` starts fresh ones. Orphaned shared-memory files are removed.

        `last_episode_id` is the last episode id a sim announced (None: none yet; an id below
        this sim's first one, from an earlier sim, is ignored by the max). The killed sim may
        have reset once more without its answer arriving, so the next sim starts 2 above it:
        a message of the killed episode that arrives late carries an id no new episode has
        (a restarted sim counting from 0 again made a late step-0 command of the killed
        attempt land in the rerun's recording)."""
        for proc in self.processes:
            self.remembered_shm |= proc.shm_files
            proc.kill()
        used = self.first_episode_id if last_episode_id is None else max(last_episode_id, self.first_episode_id)
        self.first_episode_id = used + 2
        self.sim = self.policy = self.current = None

    def stop(self) -> None:
        for proc in self.processes:
            self.remembered_shm |= proc.shm_files
            proc.stop()
        self.sim = self.policy = self.current = None


def episode_record(cfg, suite, cell: Episode, steps: int, data: dict, sim_cfg, exp_hash: str,
                   revision: str) -> dict:
    """episode.json of one recorded episode (core/episode_record.py validates it)."""
    arm = cfg.arm(cell.arm)
    kind = policy_kind(arm.policy)
    checkpoint = kind.checkpoint(arm, cell.seed)
    rewards = [int(data["rewards"][k]["reward"]) for k in range(1, steps + 1)]
    score = score_episode(rewards)
    return make_episode_record(
        format=FORMAT, experiment=cfg.name, experiment_hash=exp_hash, task=cfg.task,
        arm=cell.arm, seed=cell.seed, pose_index=cell.pose_index,
        initial_pose=[float(v) for v in suite["poses"][cell.pose_index]], pose_suite=cfg.pose_suite,
        pose_suite_hash=suite["content_hash"], policy=arm.policy, checkpoint=checkpoint,
        checkpoint_sha256=None if checkpoint is None else _checkpoint_sha256_of(str(resolve_path(checkpoint))),
        **{**arm.execution_config.to_record(), "execution": kind.execution_record(arm)},
        episode_length_steps=steps, code_revision=revision,
        rewards=rewards, max_reward=score["max_reward"], success=score["success"],
        stages_reached=score["stages_reached"], wall_time_s=data["wall_time_s"],
        sim_episode_id=data["episode"], record_images=cfg.record_images,
        record_every_k=cfg.record_every_k,
        frame_sha256={cam: [hashes.get(k) for k in range(steps + 1)]
                      for cam, hashes in data["frame_sha256"].items()},
        sim_config=sim_cfg.to_dict(), host=this_host(),
        **({"numerics": numerics.probe(cfg.numerics)} if kind.needs_checkpoint else {}))


def sim_settings(cfg):
    """(SimConfig the experiment's sim node runs with, control steps per episode)."""
    sim_cfg = load_sim_config(resolve_path(cfg.sim_config), cfg.sim_overrides())
    return sim_cfg, int(cfg.episode_length_steps or sim_cfg.episode_steps)


class CellRunner:
    """Records cells one at a time through one set of nodes in a ROS domain of its own: what
    a local run and each Ray actor (ray_workers.py) do per episode.

    Without `attach`, claims a ROS domain, starts `act_sim_node sim` once and the policy
    kind's node per (arm, seed) on demand; with `attach`, drives the nodes already running in
    the current ROS_DOMAIN_ID. `record(cell)` retries a failed episode on fresh nodes (up to
    MAX_EPISODE_ATTEMPTS) and returns its episode.json record and messages; writing the bag is
    the caller's (write_episode_bag). `close()` stops the nodes and releases the domain.
    """

    def __init__(self, cfg, suite, steps: int, sim_cfg, logs: pathlib.Path, first_pose, attach: bool = False):
        self.cfg, self.suite, self.steps, self.sim_cfg, self.attach = cfg, suite, steps, sim_cfg, attach
        self.restarts = 0
        self.closed = False
        env = dict(os.environ)
        # Discovery stays on this host unless the user widened it on purpose (docs/interfaces.md).
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.lock: Optional[DomainLock] = None if attach else claim_ros_domain()
        if self.lock is not None:
            env["ROS_DOMAIN_ID"] = str(self.lock.domain)
        # A context of its own: the runner can live in a process that also uses rclpy otherwise.
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(env.get("ROS_DOMAIN_ID", 0)))
        self.exp_hash, self.revision = experiment_hash(cfg), code_revision(mark_dirty=True)
        self.nodes = NodeManager(cfg, steps, env, logs, first_pose,
                                 hold=() if self.lock is None else (self.lock.fileno(),))
        try:
            self.recorder = EpisodeRecorder(sim_cfg.cameras, cfg.record_images, cfg.record_every_k,
                                            context=self.context, max_step=steps,
                                            image_period_steps=sim_cfg.image_period_steps)
            self.controller = Controller(self.recorder)
        except BaseException:
            self.close()
            raise

    def record(self, e: Episode, warn=print) -> Tuple[dict, list]:
        """Run cell `e` (retrying on fresh nodes); returns (episode.json record, messages in
        log-time order). Raises EpisodeFailed after MAX_EPISODE_ATTEMPTS; `warn(line)` tells
        of each discarded attempt."""
        pose = self.suite["poses"][e.pose_index]
        nodes = self.nodes
        for attempt in range(1, MAX_EPISODE_ATTEMPTS + 1):
            try:
                if not self.attach:
                    nodes.use(e.arm, e.seed, self.controller)
                first_step_s = nodes.step_timeout_s
                data = run_episode(self.controller, pose, self.steps, nodes.processes,
                                   first_step_timeout_s=first_step_s, on_connected=nodes.remember_shm)
                nodes.fresh = False
                break
            except EpisodeFailed as exc:
                where = f"{e.arm} seed {e.seed} pose {e.pose_index}"
                if attempt == MAX_EPISODE_ATTEMPTS or self.attach:
                    raise EpisodeFailed(f"{where}: failed {attempt} time(s), giving up; last: "
                                        f"{' '.join(str(exc).split())[:300]}") from None
                warn(f"{where}: {' '.join(str(exc).split())[:200]}; discarded, restarting the "
                     f"nodes and rerunning it (attempt {attempt + 1} of {MAX_EPISODE_ATTEMPTS})")
                self.restarts += 1
                if not isinstance(exc, IncompleteRecording):
                    nodes.restart(self.controller.last_episode_id)
                self.recorder.clear(episode_floor=nodes.first_episode_id)
        record = episode_record(self.cfg, self.suite, e, self.steps, data, self.sim_cfg, self.exp_hash,
                                self.revision)
        return record, sorted(data["messages"], key=lambda m: m[2])

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self.nodes.stop()
        recorder = getattr(self, "recorder", None)
        if recorder is not None:
            recorder.destroy_node()
        if self.context.ok():
            self.context.shutdown()
        self.context.destroy()   # this process's participant goes, and with it its mappings
        # Segments of killed nodes that this process's recorder still mapped when they died
        # were left then (a live reader may not lose them); now nothing here maps them.
        remove_orphaned_shm(self.nodes.remembered_shm)
        if self.lock is not None:
            self.lock.release()
            self.lock = None


def run_experiment(cfg, suite, bags_root, selection: Selection = Selection(), attach: bool = False,
                   progress: bool = True, clean_staging: bool = True) -> dict:
    """Run every unfinished selected cell; returns {"grid", "skipped", "recorded", "bags"}
    (+ "restarts" when nodes were restarted).

    Without `attach`, claims a ROS domain, starts `act_sim_node sim` once and the policy
    kind's node per (arm, seed); with `attach`, drives the nodes already running in the
    current ROS_DOMAIN_ID (one arm and seed). `clean_staging=False` when other processes of
    the same run may be writing beside these cells (workers: the parent cleaned up first).
    The experiment record is checked (a different config under this name: ValueError) before
    anything else happens, also when there is nothing to do.
    """
    from tqdm import tqdm

    bags_root = pathlib.Path(bags_root)
    folder = bags_root / cfg.name
    check_experiment_record(cfg, folder)   # before anything else, also with nothing to do
    sim_cfg, steps = sim_settings(cfg)
    grid = selection.cells(cfg, suite)
    todo = unfinished(grid, bags_root, cfg)
    if clean_staging:
        remove_stale_staging(todo, bags_root, cfg)   # leftovers of an interrupted run never count
    summary = {"grid": len(grid), "skipped": len(grid) - len(todo), "recorded": 0, "bags": str(folder)}
    if not todo:
        return summary
    write_experiment_record(cfg, folder)
    runner = CellRunner(cfg, suite, steps, sim_cfg, folder / "logs", suite["poses"][todo[0].pose_index],
                        attach=attach)
    try:
        bar = tqdm(total=len(todo), desc=f"{cfg.name}", unit="ep", disable=not progress)
        for e in todo:
            record, messages = runner.record(e, warn=bar.write)
            written = time.monotonic()
            write_episode_bag(episode_folder(bags_root, cfg, e), messages, record)
            runner.recorder.timing.value("bag write s", time.monotonic() - written)
            summary["recorded"] += 1
            bar.update(1)
            bar.set_postfix(arm=e.arm, seed=e.seed, success=record["success"])
        bar.close()
    finally:
        runner.close()
        if runner.restarts:
            summary["restarts"] = runner.restarts
    return summary


def run_in_rounds(cfg, suite, bags_root, selection: Selection, round_poses: int, alpha: float,
                  run_cells: Callable[[Selection], dict], progress: bool = True) -> dict:
    """`act-eval run --stop-when-decided`: the selected arms x seeds on `round_poses` poses
    at a time, in suite order, until the sequential test (core/sequential.py) decides, can no
    longer decide, or the suite is exhausted.

    Before each round the test is recomputed from the bags (never from memory) with the
    settings in bags/<experiment>/sequential.json (written on the first run, checked on a
    resume), so an interrupted run resumes where it stopped and takes the same decision.
    `run_cells(selection)` records one round's cells (run_experiment or run_workers) and
    returns their summary. Returns {"grid", "skipped", "recorded", "bags", "sequential"
    (the test's dict), "not_run" (selected cells the stop saved)} (+ "restarts").
    """
    from tqdm import tqdm

    from .core import sequential
    from .core.experiment_record import write_experiment_record
    from .core.report import collect_episodes

    if selection.shard is not None or selection.poses is not None:
        raise ValueError("--stop-when-decided runs the whole grid in rounds; it cannot be "
                         "combined with --shard")
    if not cfg.compare:
        raise ValueError("--stop-when-decided needs two compared arms (compare: [a, b])")
    arms = selection.arms or tuple(a.name for a in cfg.arms)
    if any(a not in arms for a in cfg.compare):
        raise ValueError(f"--stop-when-decided compares {cfg.compare[0]} with {cfg.compare[1]}: "
                         f"select both arms")
    seeds = sorted(s for s in set(cfg.arm(cfg.compare[0]).seeds) & set(cfg.arm(cfg.compare[1]).seeds)
                   if selection.seeds is None or s in selection.seeds)
    order = selected_pose_indices(cfg, suite)
    folder = pathlib.Path(bags_root) / cfg.name
    record = sequential.make_record(cfg.compare, seeds, order, round_poses, alpha)
    write_experiment_record(cfg, folder)
    sequential.write_record(folder, record)
    summary = {"grid": len(selection.cells(cfg, suite)), "recorded": 0, "bags": str(folder)}
    test = sequential.test_from_episodes(collect_episodes(folder), record)
    while test["status"] == "continue":
        done = test["rounds_done"]
        poses = tuple(order[done * round_poses:(done + 1) * round_poses])
        if progress:
            tqdm.write(f"{cfg.name}: round {done + 1} of {test['total_rounds']} (poses "
                       f"{poses[0]}..{poses[-1]}), e-value so far {test['e_value']:.3g}, "
                       f"stop at {test['threshold']:g}")
        part = run_cells(dataclasses.replace(selection, poses=poses))
        summary["recorded"] += part["recorded"]
        if part.get("restarts"):
            summary["restarts"] = summary.get("restarts", 0) + part["restarts"]
        test = sequential.test_from_episodes(collect_episodes(folder), record)
        if test["status"] == "continue" and test["rounds_done"] <= done:
            raise RuntimeError(f"round {done + 1}: still incomplete after running it (next pose "
                               f"{test['next_pose']} has no counted episode of every arm and "
                               f"seed; see act-eval report {folder})")
    used = len(dataclasses.replace(selection, poses=tuple(order[:test["poses_used"]])).cells(cfg, suite))
    summary.update(skipped=used - summary["recorded"], not_run=summary["grid"] - used,
                   sequential=test)
    return summary
