"""Audit of a recorded experiment: do its bags say what the experiment's policies really did?

`audit_experiment("bags/<experiment>")` checks every episode folder and the grid; it returns
an `AuditReport`: one `Problem(bag, kind, message)` per finding plus summary counts. Every bag
is checked against the experiment (experiment.json), never only against itself. Per bag:

1. record: episode.json is a regular file holding a valid record (core/episode_record.py:
   every field typed and bounded before use); a bad one is this bag's finding, the audit
   goes on.
2. experiment: the record's policy kind, checkpoint of its (arm, seed), execution settings,
   episode length, record mode, pose suite and sim config (cameras included) are the
   experiment's.
3. structure: metadata.yaml declares the one uncompressed MCAP file the harness writes (else
   the bag is refused unopened), the .mcap is a regular file and reads (rosbags CDR only:
   nothing in a bag executes code); per-topic counts equal metadata.yaml; observations carry
   steps 0..T once each, commands 0..T-1, images as recorded (all / every_k / none); one
   episode id throughout; `/harness/episode` equals episode.json; the folder is its cell.
4. score: rewards re-read from `/reward` equal episode.json's and re-score to its result.
5. provenance: experiment hash, pose-suite hash against the suite file, the pose against the
   suite's pose of that index, the checkpoint sha256 against the file (when present), a git
   revision recorded (`<40 hex>` or `<40 hex>-dirty`; dirty ones are counted in the summary).
6. re-simulation (core/resim.py): the recorded commands replayed in the sim core from the
   recorded initial pose; every `/sim_state`, joint state, reward and frame hash must be
   bit-identical (the sim has no CPU-dependent kernel: act_sim_node/core/fixed_order.py); the
   first differing step is reported. With `repolicy`, in the same pass, the experiment's
   policy for (arm, seed) (core/policy_kinds.py) answers every step's re-simulated
   observation, and each bag is classified by the largest |difference| of its recorded
   commands from the policy's answers: identical (0), within the rounding tolerance (float32
   kernels other than the recording's: another kind of CPU under native numerics), or
   differs (a finding, naming the first step beyond the tolerance). A finding on a bag
   recorded on another kind of CPU, or before records named their CPU, names both.
Across bags: every grid cell recorded exactly once. An experiment run with
`--stop-when-decided` (bags/<experiment>/sequential.json) must hold the record that run writes
(core/sequential.py: the experiment's compare, seeds of both compared arms, its pose order, the
harness's bet cap and prior); the test is then recomputed from the audited bags, and when it
stopped (decided / futile) only the poses it used are required: the missing poses of an honest
early stop are exactly those after it. A malformed record, or one that is not this
experiment's, is a `provenance` finding and the whole grid is required.

The sim core (MuJoCo) and the policy core (torch) are imported lazily, torch first.
"""
from __future__ import annotations

import collections
import json
import os
import pathlib
import re
from typing import Any, Dict, List, NamedTuple, Optional, Tuple

from . import sequential
from .bagcheck import BagReadError, check_score, check_storage, check_structure, read_episode_bag
from .episode_record import (EPISODE_FILE, KEYS as EPISODE_KEYS, EpisodeRecordError,  # noqa: F401
                             experiment_disagreements, read_episode_record)
from .experiment import (ExperimentConfig, ExperimentError, episode_grid, load_experiment_suite, resolve_path,
                         selected_pose_indices)
from .experiment_record import hash_problem, load_experiment_record
from .policy_kinds import policy_kind
from .pose_suite import SuiteError, load_pose_suite
from .resim import replay_episode

#: Problem kinds, roughly in the order the checks run.
KINDS = ("corrupt", "incomplete", "duplicate", "missing", "metadata", "experiment", "score",
         "provenance", "resim", "repolicy")
#: A git revision as the runner records it: 40 hex digits, "-dirty" for a modified checkout.
REVISION = re.compile(r"[0-9a-f]{40}(-dirty)?")
#: The re-policy's default rounding tolerance, rad (and normalized gripper units): 50x the
#: largest honest difference measured (1.9e-6: native bags re-run with an old CPU's kernels)
#: and 1/100 of the smallest forgery measured (a 0.01 rad edit of one command; another arm's
#: or seed's checkpoint: >= 0.1), docs/evaluation.md, Determinism; scripts/audit_margins.py.
#: MAX_TOLERANCE: that smallest forgery; a tolerance at or above it would pass it.
DEFAULT_TOLERANCE = 1e-4
MAX_TOLERANCE = 1e-2


def check_tolerance(tolerance) -> float:
    """`tolerance` as a float in [0, MAX_TOLERANCE); ValueError (one line) otherwise."""
    try:
        value = float(tolerance)
    except (TypeError, ValueError):
        raise ValueError(f"--tolerance {tolerance!r}: expected a number") from None
    if not 0.0 <= value < MAX_TOLERANCE:     # NaN fails both comparisons
        raise ValueError(f"--tolerance {tolerance!r}: must be in [0, {MAX_TOLERANCE:g}): the smallest "
                         f"forgery measured differs by {MAX_TOLERANCE:g} (docs/evaluation.md, Determinism)")
    return value


class Problem(NamedTuple):
    """One finding. bag: episode folder relative to the experiment ("." = the experiment)."""

    bag: str
    kind: str
    message: str


class AuditReport(NamedTuple):
    problems: List[Problem]
    summary: Dict[str, Any]  # experiment, grid, bags, passed, failed, missing, problems, by_kind, ...


class Auditor:
    """Checks bags of one experiment; caches suites, checkpoint hashes, sims and policies."""

    def __init__(self, exp_dir: pathlib.Path, record: Dict[str, Any], cfg: ExperimentConfig,
                 repolicy: bool = False, root=None, tolerance: float = DEFAULT_TOLERANCE):
        self.exp_dir, self.record, self.cfg = exp_dir, record, cfg
        self.repolicy, self.root, self.tolerance = repolicy, root, check_tolerance(tolerance)
        #: {bag: largest |command difference| of its re-policy} (bags whose commands were re-run)
        self.command_differences: Dict[str, float] = {}
        self._suites: Dict[str, Any] = {}
        self._hashes: Dict[str, str] = {}
        self._sims: Dict[str, Any] = {}
        self._policies: Dict[tuple, Any] = {}
        self.resimulated = self.repolicy_checked = self.dirty = 0
        self.sim_config, self.sim_config_problem = self._experiment_sim_config()

    def _experiment_sim_config(self) -> Tuple[Optional[Dict[str, Any]], Optional[str]]:
        """The experiment's SimConfig as the runner records it (its file, task set)."""
        from act_sim_node.core.config import load_sim_config

        try:
            return load_sim_config(resolve_path(self.cfg.sim_config, self.root),
                                   self.cfg.sim_overrides()).to_dict(), None
        except (ValueError, OSError) as exc:   # ConfigError is a ValueError
            return None, f"sim config not checkable: {' '.join(str(exc).split())}"

    # --------------------------------------------------------------------- one bag
    def audit_bag(self, folder: pathlib.Path) -> Tuple[List[Problem], Optional[Dict[str, Any]]]:
        """Problems of one episode folder, and its episode record (None if unusable)."""
        rel = str(folder.relative_to(self.exp_dir))
        problems: List[Problem] = []

        def add(kind: str, message: str) -> None:
            problems.append(Problem(rel, kind, message))

        try:
            episode = read_episode_record(folder)
        except EpisodeRecordError as exc:
            message = str(exc)
            kind = ("incomplete" if "never finished" in message else
                    "corrupt" if re.search(r"not valid JSON|not UTF-8|regular file|symbolic link|"
                                           r"larger than|cannot be", message) else "metadata")
            add(kind, message.replace(str(folder / EPISODE_FILE), EPISODE_FILE).replace(str(folder) + ": ", ""))
            return problems, None
        for message in experiment_disagreements(episode, self.cfg, self.sim_config):
            add("experiment", message)
        metadata, storage = check_storage(folder, episode["bag"])
        for kind, message in storage:
            add(kind, message)
        if storage:
            return problems, episode
        try:
            rec = read_episode_bag(folder)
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
        if any(p.kind in ("corrupt", "incomplete", "duplicate", "experiment") for p in problems):
            return problems, episode  # a partial record or another experiment's: re-running says no more
        repolicy, why = (self._repolicy(episode) if self.repolicy else (None, None))
        if why:
            add("repolicy", why)
        resim, policy_problem, largest = replay_episode(self._sim(episode), rec, episode, repolicy,
                                                        self.tolerance)
        self.resimulated += 1
        self.repolicy_checked += repolicy is not None
        if largest is not None:
            self.command_differences[rel] = largest
        if resim:
            add("resim", resim + self._host_note(episode))
        if policy_problem:
            add("repolicy", policy_problem + self._host_note(episode))
        return problems, episode

    def _host_note(self, episode: Dict[str, Any]) -> str:
        """For a re-run that differs: '' when the bag was recorded on this kind of CPU with this
        process's float32 kernels, else a note naming both machines and numerics (float32
        results differ in the last bits between kernels: act_policy_node/core/numerics.py)."""
        from act_policy_node.core import numerics
        from act_policy_node.core.host import describe, same_kind, this_host

        here, kernels = this_host(), numerics.kernels()
        recorded, recorded_kernels = episode.get("host"), episode.get("numerics")
        kernel_keys = ("torch_cpu_capability", "onednn_isa", "mkl_cnr")
        same_kernels = recorded_kernels is None or all(recorded_kernels.get(k) == kernels.get(k) for k in kernel_keys)
        if same_kind(recorded, here) and same_kernels:
            return ""
        profiles = ""
        if recorded_kernels is not None or kernels.get("profile"):
            profiles = (f"; numerics {(recorded_kernels or {}).get('profile') or 'unrecorded'} recorded, "
                        f"{kernels.get('profile') or 'none'} here")
        return (f" (recorded on {describe(recorded)}, audited on {describe(here)}{profiles}: a re-run is "
                f"bit-for-bit only with the recording's kernels; docs/evaluation.md, Determinism)")

    # ------------------------------------------------------------------ provenance
    def check_provenance(self, episode: Dict[str, Any]) -> List[str]:
        out = []
        if episode["experiment_hash"] != self.record.get("experiment_hash"):
            out.append("experiment_hash differs from experiment.json's")
        if self.sim_config_problem:
            out.append(self.sim_config_problem)
        suite = self._suites.get(episode["pose_suite"])
        if suite is None:
            try:
                suite = load_pose_suite(resolve_path(episode["pose_suite"], self.root),
                                        expected_task=episode["task"])
                self._suites[episode["pose_suite"]] = suite
            except SuiteError as exc:
                out.append(f"pose suite not checkable: {exc}")
        if suite is not None:
            if suite["content_hash"] != episode["pose_suite_hash"]:
                out.append(f"pose_suite_hash {episode['pose_suite_hash'][:12]} differs from "
                           f"{episode['pose_suite']} ({suite['content_hash'][:12]})")
            index = episode["pose_index"]
            if not index < suite["count"]:
                out.append(f"pose_index {index!r} is not in the suite")
            elif [float(v) for v in episode["initial_pose"]] != suite["poses"][index]:
                out.append(f"initial_pose differs from the suite's pose {index}")
        if policy_kind(episode["policy"]).needs_checkpoint:
            if not episode["checkpoint_sha256"] or not episode["checkpoint"]:
                out.append("no checkpoint / checkpoint_sha256 recorded")
            else:
                path = resolve_path(episode["checkpoint"], self.root)
                if _checkpoint_here(path):
                    actual = self.checkpoint_sha(path)
                    if actual != episode["checkpoint_sha256"]:
                        out.append(f"checkpoint {episode['checkpoint']} has sha256 {actual[:12]}, the "
                                   f"episode was recorded with {episode['checkpoint_sha256'][:12]}")
        revision = REVISION.fullmatch(episode["code_revision"])
        if not revision:
            out.append(f"no git revision recorded (code_revision {episode['code_revision']!r})")
        elif revision.group(1):
            self.dirty += 1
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

    def _repolicy(self, episode: Dict[str, Any]):
        """(the experiment's re-policy for the episode's (arm, seed), reset per episode; None)
        or (None, why it cannot be re-run)."""
        arm, seed = self.cfg.arm(episode["arm"]), episode["seed"]
        kind = policy_kind(arm.policy)
        if kind.needs_checkpoint:
            path = resolve_path(arm.checkpoints[seed], self.root)
            if not _checkpoint_here(path):
                return None, f"cannot re-run the policy: checkpoint {arm.checkpoints[seed]} is not here"
            if self.checkpoint_sha(path) != episode["checkpoint_sha256"]:
                return None, "cannot re-run the policy: the checkpoint file is not the recorded one"
        key = (arm.name, seed, episode["episode_length_steps"])
        if key not in self._policies:
            self._policies[key] = kind.make_repolicy(arm, seed, self.cfg.task,
                                                     episode["episode_length_steps"], self.root)
        return self._policies[key], None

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
                     seeds=None, tolerance: float = DEFAULT_TOLERANCE) -> AuditReport:
    """Audit every bag of `experiment_dir` (bags/<experiment>); see the module docstring.

    Args:
        repolicy: also re-run each recorded policy on the recorded observations.
        root: repository root for the relative paths of the config (see resolve_path).
        progress: optional callable(folder, problems) after each bag.
        seeds: training seeds whose grid cells must all be recorded (None = every seed of
            the experiment); bags of other seeds are still audited.
        tolerance: re-policy commands within this |difference| of the recorded ones are
            rounding, not a finding (0 = bit for bit; see check_tolerance).
    Raises:
        ValueError: not an experiment folder (no or a malformed experiment.json).
    """
    exp_dir = pathlib.Path(experiment_dir)
    tolerance = check_tolerance(tolerance)
    record, cfg = load_experiment_record(exp_dir)
    problems: List[Problem] = []
    if hash_problem(record, cfg):
        problems.append(Problem(".", "provenance", hash_problem(record, cfg)))
    try:
        suite = load_experiment_suite(cfg, root)
        grid = set(episode_grid(cfg, suite))
    except ExperimentError as exc:
        problems.append(Problem(".", "provenance", f"grid not checkable: {exc}"))
        suite, grid = None, set()
    try:
        stop_record = sequential.read_record(exp_dir)
    except ValueError as exc:
        problems.append(Problem(sequential.RECORD_FILE, "provenance",
                                str(exc).replace(f"{exp_dir / sequential.RECORD_FILE}: ", "")))
        stop_record = None
    if cfg.runs_torch_policy:
        # Checkpoints need the policy core, imported in full before MuJoCo loads OSMesa: torch
        # and torchvision (which pulls in triton) after OSMesa crash the process (see
        # act_policy_node.core), and the experiment module imports act_policy_node.core early.
        import torch  # noqa: F401
        import act_policy_node.core.inference  # noqa: F401
    auditor = Auditor(exp_dir, record, cfg, repolicy=repolicy, root=root, tolerance=tolerance)
    claims: Dict[tuple, List[str]] = collections.defaultdict(list)
    outcomes: Dict[tuple, bool] = {}     # (arm, seed, pose) -> recorded success, first claim
    failed = set()
    folders = episode_folders(exp_dir)
    try:
        for folder in folders:
            try:
                found, episode = auditor.audit_bag(folder)
            except Exception as exc:  # noqa: BLE001  (one bag's surprise must not end the audit)
                found, episode = [Problem(str(folder.relative_to(exp_dir)), "corrupt",
                                          f"could not be audited ({type(exc).__name__}: "
                                          f"{' '.join(str(exc).split())[:200]})")], None
            problems += found
            failed |= {p.bag for p in found}
            if episode is not None:
                cell = (episode["arm"], episode["seed"], episode["pose_index"])
                claims[cell].append(str(folder.relative_to(exp_dir)))
                outcomes.setdefault(cell, bool(episode["success"]))
            if progress:
                progress(folder, found)
    finally:
        auditor.close()
    required = {c for c in grid if seeds is None or c[1] in set(seeds)}
    stop = None
    if stop_record is not None and suite is not None:
        stop, why = _sequential_stop(stop_record, cfg, suite, outcomes)
        if why:
            problems.append(Problem(sequential.RECORD_FILE, "provenance", why))
        else:
            poses = set(sequential.required_poses(stop, stop_record))
            stop["not_required"] = len({c for c in required if c[2] not in poses})
            required = {c for c in required if c[2] in poses}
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
               "passed": len(folders) - len(failed), "failed": len(failed), "missing": missing,
               "problems": len(problems),
               "resimulated": auditor.resimulated, "repolicy_checked": auditor.repolicy_checked,
               "dirty": auditor.dirty,
               "by_kind": dict(collections.Counter(p.kind for p in problems)),
               "sequential": None if stop is None else {k: stop.get(k) for k in (
                   "status", "reason", "poses_used", "n_suite_poses", "alpha", "not_required")},
               **_repolicy_summary(auditor.command_differences, tolerance)}
    return AuditReport(problems, summary)


def _sequential_stop(record: Dict[str, Any], cfg: ExperimentConfig, suite: Dict[str, Any],
                     outcomes: Dict[tuple, bool]) -> Tuple[Optional[Dict[str, Any]], Optional[str]]:
    """(the sequential test recomputed from the audited bags' outcomes, None) when `record`
    is the one this experiment's `--stop-when-decided` run writes; (None, why) otherwise."""
    if not cfg.compare:
        return None, "the experiment compares no arms, so no run of it stops sequentially"
    shared = set(cfg.arm(cfg.compare[0]).seeds) & set(cfg.arm(cfg.compare[1]).seeds)
    poses = [pose for (arm, _, pose) in outcomes if arm in cfg.compare]
    problems = sequential.record_disagreements(record, cfg.compare, sorted(shared),
                                               selected_pose_indices(cfg, suite), poses)
    if problems:
        return None, f"not the record of this experiment's sequential run: {'; '.join(problems)}"
    return sequential.test_from_outcomes(((a, s, p, ok) for (a, s, p), ok in outcomes.items()), record), None


def _repolicy_summary(differences: Dict[str, float], tolerance: float) -> Dict[str, Any]:
    """The re-policy verdicts: bags whose commands were identical / within the tolerance /
    beyond it, the largest difference among those within it, and every bag's largest."""
    within = {bag: d for bag, d in differences.items() if 0.0 < d <= tolerance}
    return {"tolerance": tolerance,
            "repolicy_identical": sum(d == 0.0 for d in differences.values()),
            "repolicy_within_tolerance": len(within),
            "repolicy_differs": sum(d > tolerance for d in differences.values()),
            "largest_within_tolerance": max(within.values(), default=None),
            "command_differences": dict(sorted(differences.items()))}


def _checkpoint_here(path: pathlib.Path) -> bool:
    """Our `<stem>.safetensors`, or a LeRobot pretrained_model folder (docs/lerobot.md)."""
    return (path / "model.safetensors").is_file() if path.is_dir() else \
        path.with_name(path.name + ".safetensors").is_file()
