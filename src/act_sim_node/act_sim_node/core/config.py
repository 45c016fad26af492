"""SimConfig: the simulation's one typed config, loaded from config/sim*.yaml.

`load_sim_config(path, overrides)` reads it with the shared loader (typed_config.py: safe YAML,
unknown keys and wrong types refused by name, `key=value` overrides from `parse_overrides`);
ranges are checked in `__post_init__`. The sim node's ROS parameters are
`typed_config.to_ros_params(SimConfig)` / `from_ros_params`.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Dict, List, Optional

from .constants import SCENE_CAMERAS
from .tasks import get_task, task_names
from .typed_config import ConfigError, check_fields, load_config_file, parse_overrides


#: Largest `image_period_steps` (longer than any episode: only step 0 is rendered).
MAX_IMAGE_PERIOD_STEPS = 100_000


@dataclasses.dataclass
class SimConfig:
    """Settings of one simulated ALOHA task.

    Attributes:
        task: a registered task name (tasks.task_names(): transfer_cube (default), insertion).
        episode_length_steps: control steps per episode; None = the task's registered length
            (Task.episode_length_steps: 400 for both tasks; Task.human_episode_length_steps
            when `human_length`: 400 for transfer_cube, 500 for insertion).
        human_length: use the human-demonstration episode length.
        cameras: camera names to render ([] renders nothing).
        image_height_px, image_width_px: rendered image size (ACT's original: 480 x 640).
        render_shadows: shadows on (stock look, ~60 ms/frame on CPU) or off (~10 ms).
        render_offscreen_samples: offscreen multisampling (stock 4, fastest 0).
        image_period_steps: the cameras are rendered (and the sim node publishes images) at
            the control steps divisible by this only: 1 (the default) = every step; e.g. 20
            for chunked policies that query every 100 steps while a bag keeps every 20th frame.
            Rendering is most of a chunked step's time, and a frame nobody reads changes
            nothing else (docs/interfaces.md, docs/performance.md). Left out of `to_dict`
            when 1, so records written before it existed read the same.
    """

    task: str = task_names()[0]   # the first registered task: transfer_cube
    episode_length_steps: Optional[int] = None
    human_length: bool = False
    cameras: List[str] = dataclasses.field(default_factory=lambda: ["top"])
    image_height_px: int = 480
    image_width_px: int = 640
    render_shadows: bool = False
    render_offscreen_samples: int = 0
    image_period_steps: int = 1

    def __post_init__(self):
        check_fields(self)
        if self.task not in task_names():
            raise ConfigError(f"task: unknown {self.task!r}; expected one of {', '.join(task_names())}")
        if self.episode_length_steps is not None and self.episode_length_steps < 1:
            raise ConfigError(f"episode_length_steps: must be >= 1, got {self.episode_length_steps}")
        for name in self.cameras:
            if name not in SCENE_CAMERAS:
                raise ConfigError(f"cameras: unknown camera {name!r}; scene has {', '.join(SCENE_CAMERAS)}")
        if len(set(self.cameras)) != len(self.cameras):
            raise ConfigError(f"cameras: duplicate names in {self.cameras}")
        for name in ("image_height_px", "image_width_px"):
            value = getattr(self, name)
            if not 8 <= value <= 2048:
                raise ConfigError(f"{name}: must be an integer in [8, 2048], got {value!r}")
        if not 0 <= self.render_offscreen_samples <= 16:
            raise ConfigError(f"render_offscreen_samples: must be in [0, 16], got {self.render_offscreen_samples!r}")
        if not 1 <= self.image_period_steps <= MAX_IMAGE_PERIOD_STEPS:
            raise ConfigError(f"image_period_steps: must be an integer in [1, {MAX_IMAGE_PERIOD_STEPS}], "
                              f"got {self.image_period_steps!r}")

    @property
    def episode_steps(self) -> int:
        """The resolved episode length in control steps."""
        if self.episode_length_steps is not None:
            return int(self.episode_length_steps)
        return get_task(self.task).episode_steps(bool(self.human_length))

    def renders_at(self, step: int) -> bool:
        """Whether the cameras are rendered for the observation of control step `step`."""
        return bool(self.cameras) and step % self.image_period_steps == 0

    def to_dict(self) -> Dict[str, Any]:
        out = dataclasses.asdict(self)
        if self.image_period_steps == 1:
            del out["image_period_steps"]
        return out


def load_sim_config(path=None, overrides: Optional[Dict[str, Any]] = None) -> SimConfig:
    """SimConfig from an optional YAML file, then `overrides` on top (ConfigError naming the
    file and key otherwise)."""
    return load_config_file(SimConfig, path, overrides, None if path is not None else "sim config")


__all__ = ["ConfigError", "MAX_IMAGE_PERIOD_STEPS", "SimConfig", "load_sim_config", "parse_overrides"]
