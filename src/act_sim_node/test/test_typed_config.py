"""typed_config: the one loader of the dataclass configs, against hostile YAML and overrides."""
import dataclasses
from typing import Dict, List, Optional, Union

import pytest

from act_sim_node.core.config import SimConfig, load_sim_config
from act_sim_node.core.typed_config import (ConfigError, build_config, check_fields, from_ros_params,
                                            load_config_file, parse_overrides, to_ros_params)


@dataclasses.dataclass
class Inner:
    rate_hz: float = 50.0
    names: List[str] = dataclasses.field(default_factory=lambda: ["a"])

    def __post_init__(self):
        check_fields(self)
        if self.rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0 (got {self.rate_hz})")


@dataclasses.dataclass
class Outer:
    steps: int = 3
    flag: bool = False
    limit: Optional[int] = None
    which: Union[str, List[int]] = "all"
    table: Dict[int, str] = dataclasses.field(default_factory=dict)
    inner: Inner = dataclasses.field(default_factory=Inner)
    items: List[Inner] = dataclasses.field(default_factory=list)

    def __post_init__(self):
        check_fields(self)


def _error(values, source="cfg.yaml"):
    with pytest.raises(ConfigError) as err:
        build_config(Outer, values, source)
    message = str(err.value)
    assert "\n" not in message and message.startswith(source + ": ")
    return message


def test_types_are_checked_against_the_fields():
    cfg = build_config(Outer, {"steps": 5, "limit": None, "which": [1, 2], "table": {0: "x"},
                               "inner": {"rate_hz": 10}, "items": [{"names": ["b"]}]}, "cfg")
    assert cfg == Outer(5, False, None, [1, 2], {0: "x"}, Inner(10.0), [Inner(names=["b"])])
    assert isinstance(cfg.inner.rate_hz, float)
    assert build_config(Inner, {"rate_hz": "1e-5"}, "cfg").rate_hz == 1e-5   # PyYAML's 1e-5 is a str
    assert "steps: expected an integer, got 2.5" in _error({"steps": 2.5})
    assert "steps: expected an integer, got True" in _error({"steps": True})
    assert "steps: expected an integer, got '3'" in _error({"steps": "3"})
    assert "flag: expected true or false, got 'yes please'" in _error({"flag": "yes please"})
    assert "limit: expected an integer, got 'x' (or null)" in _error({"limit": "x"})
    assert "which: expected a string or a list" in _error({"which": 3})
    assert "which[1]: expected an integer" in _error({"which": [1, "b"]})
    assert "table[0]: expected a string" in _error({"table": {0: 1}})


def test_nested_configs_are_named_in_errors():
    assert "inner: unknown key(s) rate for Inner" in _error({"inner": {"rate": 1}})
    assert "items[1]: names: expected a list" in _error({"items": [{}, {"names": "a"}]})
    assert "inner: rate_hz must be > 0" in _error({"inner": {"rate_hz": -1}})
    assert "inner: expected a mapping of Inner settings" in _error({"inner": [1]})


@pytest.mark.parametrize("value", [float("nan"), float("inf"), "nan", ".inf", "-.inf"])
def test_floats_must_be_finite(value):
    with pytest.raises(ConfigError, match="rate_hz: expected a finite number"):
        build_config(Inner, {"rate_hz": value}, "cfg")


@pytest.mark.parametrize("text, needle", [
    ("steps: [1, 2\n", "malformed YAML at line"),
    ("- 1\n- 2\n", "expected a mapping of settings, got list"),
    ("just a string\n", "expected a mapping of settings, got str"),
    ("42\n", "expected a mapping of settings, got int"),
    ("steps: !!python/object/apply:os.system [echo hi]\n", "malformed YAML"),
    ("stepz: 3\n", "unknown key(s) stepz for Outer; known keys are"),
    ("steps: .nan\n", "steps: expected an integer"),
    ("inner: {rate_hz: .nan}\n", "inner: rate_hz: expected a finite number"),
    ("inner: {rate_hz: !!float nan}\n", "expected a finite number"),
    ("flag: 1\n", "flag: expected true or false, got 1"),
])
def test_hostile_yaml_gives_one_line_naming_file_and_key(tmp_path, text, needle):
    path = tmp_path / "cfg.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config_file(Outer, path)
    assert needle in str(err.value) and str(err.value).startswith(str(path))
    assert "\n" not in str(err.value)


def test_binary_and_missing_files(tmp_path):
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00steps: 1")
    with pytest.raises(ConfigError, match="malformed YAML"):
        load_config_file(Outer, tmp_path / "bin.yaml")
    with pytest.raises(ConfigError, match="nope.yaml: no such config file"):
        load_config_file(Outer, tmp_path / "nope.yaml")
    (tmp_path / "empty.yaml").write_text("")
    assert load_config_file(Outer, tmp_path / "empty.yaml") == Outer()


def test_overrides_are_yaml_typed_and_may_nest(tmp_path):
    path = tmp_path / "cfg.yaml"
    path.write_text("steps: 4\ninner: {rate_hz: 20, names: [x]}\n")
    overrides = parse_overrides(["flag=true", "inner.rate_hz=5", "which=[0, 3]"])
    assert overrides == {"flag": True, "inner": {"rate_hz": 5}, "which": [0, 3]}
    cfg = load_config_file(Outer, path, overrides)
    assert cfg == Outer(steps=4, flag=True, which=[0, 3], inner=Inner(5.0, ["x"]))
    for bad, needle in [("steps", "expected key=value"), ("=3", "expected key=value"),
                        ("a..b=1", "expected key=value"), ("steps=[1", "not valid YAML")]:
        with pytest.raises(ConfigError, match=needle):
            parse_overrides([bad])
    with pytest.raises(ConfigError, match="'flag' is not an overridable setting"):
        parse_overrides(["flag=1"], allowed=("steps",))
    with pytest.raises(ConfigError, match="unknown key"):
        load_config_file(Outer, path, parse_overrides(["inner.rate=1"]))


def test_sim_config_ros_parameters_round_trip(tmp_path):
    cfg = SimConfig(task="insertion", cameras=[], episode_length_steps=None)
    params = to_ros_params(cfg)
    assert params["episode_length_steps"] == 0 and params["cameras"] == [""]
    assert from_ros_params(SimConfig, params) == cfg
    full = SimConfig(cameras=["top", "angle"], episode_length_steps=12, human_length=True)
    assert from_ros_params(SimConfig, to_ros_params(full)) == full
    with pytest.raises(ConfigError, match="ROS parameters: image_width_px: expected an integer"):
        from_ros_params(SimConfig, {**params, "image_width_px": 1.5})


def test_sim_config_uses_the_shared_checks(tmp_path):
    path = tmp_path / "sim.yaml"
    path.write_text("image_width_px: wide\n")
    with pytest.raises(ConfigError, match="sim.yaml: image_width_px: expected an integer, got 'wide'"):
        load_sim_config(path)
    with pytest.raises(ConfigError, match="cameras: expected a list"):
        SimConfig(cameras="top")
