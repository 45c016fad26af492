"""`act-eval run EXP --ray [auto|local|ADDRESS] [--actors N]`: the grid's episodes on Ray Core.

The driver (this process) connects to a Ray cluster and starts `actors` `EpisodeActor`s, each
reserving `num_cpus` / `num_gpus` (config/ray.yaml, `--ray-set`). An actor is a process on
some node of the cluster that claims a ROS domain on its host (launch.claim_ros_domain, as a
local worker does), starts its sim + policy node pair there (grid.CellRunner) and records the
episodes the driver hands it, one at a time. ROS stays inside each host: no DDS traffic
crosses machines; only episodes travel, through Ray's object store.

An episode is an idempotent unit keyed by (arm, seed, pose, execution) (`episode_key`):
running it twice gives the same bag, and only the first finished copy is committed. Commit:
- "driver": the actor returns the episode's messages and record; the driver writes the bag
  with core/bagfile.write_episode_bag (staged, then renamed), exactly as a local run;
- "actors": every host sees the bags folder at the same path (a shared file system); the
  actor writes the bag itself with the same function (staging folders are named by host and
  pid, so writers on different hosts never share one); a copy that loses the race is dropped.
"auto" picks "actors" when the actor finds the driver's probe file in the bags folder.

Faults (docs/scaling.md): an actor that dies (kill -9, its node removed) or that the driver
finds hung (no recorded message or heartbeat for the run's hang timeout, see `_Slot`) loses
its episode: the driver puts the cell back in the queue for the next free actor, and Ray
restarts the actor process (`max_restarts`; `max_task_retries=0` so Ray itself never
re-sends the call: the driver decides where the episode reruns, never twice in the bags).
"""
from __future__ import annotations

import dataclasses
import os
import pathlib
import re
import socket
import sys
import time
import uuid
from typing import Dict, List, Optional, Tuple

import ray
from ray.exceptions import ActorUnavailableError, GetTimeoutError, RayActorError, RayTaskError

from .core.bagfile import STAGING_PREFIX, is_finished_episode, write_episode_bag
from .core.experiment import Episode
from .core.experiment_record import check_experiment_record, write_experiment_record
from .core.policy_kinds import policy_kind
from .episode import FIRST_STEP_TIMEOUT_S, HANG_TIMEOUT_S, MAX_EPISODE_ATTEMPTS, EpisodeFailed
from .grid import CellRunner, Selection, episode_folder, remove_stale_staging, sim_settings, unfinished
from .launch import lock_dir, remove_dead_owner_shm
from .ray_config import RayConfig
from .ray_join import HeadLost, HeadWatch, check_resources, connect, error_cause, usable_nodes

#: No actor ready (created, answering) for this long while work remains: the run stops.
START_TIMEOUT_S = 2 * FIRST_STEP_TIMEOUT_S
#: Heartbeat period of the driver's hang watch (seconds).
HEARTBEAT_PERIOD_S = 1.0
#: At the end of a run, how long the idle actors get to stop their nodes before all are killed.
CLOSE_TIMEOUT_S = 15.0
#: A busy actor whose heartbeat (answered by a thread of its own, whatever the episode does)
#: stays unanswered this long is frozen or cut off: hung (seconds; twice the node hang
#: timeout, as a loaded machine may delay one answer).
ACTOR_SILENCE_S = 2 * HANG_TIMEOUT_S


def episode_key(cfg, cell: Episode) -> Tuple[str, int, int, str]:
    """(arm, seed, pose_index, execution): what makes an episode the same episode."""
    arm = cfg.arm(cell.arm)
    return (cell.arm, int(cell.seed), int(cell.pose_index), policy_kind(arm.policy).execution_record(arm))


def record_key(record: dict) -> Tuple[str, int, int, str]:
    """The episode key that an episode.json record describes."""
    return (record["arm"], int(record["seed"]), int(record["pose_index"]), str(record["execution"]))


# ------------------------------------------------------------------------------ the actor
class EpisodeActor:
    """One worker slot on some node: its own ROS domain and node pair (started with the first
    episode), recording the cells it is handed. `progress` runs in a concurrency group of its
    own, so the driver can ask while an episode runs."""

    def __init__(self, cfg, suite, index: int, bags_root: str, probe: Optional[str]):
        self.cfg, self.suite, self.index = cfg, suite, index
        self.bags_root = pathlib.Path(bags_root)
        self.host = socket.gethostname()
        # The actor writes bags itself only where it sees the driver's probe (same folder).
        self.shared = probe is not None and os.path.exists(probe)
        if self.shared:
            self.logs = self.bags_root / cfg.name / "logs" / f"ray-{self.host}-actor{index}"
        else:
            self.logs = lock_dir() / "ray_logs" / cfg.name / f"actor{index}-{os.getpid()}"
        self.runner: Optional[CellRunner] = None
        self._phase = ("idle", time.monotonic(), FIRST_STEP_TIMEOUT_S)
        # Fast DDS files of dead processes on this host, e.g. the nodes of an actor lost before
        # this one (Ray restarts an actor here after a kill) or of a run that lost its head.
        self.shm_removed = len(remove_dead_owner_shm())

    def ready(self) -> dict:
        """Where this actor runs (answered once it is constructed)."""
        return {"host": self.host, "pid": os.getpid(), "shared": self.shared, "logs": str(self.logs),
                "node_id": ray.get_runtime_context().get_node_id(), "shm_removed": self.shm_removed}

    def _set_phase(self, name: str, allowed_s: float) -> None:
        self._phase = (name, time.monotonic(), allowed_s)

    @ray.method(concurrency_group="watch")
    def progress(self) -> dict:
        """{"idle_s": seconds since the last sign of progress (a recorded message or a phase
        change), "allowed_s": how long that may last before the driver calls this actor hung}.
        The allowance is the actor's own node watchdog (episode.py) plus HANG_TIMEOUT_S, so a
        hung node is first handled here (restart, retry) as in a local run."""
        name, since, allowed = self._phase
        last = since
        runner = self.runner
        if name == "episode" and runner is not None:
            last = max(since, runner.recorder.last_activity)
            allowed = runner.nodes.step_timeout_s
        return {"idle_s": time.monotonic() - last, "allowed_s": allowed + HANG_TIMEOUT_S, "phase": name}

    def run_cell(self, cell: Episode, commit: str) -> dict:
        """Record `cell`; returns {"key", "host", "warnings", "record"} plus "messages" (commit
        "driver") or "committed": True / False (commit "actors": written here / already there)."""
        warnings: List[str] = []
        if self.runner is None:
            self._set_phase("setup", FIRST_STEP_TIMEOUT_S)
            sim_cfg, steps = sim_settings(self.cfg)
            self.runner = CellRunner(self.cfg, self.suite, steps, sim_cfg, self.logs,
                                     self.suite["poses"][cell.pose_index])
        self._set_phase("episode", FIRST_STEP_TIMEOUT_S)
        try:
            record, messages = self.runner.record(cell, warn=warnings.append)
        finally:
            self._set_phase("write", FIRST_STEP_TIMEOUT_S)
        out = {"key": episode_key(self.cfg, cell), "host": self.host, "warnings": warnings,
               "record": {k: record[k] for k in ("arm", "seed", "pose_index", "execution", "success",
                                                  "code_revision")}}
        if commit == "actors" and not self.shared:
            raise RuntimeError(f"commit: actors, but this host does not see the driver's bags folder "
                               f"{self.bags_root} (use commit: driver or auto)")
        if commit != "driver" and self.shared:
            final = episode_folder(self.bags_root, self.cfg, cell)
            try:
                write_episode_bag(final, messages, record)
                out["committed"] = True
            except OSError:   # FileExistsError, or the rename lost a race: the first copy stays
                if not is_finished_episode(final):
                    raise
                out["committed"] = False
        else:
            out["record"], out["messages"] = record, messages
        self._set_phase("idle", FIRST_STEP_TIMEOUT_S)
        return out

    def close(self) -> int:
        """Stop the nodes, then remove the Fast DDS files of dead processes on this host (the
        nodes of actors lost during the run); returns how many files were removed."""
        if self.runner is not None:
            self.runner.close()
            self.runner = None
        return len(remove_dead_owner_shm())


# ---------------------------------------------------------------------------- the driver
def _error_host(exc, fallback: str) -> str:
    """The host a Ray error came from (RayTaskError knows its ip), else `fallback`."""
    for candidate in (exc, getattr(exc, "cause", None)):
        ip = getattr(candidate, "ip", None)
        if ip:
            return str(ip)
    match = re.search(r"\bip[=:]\s*([0-9a-fA-F.:]+)", str(exc))
    return match.group(1) if match else fallback


def _death_reason(exc: RayActorError) -> str:
    """Why an actor call failed, in a few words (Ray's own explanation, its last line)."""
    if isinstance(exc, ActorUnavailableError):
        return "actor unreachable (its process was killed or its node is gone)"
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip() and not ln.startswith("\t")]
    detail = next((ln for ln in reversed(lines) if not ln.startswith("The actor died unexpectedly")), "")
    return f"actor died ({detail[:160] or 'no reason given'})"


@dataclasses.dataclass
class _Slot:
    """The driver's view of one actor: starting (`ready` in flight), idle, busy (`run` in
    flight, heartbeats every HEARTBEAT_PERIOD_S) or dead (restarts used up)."""

    index: int
    actor: object
    state: str = "starting"
    host: str = "?"
    ready_ref: object = None
    cell: Optional[Episode] = None
    run_ref: object = None
    beat_ref: object = None
    beat_sent: float = 0.0
    last_answer: float = 0.0
    allowed_s: float = FIRST_STEP_TIMEOUT_S
    current: Optional[Tuple[str, int]] = None   # (arm, seed) its policy node serves


class RayRun:
    """The driver's queue: cells go to idle actors (preferring the (arm, seed) an actor's policy
    node already serves), results are committed, lost cells go back in the queue."""

    def __init__(self, cfg, suite, bags_root: pathlib.Path, todo: List[Episode], rc: RayConfig,
                 commit: str, probe: Optional[str], bar, revision: str, watch: HeadWatch,
                 node_ids: Optional[List[str]] = None):
        self.cfg, self.suite, self.bags_root, self.rc, self.commit = cfg, suite, bags_root, rc, commit
        self.queue: List[Episode] = list(todo)
        self.keys = {episode_key(cfg, e): e for e in todo}
        self.lost: Dict[Episode, int] = {}
        self.bar, self.revision, self.watch = bar, revision, watch
        self.recorded = self.duplicates = self.rescheduled = 0
        self.last_event = time.monotonic()
        self.ever_ready = False
        # progress() answers in a thread of its own while run_cell works in the default one.
        remote = ray.remote(concurrency_groups={"watch": 1})(EpisodeActor)
        options = dict(num_cpus=rc.num_cpus, num_gpus=rc.num_gpus, max_restarts=rc.max_restarts,
                       max_task_retries=0)
        if node_ids is not None:   # some nodes were left out (usable_nodes): actors go to, and restart on, these
            options["label_selector"] = {"ray.io/node-id": f"in({','.join(node_ids)})"}
        self.slots = [_Slot(i, remote.options(**options).remote(cfg, suite, i, str(bags_root), probe))
                      for i in range(rc.actors)]
        for slot in self.slots:
            slot.ready_ref = slot.actor.ready.remote()

    # -- scheduling
    def _next_cell(self, slot: _Slot) -> Episode:
        for j, e in enumerate(self.queue):
            if (e.arm, e.seed) == slot.current:
                return self.queue.pop(j)
        return self.queue.pop(0)

    def _dispatch(self) -> None:
        for slot in self.slots:
            if slot.state == "idle" and self.queue:
                slot.cell = self._next_cell(slot)
                slot.current = (slot.cell.arm, slot.cell.seed)
                slot.run_ref = slot.actor.run_cell.remote(slot.cell, self.commit)
                slot.state = "busy"
                slot.beat_ref, slot.last_answer = None, time.monotonic()
                slot.allowed_s = FIRST_STEP_TIMEOUT_S + HANG_TIMEOUT_S

    def _lose(self, slot: _Slot, why: str, kill: bool) -> None:
        """The slot's episode is lost (actor dead or hung): requeue the cell, let Ray restart
        the actor (`kill`: we end a hung one ourselves; Ray counts it as a restart)."""
        cell = slot.cell
        if cell is not None:
            self.lost[cell] = self.lost.get(cell, 0) + 1
            where = f"{cell.arm} seed {cell.seed} pose {cell.pose_index}"
            if self.lost[cell] >= MAX_EPISODE_ATTEMPTS:
                raise EpisodeFailed(f"{where}: lost its actor {self.lost[cell]} times, giving up; last: "
                                    f"actor {slot.index} on {slot.host}: {why}")
            self.queue.insert(0, cell)
            self.rescheduled += 1
            self.bar.write(f"{where}: actor {slot.index} on {slot.host}: {why}; discarded, rescheduled "
                           f"(attempt {self.lost[cell] + 1} of {MAX_EPISODE_ATTEMPTS})")
        if kill:
            ray.kill(slot.actor, no_restart=False)
        slot.state, slot.cell, slot.run_ref, slot.beat_ref, slot.current = "starting", None, None, None, None
        slot.ready_ref = slot.actor.ready.remote()
        self.last_event = time.monotonic()

    def _fatal_host(self, slot: _Slot, exc) -> RuntimeError:
        host = _error_host(exc, slot.host)
        return RuntimeError(f"actor {slot.index} on {host}: {error_cause(exc)}")

    # -- results
    def _on_ready(self, slot: _Slot) -> None:
        try:
            info = ray.get(slot.ready_ref)
        except ActorUnavailableError:   # restarting (or its node just went): ask again
            slot.ready_ref = slot.actor.ready.remote()
            return
        except RayActorError as exc:
            if getattr(exc, "actor_init_failed", False) or _is_creation_error(exc):
                raise RuntimeError(f"actor {slot.index} on {_error_host(exc, slot.host)} could not start: "
                                   f"{error_cause(exc)} (is the project installed there and env.sh sourced "
                                   f"before `ray start`? docs/scaling.md)") from None
            slot.state, slot.ready_ref = "dead", None   # restarts used up
            self.bar.write(f"actor {slot.index} on {slot.host}: gone for good, {_death_reason(exc)}")
            return
        slot.host, slot.state, slot.ready_ref = info["host"], "idle", None
        if info.get("shm_removed"):
            self.bar.write(f"{info['host']}: removed {info['shm_removed']} Fast DDS shared-memory file(s) "
                           f"of dead processes")
        self.ever_ready = True
        self.last_event = time.monotonic()

    def _on_result(self, slot: _Slot) -> None:
        try:
            out = ray.get(slot.run_ref)
        except RayActorError as exc:   # the process died (kill -9, node removed, killed as hung)
            self._lose(slot, _death_reason(exc), kill=False)
            return
        except RayTaskError as exc:   # an error raised by the episode itself: as in a local run
            raise self._fatal_host(slot, exc) from None
        cell = slot.cell
        for line in out["warnings"]:
            self.bar.write(f"{out['host']}: {line}")
        key = episode_key(self.cfg, cell)
        if tuple(out["key"]) != key or record_key(out["record"]) != key:
            raise RuntimeError(f"actor {slot.index} on {out['host']}: returned episode "
                               f"{record_key(out['record'])} for {key}")
        if out["record"]["code_revision"] != self.revision:
            raise RuntimeError(f"actor {slot.index} on {out['host']}: runs code revision "
                               f"{out['record']['code_revision']}, the driver {self.revision}; every host "
                               f"needs the same checkout (docs/scaling.md)")
        if "messages" in out:
            final = episode_folder(self.bags_root, self.cfg, cell)
            if is_finished_episode(final):
                self.duplicates += 1
            else:
                write_episode_bag(final, out["messages"], out["record"])
                self.recorded += 1
        elif out["committed"]:
            self.recorded += 1
        else:
            self.duplicates += 1
        self.keys.pop(key, None)
        slot.state, slot.cell, slot.run_ref, slot.beat_ref = "idle", None, None, None
        slot.host = out["host"]
        self.bar.update(1)
        self.bar.set_postfix(arm=cell.arm, seed=cell.seed, success=out["record"]["success"])
        self.last_event = time.monotonic()

    def _on_beat(self, slot: _Slot) -> None:
        try:
            beat = ray.get(slot.beat_ref)
        except RayActorError:
            slot.beat_ref = None   # the run ref reports the death
            return
        slot.beat_ref, slot.last_answer = None, time.monotonic()
        slot.allowed_s = float(beat["allowed_s"])
        if beat["idle_s"] > slot.allowed_s:
            self._lose(slot, f"hung: no progress for {beat['idle_s']:.0f} s ({beat['phase']})", kill=True)

    def _watch(self) -> None:
        """Heartbeats for busy actors: one whose heartbeat stays unanswered ACTOR_SILENCE_S
        (frozen process) or reports no progress within its allowance (see `_on_beat`) is hung.
        While the head does not answer, no actor is judged: silence may be the head's loss."""
        now = time.monotonic()
        if not self.watch.answering():
            for slot in self.slots:   # the silence clocks start again when the head is back
                slot.last_answer = slot.beat_sent = now
            return
        for slot in self.slots:
            if slot.state != "busy":
                continue
            if slot.beat_ref is None and now - slot.beat_sent >= HEARTBEAT_PERIOD_S:
                slot.beat_ref, slot.beat_sent = slot.actor.progress.remote(), now
            elif slot.beat_ref is not None and now - slot.beat_sent > ACTOR_SILENCE_S \
                    and now - slot.last_answer > ACTOR_SILENCE_S:
                self._lose(slot, f"hung: no heartbeat answered for {now - slot.last_answer:.0f} s", kill=True)

    def run(self) -> None:
        while self.keys:
            self.watch.check()
            self._dispatch()
            refs = {}
            for slot in self.slots:
                for ref, handler in ((slot.ready_ref, self._on_ready), (slot.run_ref, self._on_result),
                                     (slot.beat_ref, self._on_beat)):
                    if ref is not None:
                        refs[ref] = (slot, handler)
            if refs:
                # Back as soon as one is ready (a finished episode is handed on at once), then
                # whatever else is ready too.
                done, rest = ray.wait(list(refs), num_returns=1, timeout=0.5, fetch_local=False)
                if done and rest:
                    done += ray.wait(rest, num_returns=len(rest), timeout=0, fetch_local=False)[0]
                order = (self._on_ready, self._on_result, self._on_beat)   # results before heartbeats
                for ref in sorted(done, key=lambda r: order.index(refs[r][1])):
                    slot, handler = refs[ref]
                    if ref in (slot.ready_ref, slot.run_ref, slot.beat_ref):   # not superseded meanwhile
                        handler(slot)
            else:
                time.sleep(0.5)
            self._watch()
            if all(s.state == "dead" for s in self.slots):
                raise RuntimeError("every actor is gone (restarts used up: config/ray.yaml max_restarts); "
                                   f"{len(self.keys)} episode(s) not recorded")
            if time.monotonic() - self.last_event > START_TIMEOUT_S and not any(
                    s.state == "busy" for s in self.slots):
                raise RuntimeError(f"no actor {'became ready' if not self.ever_ready else 'came back'} "
                                   f"within {START_TIMEOUT_S:g} s; cluster resources: "
                                   f"{_resources_text()}; one actor asks for {self.rc.num_cpus:g} CPU(s) "
                                   f"and {self.rc.num_gpus:g} GPU(s)")

    def stop(self) -> None:
        """Close the idle actors (each stops its nodes and removes the shared-memory segments
        they leave, as a local worker does, and those of dead processes on its host), then kill
        every actor (the node processes of a busy or hung one die with it) and wait until they
        are gone. Nothing to do once the head is lost: Ray cannot reach the actors any more,
        and each node's raylet ends its own when it loses the head."""
        if self.watch.lost:
            return
        closing = [slot.actor.close.remote() for slot in self.slots if slot.state == "idle"]
        if closing:
            ray.wait(closing, num_returns=len(closing), timeout=CLOSE_TIMEOUT_S, fetch_local=False)
        for slot in self.slots:
            ray.kill(slot.actor, no_restart=True)
        pending = [s.actor.ready.remote() for s in self.slots]
        deadline = time.monotonic() + 10.0
        for ref in pending:
            try:
                ray.get(ref, timeout=max(0.1, deadline - time.monotonic()))
            except (RayActorError, GetTimeoutError, RayTaskError):
                pass


def _is_creation_error(exc) -> bool:
    text = str(exc)
    return "creation task" in text or "ModuleNotFoundError" in text or "ImportError" in text


def _resources_text() -> str:
    try:
        total = ray.cluster_resources()
        return ", ".join(f"{k} {v:g}" for k, v in sorted(total.items()) if k in ("CPU", "GPU")) or "none"
    except Exception:   # noqa: BLE001 - only for the message
        return "unknown"


def run_ray(cfg, suite, bags_root, selection: Selection, rc: RayConfig, progress: bool = True) -> dict:
    """Run the selected unfinished cells on a Ray cluster; returns {"grid", "skipped", "recorded",
    "bags"} (+ "rescheduled", "duplicates_dropped" when faults happened). Nothing is written
    before the cluster is joined (an unreachable address leaves no trace)."""
    from tqdm import tqdm

    from act_sim_node.core.provenance import code_revision

    if selection.shard is not None:
        raise ValueError("--ray schedules the grid itself; it cannot be combined with --shard")
    bags_root = pathlib.Path(bags_root).resolve()
    folder = bags_root / cfg.name
    check_experiment_record(cfg, folder)
    grid = selection.cells(cfg, suite)
    todo = unfinished(grid, bags_root, cfg)
    summary = {"grid": len(grid), "skipped": len(grid) - len(todo), "recorded": 0, "bags": str(folder)}
    if not todo:
        return summary
    gcs, cluster_text = connect(rc)
    print(cluster_text, flush=True)
    probe = None
    run = None
    watch = HeadWatch(gcs)
    revision = code_revision(mark_dirty=True)
    try:
        check_resources(rc)
        nodes, left_out = usable_nodes(rc, revision,
                                       lambda line: print(f"act-eval run: warning: {line}", file=sys.stderr))
        fit = check_resources(rc, nodes)
        write_experiment_record(cfg, folder)
        remove_stale_staging(todo, bags_root, cfg)
        for stale in folder.glob(f"{STAGING_PREFIX}ray-probe-*"):   # of a driver killed with -9
            stale.unlink(missing_ok=True)
        if rc.commit != "driver":   # actors that see this file share the driver's bags folder
            probe = folder / f"{STAGING_PREFIX}ray-probe-{uuid.uuid4().hex}"
            probe.write_text("act-eval run --ray: shared bags folder probe\n")
        with tqdm(total=len(grid), initial=summary["skipped"], unit="ep", disable=not progress,
                  desc=f"{cfg.name} ray x{rc.actors}") as bar:
            if fit < rc.actors:
                bar.write(f"note: the cluster holds {fit} actor(s) at a time of the {rc.actors} asked for")
            run = RayRun(cfg, suite, bags_root, todo, rc, rc.commit, None if probe is None else str(probe),
                         bar, revision, watch, node_ids=nodes if left_out else None)
            try:
                run.run()
            except HeadLost as exc:
                raise RuntimeError(f"{exc}; the {run.recorded} episode(s) recorded before are kept; once the "
                                   f"cluster is back, rerun the same command to record the other "
                                   f"{len(run.keys)} (finished ones are skipped)") from None
        summary["recorded"] = run.recorded
        if run.rescheduled:
            summary["rescheduled"] = run.rescheduled
        if run.duplicates:
            summary["duplicates_dropped"] = run.duplicates
    finally:
        if run is not None:
            run.stop()
        if probe is not None:
            probe.unlink(missing_ok=True)
        if not watch.lost:
            ray.shutdown()
        remove_stale_staging(grid, bags_root, cfg)   # every writer is gone: leftovers of killed ones
    return summary


__all__ = ["EpisodeActor", "RayConfig", "episode_key", "run_ray"]
