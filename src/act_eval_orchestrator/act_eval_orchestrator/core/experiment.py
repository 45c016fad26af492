"""Experiment configs (config/experiments/NAME.yaml): which arms run which poses, and how.

An experiment runs every arm on every selected pose of one shared pose suite, once per
training seed; arms are paired by seed. Example:

    name: encoder_ablation
    task: transfer_cube
    pose_suite: config/poses/transfer_cube_50.yaml
    arms:
      - name: with_encoder
        policy: act
        execution: temporal_ensemble
        checkpoints: {0: runs/enc_s0/best, 1: runs/enc_s1/best}
      - name: without_encoder
        policy: act
        execution: temporal_ensemble
        checkpoints: {0: runs/noenc_s0/best, 1: runs/noenc_s1/best}
    compare: [with_encoder, without_encoder]    # difference = with_encoder minus without_encoder

Loaded with the harness's one config loader (act_sim_node.core.typed_config): keys and types
are checked against ExperimentConfig's fields and each arm against ArmConfig's parameters;
`key=value` overrides (`act-eval run --set`) may set the OVERRIDABLE top-level fields.

Relative paths (pose suite, sim config, checkpoints) are relative to the repository root: the
`root` argument, else $ACT_HARNESS_ROOT, else the working directory. Paths are kept as written
in the config (and in its hash), so the hash does not depend on where the checkout lives.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import pathlib
import re
from typing import Any, Dict, Iterable, List, NamedTuple, Optional, Union

from act_policy_node.core.execution import ExecutionConfig, check_num_threads, check_torch_compile
from act_policy_node.core.numerics import DEFAULT_PROFILE, NumericsError, check_profile
from act_sim_node.core.config import MAX_IMAGE_PERIOD_STEPS
from act_sim_node.core.tasks import get_task
from act_sim_node.core.typed_config import ConfigError, check_fields, load_config_file
from act_sim_node.core.typed_config import parse_overrides as parse_key_values

from .episode_record import RECORD_IMAGE_MODES
from .paths import repo_root, resolve_path  # noqa: F401  (resolve_path: experiment.resolve_path callers)
from .policy_kinds import policy_kind, policy_names
from .pose_suite import SuiteError, load_pose_suite

POLICIES = policy_names()
# Folder-safe: starts with a letter or digit, then letters, digits, '_', '-', '.'.
_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
#: Top-level fields that `key=value` overrides may set (arms and compare are structured).
OVERRIDABLE = ("name", "task", "pose_suite", "pose_indices", "episode_length_steps",
               "sim_config", "record_images", "record_every_k", "image_period_steps", "numerics")


class ExperimentError(ConfigError):
    """A bad experiment config; the message is one line naming the file and field."""


def _check_safe_name(value: Any, field: str) -> str:
    if not isinstance(value, str) or not _SAFE_NAME.match(value) or ".partial" in value:
        raise ExperimentError(
            f"{field}={value!r} is not a safe folder name (letters, digits, '_', '-', '.', "
            f"starting with a letter or digit, no '.partial')")
    return value


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


_UNSET = object()


@dataclasses.dataclass(init=False)
class ArmConfig:
    """One arm: a policy and how its actions are executed, with one checkpoint per seed.

    Fields:
        name: folder-safe label (bags/<experiment>/<name>/seed<k>/...).
        policy: a kind of core/policy_kinds.py: "act" (a trained checkpoint) or "scripted"
            (the waypoint planner).
        execution_config: how chunks become commands (act_policy_node's ExecutionConfig: mode,
            n_action_steps, ensemble_k), built from the arm's YAML keys `execution`,
            `n_action_steps` and `ensemble_k`, which keep ExecutionConfig's defaults when left out.
        device: torch device for the policy ("cpu", "cuda", "cuda:N").
        num_threads: CPU intra-op threads of the policy's torch (the policy node's
            `num_threads`; 1 to MAX_POLICY_THREADS, only for kinds with a checkpoint). Part of
            the numerics: 1 and 2 threads give commands that differ in the last bits, and each
            count is reproducible, so the audit re-runs each arm with its count (docs/performance.md).
            Left out of `to_dict` at the default 1, so earlier experiments keep their hash.
        torch_compile: how the policy's model query runs (the policy node's `torch_compile`,
            act_policy_node.core.execution.TORCH_COMPILE_MODES): "eager" (plain PyTorch, the default) or
            "inductor_frozen" (torch.compile with freezing, CPU only, compiled when the node
            starts; only for kinds with a checkpoint). Part of the numerics like num_threads,
            so the audit re-runs each arm with its mode; left out of `to_dict` when "eager".
        checkpoints: {training seed: checkpoint path without extension} (kinds that need a
            checkpoint, e.g. act); the files <path>.safetensors and <path>.json must both exist.
        seeds: training seeds; the checkpoint keys where the kind needs checkpoints, else [0]
            by default.
    """

    name: str
    policy: str
    execution_config: ExecutionConfig
    device: str
    num_threads: int
    torch_compile: str
    checkpoints: Dict[int, str]
    seeds: Optional[List[int]]

    #: An arm's keys in experiment configs and in experiment.json (`to_dict`): the parameters
    #: of __init__, which the config loader checks keys and types against.
    KEYS = ("name", "policy", "execution", "n_action_steps", "ensemble_k", "device", "num_threads",
            "torch_compile", "checkpoints", "seeds")

    def __init__(self, name: str, policy: str = "act", execution: Any = _UNSET,
                 n_action_steps: Any = _UNSET, ensemble_k: Any = _UNSET, device: str = "cpu",
                 num_threads: int = 1, torch_compile: str = "eager", checkpoints: Optional[Dict[int, str]] = None,
                 seeds: Optional[List[int]] = None):
        """`execution` is a mode string (with `n_action_steps` / `ensemble_k` beside it, as in
        the YAML) or an ExecutionConfig (then without them)."""
        self.name, self.policy, self.device, self.num_threads = name, policy, device, num_threads
        self.torch_compile = torch_compile
        self.checkpoints = {} if checkpoints is None else checkpoints
        self.seeds = seeds
        _check_safe_name(self.name, "arms.name")
        where = f"arm {self.name}"
        if self.policy not in POLICIES:
            raise ExperimentError(f"{where}: policy={self.policy!r}, expected one of {POLICIES}")
        if isinstance(execution, ExecutionConfig):
            if n_action_steps is not _UNSET or ensemble_k is not _UNSET:
                raise ExperimentError(f"{where}: give n_action_steps and ensemble_k inside the "
                                      f"ExecutionConfig")
            self.execution_config = execution
        else:
            given = {k: v for k, v in (("mode", execution), ("n_action_steps", n_action_steps),
                                       ("ensemble_k", ensemble_k)) if v is not _UNSET}
            try:
                self.execution_config = ExecutionConfig(**given)
            except ValueError as exc:
                raise ExperimentError(f"{where}: {exc}") from None
        self._check()

    def to_dict(self) -> Dict[str, Any]:
        """The arm as plain data under its YAML keys (KEYS), as experiment.json stores it."""
        out = {"name": self.name, "policy": self.policy, **self.execution_config.to_record(),
               "device": self.device, "checkpoints": dict(self.checkpoints),
               "seeds": None if self.seeds is None else list(self.seeds)}
        if self.num_threads != 1:   # the default stays out: earlier experiments keep their hash
            out["num_threads"] = self.num_threads
        if self.torch_compile != "eager":
            out["torch_compile"] = self.torch_compile
        return out

    def _check(self) -> None:
        where = f"arm {self.name}"
        if not isinstance(self.device, str) or not re.match(r"^(cpu|cuda(:\d+)?)$", self.device):
            raise ExperimentError(f"{where}: device={self.device!r}, expected cpu or cuda[:N]")
        try:
            check_num_threads(self.num_threads)
        except ValueError as exc:
            raise ExperimentError(f"{where}: {exc}") from None
        if self.num_threads != 1 and not policy_kind(self.policy).needs_checkpoint:
            raise ExperimentError(f"{where}: num_threads is for policies with a checkpoint, not "
                                  f"{self.policy}")
        try:
            check_torch_compile(self.torch_compile)
        except ValueError as exc:
            raise ExperimentError(f"{where}: {exc}") from None
        if self.torch_compile != "eager":
            if not policy_kind(self.policy).needs_checkpoint:
                raise ExperimentError(f"{where}: torch_compile is for policies with a checkpoint, "
                                      f"not {self.policy}")
            if self.device != "cpu":
                raise ExperimentError(f"{where}: torch_compile {self.torch_compile} is for device "
                                      f"cpu, not {self.device}")
        if not isinstance(self.checkpoints, dict):
            raise ExperimentError(f"{where}: checkpoints must be a mapping seed -> path")
        checkpoints = {}
        for seed, path in self.checkpoints.items():
            if isinstance(seed, str) and seed.isdigit():
                seed = int(seed)
            if not _is_int(seed) or seed < 0:
                raise ExperimentError(f"{where}: checkpoints key {seed!r} is not a seed integer")
            if not isinstance(path, str) or not path:
                raise ExperimentError(f"{where}: checkpoints[{seed}] must be a path string")
            checkpoints[seed] = path
        self.checkpoints = dict(sorted(checkpoints.items()))
        if policy_kind(self.policy).needs_checkpoint:
            if not self.checkpoints:
                raise ExperimentError(f"{where}: an {self.policy} arm needs checkpoints {{seed: path}}")
            if self.seeds is not None and sorted(self.seeds) != list(self.checkpoints):
                raise ExperimentError(f"{where}: seeds of an {self.policy} arm are its checkpoint "
                                      f"keys; leave seeds out")
            self.seeds = list(self.checkpoints)
        else:
            if self.checkpoints:
                raise ExperimentError(f"{where}: a {self.policy} arm takes no checkpoints "
                                      f"(use seeds: [..])")
            seeds = [0] if self.seeds is None else self.seeds
            if (not isinstance(seeds, list) or not seeds or not all(_is_int(s) and s >= 0
                                                                    for s in seeds)
                    or len(set(seeds)) != len(seeds)):
                raise ExperimentError(f"{where}: seeds must be a list of distinct integers >= 0")
            self.seeds = sorted(seeds)


@dataclasses.dataclass
class ExperimentConfig:
    """An experiment: one task, one pose suite, several arms compared on the same poses.

    Fields:
        name: folder-safe experiment name (bags/<name>/...).
        task: "transfer_cube" or "insertion".
        pose_suite: path of the pose suite file (must be for `task`).
        pose_indices: "all" or a list of indices into the suite's poses.
        episode_length_steps: control steps per episode (50 Hz); None = the task's length (400).
        sim_config: SimConfig YAML the sim node runs with (its task is set to `task`).
        record_images: "all", "every_k" (frames 0, k, 2k, ...) or "none"; a content hash of
            every frame is recorded in all modes.
        record_every_k: k for record_images=every_k, env steps.
        image_period_steps: the sim renders and publishes images at the control steps divisible
            by this only (it sets the sim config's `image_period_steps`): 1 (the default) =
            every step. Rendering is most of a chunked step's time, and a chunked policy reads
            images only when it queries, so e.g. 20 for chunked arms (queries every 100 steps)
            and record_every_k 20 gives the same commands, rewards and recorded frames several
            times faster. It must divide record_every_k (1 with record_images=all) and every
            arm's query period: temporal_ensemble arms need 1; chunked arms query every
            n_action_steps (checked here when set, else by the policy node against the
            checkpoint's chunk size). Left out of `to_dict` when 1.
        numerics: the float32 kernels of every process that runs a policy of this experiment
            (act_policy_node.core.numerics): "portable" (the default: the same commands on
            every x86-64-v3 CPU) or "native" (the machine's fastest kernels; bit-for-bit on this
            kind of CPU only). Left out of `to_dict` at the default, so earlier experiments keep
            their hash (their bags, recorded before profiles existed, were native; their
            records say so by lacking `numerics`).
        arms: the arms, at least one.
        compare: [arm_a, arm_b], the difference reported is a minus b paired by seed; may be
            left out with a single arm.
    """

    name: str
    task: str
    pose_suite: str
    arms: List[ArmConfig]
    pose_indices: Union[str, List[int]] = "all"
    episode_length_steps: Optional[int] = None
    sim_config: str = "config/sim_cpu.yaml"
    record_images: str = "every_k"
    record_every_k: int = 20
    image_period_steps: int = 1
    numerics: str = DEFAULT_PROFILE
    compare: Optional[List[str]] = None

    def __post_init__(self):
        check_fields(self)   # types as annotated; arms given as mappings become ArmConfigs
        _check_safe_name(self.name, "name")
        try:
            get_task(self.task)
        except ValueError as exc:
            raise ExperimentError(f"task: {exc}") from None
        for field in ("pose_suite", "sim_config"):
            if not getattr(self, field):
                raise ExperimentError(f"{field} must be a path string")
        if self.pose_indices != "all":
            indices = self.pose_indices
            if (not isinstance(indices, list) or not indices or not all(i >= 0 for i in indices)
                    or len(set(indices)) != len(indices)):
                raise ExperimentError("pose_indices must be 'all' or a non-empty list of "
                                      "distinct integers >= 0")
        if self.episode_length_steps is None:
            self.episode_length_steps = get_task(self.task).episode_length_steps
        if self.episode_length_steps < 1:
            raise ExperimentError("episode_length_steps must be a positive integer")
        if self.record_images not in RECORD_IMAGE_MODES:
            raise ExperimentError(f"record_images={self.record_images!r}, expected one of "
                                  f"{RECORD_IMAGE_MODES}")
        if self.record_every_k < 1:
            raise ExperimentError("record_every_k must be a positive integer")
        try:
            check_profile(self.numerics)
        except NumericsError as exc:
            raise ExperimentError(str(exc)) from None
        self._check_arms()
        self._check_image_period()

    def _check_image_period(self):
        period = self.image_period_steps
        if not 1 <= period <= MAX_IMAGE_PERIOD_STEPS:
            raise ExperimentError(f"image_period_steps must be an integer in [1, {MAX_IMAGE_PERIOD_STEPS}], "
                                  f"got {period}")
        if period == 1:
            return
        if self.record_images == "all":
            raise ExperimentError(f"image_period_steps={period}: record_images=all keeps every frame, "
                                  f"so every step must be rendered (1)")
        if self.record_images == "every_k" and self.record_every_k % period:
            raise ExperimentError(f"image_period_steps={period} must divide record_every_k="
                                  f"{self.record_every_k}: the bag keeps the frames of those steps")
        for arm in self.arms:
            if not policy_kind(arm.policy).reads_images:
                continue
            execution = arm.execution_config
            if execution.mode != "chunked":
                raise ExperimentError(f"arm {arm.name}: {execution.mode} queries every step, so it "
                                      f"needs image_period_steps 1 (got {period})")
            if execution.n_action_steps is not None and execution.n_action_steps % period:
                raise ExperimentError(f"arm {arm.name}: queries every n_action_steps="
                                      f"{execution.n_action_steps} steps, which image_period_steps="
                                      f"{period} does not divide")

    def sim_overrides(self) -> Dict[str, Any]:
        """What the experiment sets on its sim config file's SimConfig (runner and audit alike)."""
        return {"task": self.task, "image_period_steps": self.image_period_steps}

    def _check_arms(self):
        if not self.arms:
            raise ExperimentError("arms must be a non-empty list")
        names = [arm.name for arm in self.arms]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ExperimentError(f"arms: duplicate arm name(s) {', '.join(duplicates)}")
        if self.compare is None:
            if len(self.arms) > 1:
                raise ExperimentError(f"compare: with {len(self.arms)} arms, name the two to "
                                      f"compare, e.g. compare: [{names[0]}, {names[1]}]")
            return
        if len(self.compare) != 2 or self.compare[0] == self.compare[1]:
            raise ExperimentError("compare must be a list of two different arm names [a, b]")
        for name in self.compare:
            if name not in names:
                raise ExperimentError(f"compare: unknown arm {name!r}; arms are "
                                      f"{', '.join(names)}")
        seeds_a, seeds_b = (set(self.arm(n).seeds) for n in self.compare)
        if not seeds_a & seeds_b:
            raise ExperimentError(f"compare: arms {self.compare[0]} and {self.compare[1]} share "
                                  f"no training seed to pair on")

    @property
    def runs_torch_policy(self) -> bool:
        """Whether an arm's policy kind needs a checkpoint (a torch policy: the numerics
        profile, checkpoint hashes and the policy core concern it)."""
        return any(policy_kind(arm.policy).needs_checkpoint for arm in self.arms)

    def arm(self, name: str) -> ArmConfig:
        """The arm called `name` (KeyError if none)."""
        for arm in self.arms:
            if arm.name == name:
                return arm
        raise KeyError(name)

    def to_dict(self) -> Dict[str, Any]:
        """The resolved config (defaults filled in) as plain data (arms under their YAML keys)."""
        out = {f.name: copy.deepcopy(getattr(self, f.name)) for f in dataclasses.fields(self)}
        out["arms"] = [arm.to_dict() for arm in self.arms]
        if self.image_period_steps == 1:   # the default stays out: earlier experiments keep their hash
            del out["image_period_steps"]
        if self.numerics == DEFAULT_PROFILE:
            del out["numerics"]
        return out

    @classmethod
    def from_record(cls, record: Dict[str, Any]) -> "ExperimentConfig":
        """The config that `to_dict` gave (plus the optional record keys "experiment_hash" and
        "numerics_kernels", ignored)."""
        return cls(**{k: v for k, v in record.items() if k not in ("experiment_hash", "numerics_kernels")})


class Episode(NamedTuple):
    """One cell of the experiment grid."""

    arm: str
    seed: int
    pose_index: int


def parse_overrides(items: Optional[Iterable[str]]) -> Dict[str, Any]:
    """["key=value", ...] -> {key: value}, values parsed as YAML; keys must be OVERRIDABLE."""
    try:
        return parse_key_values(items, allowed=OVERRIDABLE)
    except ConfigError as exc:
        raise ExperimentError(str(exc)) from None


def load_experiment_suite(cfg: ExperimentConfig, root=None) -> Dict[str, Any]:
    """Load the experiment's pose suite, checked for its task and that pose_indices exist."""
    path = resolve_path(cfg.pose_suite, root)
    try:
        suite = load_pose_suite(path, expected_task=cfg.task)
    except SuiteError as exc:
        raise ExperimentError(f"pose_suite: {exc}") from None
    if cfg.pose_indices != "all":
        bad = [i for i in cfg.pose_indices if i >= suite["count"]]
        if bad:
            raise ExperimentError(f"pose_indices: {bad} out of range for {cfg.pose_suite} "
                                  f"({suite['count']} poses)")
    return suite


def check_experiment_files(cfg: ExperimentConfig, root=None,
                           arms: Optional[Iterable[str]] = None,
                           seeds: Optional[Iterable[int]] = None) -> None:
    """Check that the sim config, pose suite and every checkpoint (.safetensors + .json) exist,
    and a LeRobot folder's config and statistics (`_check_lerobot_folder`); with `arms` /
    `seeds`, only the checkpoints of the selected cells (see `select_cells`)."""
    if not resolve_path(cfg.sim_config, root).is_file():
        raise ExperimentError(f"sim_config: no such file {cfg.sim_config}")
    load_experiment_suite(cfg, root)
    for arm in cfg.arms:
        if arms is not None and arm.name not in set(arms):
            continue
        for seed, stem in arm.checkpoints.items():
            if seeds is not None and seed not in set(seeds):
                continue
            suffix = _missing_checkpoint_file(stem, root)
            if suffix:
                raise ExperimentError(f"arms.{arm.name}.checkpoints[{seed}]: missing "
                                      f"checkpoint file {stem}{suffix}")
            if resolve_path(stem, root).is_dir():   # a LeRobot folder: its JSON and statistics
                _check_lerobot_folder(resolve_path(stem, root), f"arms.{arm.name}.checkpoints[{seed}]")


def _check_lerobot_folder(folder: pathlib.Path, where: str) -> None:
    """ExperimentError naming `where` for a LeRobot folder the policy node would refuse on what
    it can check without its weights (lerobot_checkpoint.check_lerobot_folder): before any episode."""
    from act_policy_node.core.lerobot_checkpoint import LeRobotCheckpointError, check_lerobot_folder

    try:
        check_lerobot_folder(folder)
    except LeRobotCheckpointError as exc:
        raise ExperimentError(f"{where}: {exc}") from None


def _missing_checkpoint_file(stem: str, root=None) -> Optional[str]:
    """The first of '.safetensors' / '.json' that checkpoint `stem` lacks, else None (a folder
    is a LeRobot pretrained_model: the first of '/config.json', '/model.safetensors' it lacks)."""
    base = resolve_path(stem, root)
    if base.is_dir():
        return next((f"/{name}" for name in ("config.json", "model.safetensors")
                     if not (base / name).is_file()), None)
    return next((suffix for suffix in (".safetensors", ".json")
                 if not base.with_name(base.name + suffix).is_file()), None)


def seeds_with_checkpoints(cfg: ExperimentConfig, root=None) -> List[int]:
    """Training seeds whose checkpoints exist on disk for every act arm that has the seed
    (scripted arms need none): the seeds that can run while a zoo is trained seed by seed."""
    seeds = sorted({s for arm in cfg.arms for s in arm.seeds})
    return [s for s in seeds if all(_missing_checkpoint_file(arm.checkpoints[s], root) is None
                                    for arm in cfg.arms if s in arm.checkpoints)]


def load_experiment(path, overrides: Optional[Dict[str, Any]] = None, root=None,
                    check_files: bool = True, arms: Optional[Iterable[str]] = None,
                    seeds: Optional[Iterable[int]] = None) -> ExperimentConfig:
    """ExperimentConfig from a YAML file, `overrides` on top, validated.

    Args:
        path: the config file.
        overrides: top-level settings replacing the file's (see `parse_overrides`).
        root: repository root for relative paths (see `repo_root`).
        check_files: also check the pose suite, sim config and checkpoints on disk.
        arms, seeds: the cells to be run (None = all): they must exist in the config, and
            only their checkpoints are checked on disk.
    Raises:
        ExperimentError: one line, naming the file and the field.
    """
    path = pathlib.Path(path)
    bad = [key for key in overrides or {} if key not in OVERRIDABLE]
    if bad:
        raise ExperimentError(f"{path}: override: {bad[0]!r} is not an overridable setting")
    try:
        cfg = load_config_file(ExperimentConfig, path, overrides)
    except ConfigError as exc:   # already "path: key: ..."
        raise ExperimentError(str(exc)) from None
    try:
        select_cells(cfg, arms, seeds)
        if check_files:
            check_experiment_files(cfg, root, arms, seeds)
        return cfg
    except ExperimentError as exc:
        raise ExperimentError(f"{path}: {exc}") from None


def experiment_hash(cfg: ExperimentConfig) -> str:
    """sha256 hex of the canonical JSON (sorted keys, no spaces) of the resolved config."""
    text = json.dumps(cfg.to_dict(), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def selected_pose_indices(cfg: ExperimentConfig, suite: Dict[str, Any]) -> List[int]:
    """The pose indices the experiment runs, in the order given ('all' = 0..count-1)."""
    if cfg.pose_indices == "all":
        return list(range(suite["count"]))
    return list(cfg.pose_indices)


def episode_grid(cfg: ExperimentConfig, suite: Dict[str, Any]) -> List[Episode]:
    """Every (arm, seed, pose_index) to run, in a fixed order.

    Order: seeds ascending (union over arms), then arms in config order, then poses; so one
    policy process serves all poses of an (arm, seed), and an interrupted run has finished
    whole seeds of every arm first (complete pairs for the comparison).
    """
    poses = selected_pose_indices(cfg, suite)
    seeds = sorted({s for arm in cfg.arms for s in arm.seeds})
    return [Episode(arm.name, seed, pose) for seed in seeds for arm in cfg.arms
            if seed in arm.seeds for pose in poses]


def select_cells(cfg: ExperimentConfig, arms: Optional[Iterable[str]] = None,
                 seeds: Optional[Iterable[int]] = None) -> None:
    """Check a selection of arms / training seeds (None = all) against the config; raise
    ExperimentError naming an arm or seed that the experiment does not have."""
    known_arms = [a.name for a in cfg.arms]
    known_seeds = sorted({s for a in cfg.arms for s in a.seeds})
    for name in arms or ():
        if name not in known_arms:
            raise ExperimentError(f"arm {name!r} is not in the experiment (arms: {known_arms})")
    for seed in seeds or ():
        if seed not in known_seeds:
            raise ExperimentError(f"seed {seed} is not in the experiment (seeds: {known_seeds})")


def episode_relpath(experiment: str, arm: str, seed: int, pose_index: int) -> pathlib.Path:
    """Folder of one episode under the bags root: <experiment>/<arm>/seed<k>/pose<i>."""
    return pathlib.Path(experiment) / arm / f"seed{seed}" / f"pose{pose_index}"
