"""SimConfig: the simulation's one typed config, loaded from config/sim*.yaml.

`load_sim_config(path, overrides)` reads YAML (safe loader: no tags, nothing executes), rejects
unknown keys by name, applies `key=value` overrides (values parsed as YAML scalars/lists), and
validates in `__post_init__`.
"""
from __future__ import annotations

import dataclasses
import pathlib
from typing import Any, Dict, Iterable, List, Optional

import yaml

from .constants import SCENE_CAMERAS
from .tasks import get_task, task_names


class ConfigError(ValueError):
    """A config file or override that cannot be used; the message names the field."""


@dataclasses.dataclass
class SimConfig:
    """Settings of one simulated ALOHA task.

    Attributes:
        task: a registered task name (tasks.task_names(): transfer_cube (default), insertion).
        episode_length_steps: control steps per episode; None = the task's registered length
            (Task.episode_length_steps: 400 for both tasks; Task.human_episode_length_steps
            when `human_length`: 400 for transfer_cube, 500 for insertion).
        human_length: use the human-demonstration episode length.
        cameras: camera names to render each step ([] renders nothing).
        image_height_px, image_width_px: rendered image size (ACT's original: 480 x 640).
        render_shadows: shadows on (stock look, ~60 ms/frame on CPU) or off (~10 ms).
        render_offscreen_samples: offscreen multisampling (stock 4, fastest 0).
    """

    task: str = task_names()[0]   # the first registered task: transfer_cube
    episode_length_steps: Optional[int] = None
    human_length: bool = False
    cameras: List[str] = dataclasses.field(default_factory=lambda: ["top"])
    image_height_px: int = 480
    image_width_px: int = 640
    render_shadows: bool = False
    render_offscreen_samples: int = 0

    def __post_init__(self):
        if not isinstance(self.task, str) or self.task not in task_names():
            raise ConfigError(f"task: unknown {self.task!r}; expected one of {', '.join(task_names())}")
        if self.episode_length_steps is not None and int(self.episode_length_steps) < 1:
            raise ConfigError(f"episode_length_steps: must be >= 1, got {self.episode_length_steps}")
        if isinstance(self.cameras, str):
            raise ConfigError("cameras: must be a list of camera names, got a string")
        self.cameras = list(self.cameras)
        for name in self.cameras:
            if name not in SCENE_CAMERAS:
                raise ConfigError(f"cameras: unknown camera {name!r}; scene has {', '.join(SCENE_CAMERAS)}")
        if len(set(self.cameras)) != len(self.cameras):
            raise ConfigError(f"cameras: duplicate names in {self.cameras}")
        for name in ("image_height_px", "image_width_px"):
            value = getattr(self, name)
            if not isinstance(value, int) or not 8 <= value <= 2048:
                raise ConfigError(f"{name}: must be an integer in [8, 2048], got {value!r}")
        if not isinstance(self.render_offscreen_samples, int) or not 0 <= self.render_offscreen_samples <= 16:
            raise ConfigError(f"render_offscreen_samples: must be in [0, 16], got {self.render_offscreen_samples!r}")

    @property
    def episode_steps(self) -> int:
        """The resolved episode length in control steps."""
        if self.episode_length_steps is not None:
            return int(self.episode_length_steps)
        return get_task(self.task).episode_steps(bool(self.human_length))

    def to_dict(self) -> Dict[str, Any]:
        return dataclasses.asdict(self)


def parse_overrides(items: Iterable[str]) -> Dict[str, Any]:
    """["key=value", ...] -> {key: value} with values parsed as YAML (so 3 is int, [a] a list)."""
    out = {}
    for item in items or ():
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"override {item!r}: expected key=value")
        try:
            out[key.strip()] = yaml.safe_load(raw) if raw.strip() else None
        except yaml.YAMLError as exc:
            raise ConfigError(f"override {item!r}: value is not valid YAML ({exc})") from None
    return out


def load_yaml_mapping(path) -> Dict[str, Any]:
    """Read a YAML file that must hold a mapping; errors are ConfigError with the path."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such config file")
    try:
        loaded = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else "parse error"
        raise ConfigError(f"{path}: malformed YAML ({first})") from None
    if loaded is None:
        return {}
    if not isinstance(loaded, dict):
        raise ConfigError(f"{path}: expected a mapping of settings, got {type(loaded).__name__}")
    return loaded


def build_dataclass(cls, values: Dict[str, Any], source: str):
    """Instantiate dataclass `cls` from `values`, naming unknown keys and bad fields."""
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"{source}: unknown setting(s) {', '.join(unknown)} for {cls.__name__}")
    try:
        return cls(**values)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{source}: {exc}") from None


def load_sim_config(path=None, overrides: Optional[Dict[str, Any]] = None) -> SimConfig:
    """SimConfig from an optional YAML file, then `overrides` on top."""
    values: Dict[str, Any] = load_yaml_mapping(path) if path is not None else {}
    values.update(overrides or {})
    return build_dataclass(SimConfig, values, str(path) if path is not None else "sim config")
