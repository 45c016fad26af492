"""Audit of a recorded experiment: do its bags say what the policies really did?

`audit_experiment("bags/<experiment>")` checks every episode folder and the grid; it returns
an `AuditReport`: one `Problem(bag, kind, message)` per finding plus summary counts. Per bag:

1. structure: episode.json, metadata.yaml and the .mcap exist and read (rosbags CDR only:
   nothing in a bag executes code); per-topic counts equal metadata.yaml; observations carry
   steps 0..T once each, commands 0..T-1, images as recorded (all / every_k / none); one
   episode id throughout; `/harness/episode` equals episode.json; the folder is its cell.
2. score: rewards re-read from `/reward` equal episode.json's and re-score to its result.
3. provenance: experiment hash, pose-suite hash against the suite file, the pose against the
   suite's pose of that index, the checkpoint sha256 against the file (when present), a git
   revision recorded.
4. re-simulation: the recorded commands replayed in the sim core from the recorded initial
   pose; every `/sim_state`, joint state, reward and frame hash (all steps, from episode.json,
   and stored images) must be bit-identical; the first differing step is reported.
5. with `repolicy`: the recorded checkpoint (or the scripted planner) re-run on the recorded
   observations; every recorded command must be bit-identical.
Across bags: every grid cell recorded exactly once.

The sim core (MuJoCo) and the policy core (torch) are imported lazily, torch first.
"""
from __future__ import annotations

import collections
import json
import os
import pathlib
import re
from typing import Any, Dict, List, NamedTuple, Optional, Tuple

import numpy as np
import yaml

from .bagcheck import BagReadError, check_score, check_structure, read_episode_bag, sha256_hex
from .bagfile import EPISODE_FILE
from .experiment import (ExperimentConfig, ExperimentError, episode_grid, experiment_hash,
                         load_experiment_record, load_experiment_suite, resolve_path)
from .pose_suite import SuiteError, load_pose_suite

#: Problem kinds, roughly in the order the checks run.
KINDS = ("corrupt", "incomplete", "duplicate", "missing", "metadata", "score", "provenance",
         "resim", "repolicy")
EPISODE_KEYS = ("task", "arm", "seed", "pose_index", "initial_pose", "episode_length_steps", "rewards",
                "max_reward", "success", "stages_reached", "sim_config", "frame_sha256", "policy",
                "record_images", "record_every_k", "pose_suite", "pose_suite_hash",
                "code_revision", "checkpoint", "checkpoint_sha256", "execution",
                "n_action_steps", "ensemble_k", "experiment_hash", "sim_episode_id")


class Problem(NamedTuple):
    """One finding. bag: episode folder relative to the experiment ("." = the experiment)."""

    bag: str
    kind: str
    message: str


class AuditReport(NamedTuple):
    problems: List[Problem]
    summary: Dict[str, Any]  # experiment, grid, bags, passed, failed, missing, problems, by_kind


class Auditor:
    """Checks bags of one experiment; caches suites, checkpoint hashes, sims and policies."""

    def __init__(self, exp_dir: pathlib.Path, record: Dict[str, Any], cfg: ExperimentConfig,
                 repolicy: bool = False, root=None):
        self.exp_dir, self.record, self.cfg = exp_dir, record, cfg
        self.repolicy, self.root = repolicy, root
        self._suites: Dict[str, Any] = {}
        self._hashes: Dict[str, str] = {}
        self._sims: Dict[str, Any] = {}
        self._policies: Dict[tuple, Any] = {}
        self.resimulated = self.repolicy_checked = 0

    # --------------------------------------------------------------------- one bag
    def audit_bag(self, folder: pathlib.Path) -> Tuple[List[Problem], Optional[Dict[str, Any]]]:
        """Problems of one episode folder, and its episode.json (None if unusable)."""
        rel = str(folder.relative_to(self.exp_dir))
        problems: List[Problem] = []

        def add(kind: str, message: str) -> None:
            problems.append(Problem(rel, kind, message))

        episode = self._load_episode(folder, add)
        if episode is None:
            return problems, None
        metadata = None
        if not (folder / "metadata.yaml").is_file():
            add("incomplete", "no metadata.yaml (not a finished rosbag2 bag)")
        else:
            try:
                metadata = yaml.safe_load((folder / "metadata.yaml").read_text())
            except yaml.YAMLError:
                add("corrupt", "metadata.yaml is not valid YAML")
        if not list(folder.glob("*.mcap")):
            add("incomplete", "no .mcap file")
        if problems:
            return problems, episode
        keep = self.repolicy and episode["policy"] == "act"
        try:
            rec = read_episode_bag(folder, keep_images=keep)
        except BagReadError as exc:
            add("corrupt", str(exc))
            return problems, episode
        for kind, message in check_structure(rec, episode, metadata):
            add(kind, message)
        expected = (folder.parent.parent.name, folder.parent.name, folder.name)
        claimed = (episode["arm"], f"seed{episode['seed']}", f"pose{episode['pose_index']}")
        if expected != claimed:
            add("metadata", f"folder is {'/'.join(expected)} but episode.json says {'/'.join(claimed)}")
        for message in check_score(rec, episode):
            add("score", message)
        for message in self.check_provenance(episode):
            add("provenance", message)
        if any(p.kind in ("corrupt", "incomplete", "duplicate") for p in problems):
            return problems, episode  # a partial record: re-running it would only repeat that
        mismatch = self.resimulate(rec, episode)
        self.resimulated += 1
        if mismatch:
            add("resim", mismatch)
        if self.repolicy:
            mismatch = self.rerun_policy(rec, episode)
            if mismatch:
                add("repolicy", mismatch)
        return problems, episode

    @staticmethod
    def _load_episode(folder: pathlib.Path, add) -> Optional[Dict[str, Any]]:
        path = folder / EPISODE_FILE
        if not path.is_file():
            add("incomplete", f"no {EPISODE_FILE} (the episode was never finished)")
            return None
        try:
            episode = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError):
            add("corrupt", f"{EPISODE_FILE} is not valid JSON")
            return None
        missing = [k for k in EPISODE_KEYS if not isinstance(episode, dict) or k not in episode]
        if missing:
            add("metadata", f"{EPISODE_FILE} lacks {', '.join(missing)}")
            return None
        return episode

    # ------------------------------------------------------------------ provenance
    def check_provenance(self, episode: Dict[str, Any]) -> List[str]:
        out = []
        if episode["experiment_hash"] != self.record.get("experiment_hash"):
            out.append("experiment_hash differs from experiment.json's")
        suite = self._suites.get(episode["pose_suite"])
        if suite is None:
            try:
                suite = load_pose_suite(resolve_path(str(episode["pose_suite"]), self.root),
                                        expected_task=episode.get("task"))
                self._suites[episode["pose_suite"]] = suite
            except SuiteError as exc:
                out.append(f"pose suite not checkable: {exc}")
        if suite is not None:
            if suite["content_hash"] != episode["pose_suite_hash"]:
                out.append(f"pose_suite_hash {str(episode['pose_suite_hash'])[:12]} differs from "
                           f"{episode['pose_suite']} ({suite['content_hash'][:12]})")
            index = episode["pose_index"]
            if not isinstance(index, int) or not 0 <= index < suite["count"]:
                out.append(f"pose_index {index!r} is not in the suite")
            elif [float(v) for v in episode["initial_pose"]] != suite["poses"][index]:
                out.append(f"initial_pose differs from the suite's pose {index}")
        if episode["policy"] == "act":
            path = resolve_path(str(episode["checkpoint"]), self.root)
            if not episode["checkpoint_sha256"]:
                out.append("no checkpoint_sha256 recorded")
            elif path.with_name(path.name + ".safetensors").is_file():
                actual = self.checkpoint_sha(path)
                if actual != episode["checkpoint_sha256"]:
                    out.append(f"checkpoint {episode['checkpoint']} has sha256 {actual[:12]}, the "
                               f"episode was recorded with {episode['checkpoint_sha256'][:12]}")
        try:
            arm = self.cfg.arm(episode["arm"])
            if arm.policy == "act" and arm.checkpoints.get(episode["seed"]) != episode["checkpoint"]:
                out.append(f"checkpoint {episode['checkpoint']} is not the experiment's for this arm and seed")
        except KeyError:
            out.append(f"arm {episode['arm']!r} is not in the experiment")
        if not re.fullmatch(r"[0-9a-f]{40}", str(episode["code_revision"])):
            out.append(f"no git revision recorded (code_revision {episode['code_revision']!r})")
        return out

    def checkpoint_sha(self, path: pathlib.Path) -> str:
        if str(path) not in self._hashes:
            import torch  # noqa: F401  (the policy core: torch before MuJoCo)
            from act_policy_node.core.checkpoint import checkpoint_sha256

            self._hashes[str(path)] = checkpoint_sha256(path)
        return self._hashes[str(path)]

    # -------------------------------------------------------------- re-simulation
    def _sim(self, episode: Dict[str, Any]):
        from act_sim_node.core.config import SimConfig
        from act_sim_node.core.sim import AlohaSim

        values = dict(episode["sim_config"], episode_length_steps=int(episode["episode_length_steps"]))
        key = json.dumps(values, sort_keys=True)
        if key not in self._sims:
            self._sims[key] = AlohaSim(SimConfig(**values))
        return self._sims[key]

    def resimulate(self, rec, episode: Dict[str, Any]) -> Optional[str]:
        """Replay the recorded commands from the recorded initial pose in the sim core.

        Returns None when every step is bit-identical, else "step k: what differs" for the
        first differing step k (0 = the reset state)."""
        sim = self._sim(episode)
        try:
            obs = sim.reset(episode["initial_pose"])
        except ValueError as exc:
            return f"step 0: the recorded initial pose cannot be used ({exc})"
        for k in range(int(episode["episode_length_steps"]) + 1):
            if k > 0:
                obs = sim.step(rec["commands"][k - 1])
            what = []
            state = sim.full_state()
            if rec["sim_state"][k].tobytes() != state.tobytes():
                diff = np.abs(rec["sim_state"][k] - state) if rec["sim_state"][k].shape == state.shape else None
                what.append("sim_state" + (f" ({int(np.count_nonzero(diff))} values, max |diff| "
                                           f"{float(np.nanmax(diff)):.3g})" if diff is not None else " (size)"))
            joints = np.stack([obs.qpos, obs.qvel, sim.joint_efforts()])
            if rec["joint_states"][k].tobytes() != joints.tobytes():
                what.append("joint_states")
            if k > 0 and rec["rewards"][k][:2] != (obs.reward, obs.max_reward):
                what.append(f"reward (recorded {rec['rewards'][k][0]}, re-simulated {obs.reward})")
            for cam, image in obs.images.items():
                digest = sha256_hex(image.tobytes())
                if episode["frame_sha256"][cam][k] != digest:
                    what.append(f"{cam} frame hash of episode.json")
                stored = rec["frame_sha256"].get(cam, {}).get(k)
                if stored is not None and stored != digest:
                    what.append(f"stored {cam} frame")
            if what:
                return f"step {k}: re-simulation differs in {', '.join(what)}"
        return None

    # ------------------------------------------------------------------ re-policy
    def rerun_policy(self, rec, episode: Dict[str, Any]) -> Optional[str]:
        """Re-run the recorded policy on the recorded observations; None if every command is
        bit-identical, else the first differing step (or why it cannot be checked)."""
        steps = int(episode["episode_length_steps"])
        if episode["policy"] == "scripted":
            from act_sim_node.core.config import SimConfig
            from act_sim_node.core.demos import scripted_joint_targets
            from act_sim_node.core.sim import AlohaEESim

            ee_sim = AlohaEESim(SimConfig(task=episode["task"], cameras=[]))
            object_pose = rec["sim_state"][0][1:1 + ee_sim.model.nq][16:]  # time, qpos, ...
            targets, _ = scripted_joint_targets(ee_sim, episode["task"], object_pose, steps)
            act = lambda k: targets[min(k, len(targets) - 1)]  # noqa: E731
        else:
            policy = self._policy(episode)
            if isinstance(policy, str):
                return policy
            missing = [c for c in policy.camera_names if len(rec["images"].get(c, {})) < steps]
            if missing:
                return (f"cannot re-run the policy: it needs every frame of {missing}, the bag has "
                        f"record_images={episode['record_images']} (record with record_images=all)")
            policy.reset()
            act = lambda k: policy.act(rec["joint_states"][k][0],  # noqa: E731
                                       {c: rec["images"][c][k] for c in policy.camera_names})
        self.repolicy_checked += 1
        for k in range(steps):
            command = np.asarray(act(k), np.float64)
            if command.tobytes() != rec["commands"][k].tobytes():
                return (f"step {k}: recorded command differs from the policy's (max |diff| "
                        f"{float(np.max(np.abs(command - rec['commands'][k]))):.3g})")
        return None

    def _policy(self, episode: Dict[str, Any]):
        path = resolve_path(str(episode["checkpoint"]), self.root)
        if not path.with_name(path.name + ".safetensors").is_file():
            return f"cannot re-run the policy: checkpoint {episode['checkpoint']} is not here"
        if self.checkpoint_sha(path) != episode["checkpoint_sha256"]:
            return "cannot re-run the policy: the checkpoint file is not the recorded one"
        key = (str(path), episode["execution"], episode["n_action_steps"], episode["ensemble_k"])
        if key not in self._policies:
            import torch
            from act_policy_node.core.inference import ActPolicy

            torch.set_num_threads(1)  # as the policy node: results bit-identical
            self._policies[key] = ActPolicy(path, execution=episode["execution"],
                                            n_action_steps=episode["n_action_steps"] or None,
                                            ensemble_k=float(episode["ensemble_k"]))
        return self._policies[key]

    def close(self) -> None:
        for sim in self._sims.values():
            sim.close()
        self._sims.clear()


def episode_folders(exp_dir: pathlib.Path) -> List[pathlib.Path]:
    """Folders that are or look like episode bags: <arm>/seed<k>/pose<i>, and any other one
    holding episode.json, metadata.yaml or an .mcap (hidden folders and logs/ skipped)."""
    found = set()
    for dirpath, dirnames, filenames in os.walk(exp_dir):
        here = pathlib.Path(dirpath)
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(".") and
                             not (here == exp_dir and d == "logs"))
        depth = len(here.relative_to(exp_dir).parts)
        if (depth == 3 and re.fullmatch(r"seed\d+", here.parent.name) and here.name.startswith("pose")) or (
                depth > 0 and ({EPISODE_FILE, "metadata.yaml"} & set(filenames)
                               or any(f.endswith(".mcap") for f in filenames))):
            found.add(here)
    return sorted(found)


def audit_experiment(experiment_dir, repolicy: bool = False, root=None, progress=None,
                     seeds=None) -> AuditReport:
    """Audit every bag of `experiment_dir` (bags/<experiment>); see the module docstring.

    Args:
        repolicy: also re-run each recorded policy on the recorded observations.
        root: repository root for the relative paths of the config (see resolve_path).
        progress: optional callable(folder, problems) after each bag.
        seeds: training seeds whose grid cells must all be recorded (None = every seed of
            the experiment); bags of other seeds are still audited.
    Raises:
        ValueError: not an experiment folder (no or a malformed experiment.json).
    """
    exp_dir = pathlib.Path(experiment_dir)
    record, cfg = load_experiment_record(exp_dir)
    problems: List[Problem] = []
    if experiment_hash(cfg) != record.get("experiment_hash"):
        problems.append(Problem(".", "provenance", "experiment.json's hash does not match its config"))
    try:
        grid = set(episode_grid(cfg, load_experiment_suite(cfg, root)))
    except ExperimentError as exc:
        problems.append(Problem(".", "provenance", f"grid not checkable: {exc}"))
        grid = set()
    if repolicy or any(arm.policy == "act" for arm in cfg.arms):
        import torch  # noqa: F401  (checkpoints need the policy core: torch before MuJoCo)
    auditor = Auditor(exp_dir, record, cfg, repolicy=repolicy, root=root)
    claims: Dict[tuple, List[str]] = collections.defaultdict(list)
    failed = set()
    folders = episode_folders(exp_dir)
    try:
        for folder in folders:
            found, episode = auditor.audit_bag(folder)
            problems += found
            failed |= {p.bag for p in found}
            if episode is not None:
                claims[(episode["arm"], episode["seed"], episode["pose_index"])].append(
                    str(folder.relative_to(exp_dir)))
            if progress:
                progress(folder, found)
    finally:
        auditor.close()
    required = {c for c in grid if seeds is None or c[1] in set(seeds)}
    missing = 0
    for cell in sorted(required):
        if cell not in claims:
            missing += 1
            problems.append(Problem(f"{cell[0]}/seed{cell[1]}/pose{cell[2]}", "missing",
                                    "episode of the experiment grid not recorded"))
    for cell, rels in sorted(claims.items(), key=str):
        home = f"{cell[0]}/seed{cell[1]}/pose{cell[2]}"
        for rel in rels:
            if len(rels) > 1 and rel != home:
                problems.append(Problem(rel, "duplicate", f"{home} recorded twice (also in "
                                        f"{', '.join(r for r in rels if r != rel)})"))
                failed.add(rel)
        if grid and cell not in grid:
            problems.append(Problem(rels[0], "metadata", f"{home} is not in the experiment grid"))
            failed.update(rels)
    failed &= {str(f.relative_to(exp_dir)) for f in folders}
    summary = {"experiment": cfg.name, "grid": len(required), "bags": len(folders),
               "passed": len(folders) - len(failed), "failed": len(failed), "missing": missing, "problems": len(problems),
               "resimulated": auditor.resimulated, "repolicy_checked": auditor.repolicy_checked,
               "by_kind": dict(collections.Counter(p.kind for p in problems))}
    return AuditReport(problems, summary)
