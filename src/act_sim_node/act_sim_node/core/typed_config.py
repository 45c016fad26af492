"""The one loader of the harness's dataclass configs and their `key=value` overrides.

SimConfig (config/sim*.yaml), PolicyConfig (config/policy/*.yaml) and ExperimentConfig
(config/experiments/*.yaml, with its ArmConfig entries) are all read the same way:

    cfg = load_config_file(SimConfig, "config/sim_cpu.yaml", parse_overrides(["image_width_px=80"]))

1. `load_yaml_mapping(path)`: the file must exist and hold a mapping (safe loader: no tags,
   nothing executes; an empty file is {}), within the bounds of `safe_files` (at most
   MAX_CONFIG_BYTES, nesting and aliases bounded; a FIFO or device is refused unread).
2. `parse_overrides(["key=value", ...])`: each value is read as YAML (`3` is an int, `[a, b]`
   a list, `true` a bool); `a.b=1` sets key b of the nested config under key a. Overrides go
   on top of the file (`merge_overrides`).
3. `build_config(cls, values, source)`: every key must be a parameter of `cls` (its
   constructor; for a plain dataclass, its fields), and every value must fit that parameter's
   annotation (`check_value`): bool is only true/false, int only an integer (not a bool, not
   2.5, not "3"), float a finite number (an int, or a decimal string such as `1e-5`, which
   PyYAML reads as a string, is converted), str a string, List[X] / Dict[K, V] / Optional /
   Union as written, a nested config dataclass a mapping built with the same rules (the
   nesting is named in errors: `arms[1]: ...`). Then `cls(**values)` validates ranges in its `__post_init__`.

Every error is one ConfigError line naming the file (or "override") and the key, e.g.
`config/sim.yaml: image_width_px: expected an integer, got 'wide'`.

ROS parameters: `to_ros_params(cfg)` / `from_ros_params(cls, values)` map a flat config to
ROS-typed parameter values and back (None -> 0 for Optional[int], -> "" for Optional[str];
an empty list of strings -> [""], because ROS cannot type an empty array).

No ROS here (sim core): the sim, policy and orchestrator packages all use it.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import pathlib
import re
import typing
from typing import Any, Dict, Iterable, Mapping, Optional

import yaml

from . import safe_files

#: A decimal number as YAML 1.2 writes it; PyYAML (YAML 1.1) reads `1e-5` as a string.
_DECIMAL = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


class ConfigError(ValueError):
    """A config file, override or parameter that cannot be used; one line naming the key."""


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


@functools.lru_cache(maxsize=None)
def config_types(cls) -> Dict[str, Any]:
    """{key: annotation} of the keys `cls` accepts: its constructor's parameters (a plain
    dataclass: its fields; a class with its own __init__, e.g. ArmConfig: that signature)."""
    hints = typing.get_type_hints(cls.__init__)
    hints.pop("return", None)
    return hints


@functools.lru_cache(maxsize=None)
def _field_types(cls) -> Dict[str, Any]:
    """{field: annotation} of dataclass `cls` (string annotations resolved)."""
    return typing.get_type_hints(cls)


def is_config_class(tp: Any) -> bool:
    """True for a class this loader builds from a mapping (a dataclass)."""
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _type_name(tp: Any) -> str:
    names = {bool: "true or false", int: "an integer", float: "a finite number", str: "a string",
             list: "a list", dict: "a mapping", type(None): "null"}
    if tp in names:
        return names[tp]
    origin = typing.get_origin(tp)
    if origin is typing.Union:
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is list:
        return f"a list (each {_type_name(typing.get_args(tp)[0])})" if typing.get_args(tp) else "a list"
    if origin is dict:
        return "a mapping"
    if is_config_class(tp):
        return f"a mapping of {tp.__name__} settings"
    return getattr(tp, "__name__", str(tp))


def _same_shape(value: Any, tp: Any) -> bool:
    """Whether `value` has the outer type of annotation `tp` (list for List[int], ...)."""
    outer = typing.get_origin(tp) or tp
    if is_config_class(tp):
        outer = Mapping
    return isinstance(outer, type) and isinstance(value, outer)


def check_value(value: Any, tp: Any, where: str) -> Any:
    """`value` checked against annotation `tp` (and converted where the module docstring says);
    raises ConfigError "where: expected ..., got ..." otherwise."""
    if tp is Any or tp is object:
        return value
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Union:
        if value is None and type(None) in args:
            return None
        errors = {}
        for option in (a for a in args if a is not type(None)):
            try:
                return check_value(value, option, where)
            except ConfigError as exc:
                errors[option] = str(exc)
        # One option of the value's own shape (a list for List[int]): its message says more.
        shaped = [o for o in errors if len(errors) == 1 or _same_shape(value, o)]
        if len(shaped) == 1:
            raise ConfigError(errors[shaped[0]] + (" (or null)" if type(None) in args else ""))
        raise ConfigError(f"{where}: expected {_type_name(tp)}, got {_short(value)}")
    if tp is type(None):
        if value is None:
            return None
    elif tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        number = value
        if isinstance(value, str) and _DECIMAL.match(value.strip()):
            number = float(value)
        if isinstance(number, (int, float)) and not isinstance(number, bool):
            if not math.isfinite(number):
                raise ConfigError(f"{where}: expected a finite number, got {_short(value)}")
            return float(number)
    elif tp is str:
        if isinstance(value, str):
            return value
    elif tp is list or origin is list:
        if isinstance(value, (list, tuple)):
            if not args:
                return list(value)
            return [check_value(v, args[0], f"{where}[{i}]") for i, v in enumerate(value)]
    elif tp is dict or origin is dict:
        if isinstance(value, Mapping):
            if not args:
                return dict(value)
            return {k: check_value(v, args[1], f"{where}[{k}]") for k, v in value.items()}
    elif is_config_class(tp):
        if isinstance(value, tp):
            return value
        if isinstance(value, Mapping):
            return build_config(tp, value, where)
    else:
        raise TypeError(f"{where}: annotation {tp!r} is not supported by typed_config")
    raise ConfigError(f"{where}: expected {_type_name(tp)}, got {_short(value)}")


def check_fields(obj) -> None:
    """Check (and convert, as `check_value`) every field of dataclass instance `obj` in place:
    the first line of a config's __post_init__, so direct construction is typed too."""
    types = _field_types(type(obj))
    for f in dataclasses.fields(obj):
        value = check_value(getattr(obj, f.name), types[f.name], f.name)
        object.__setattr__(obj, f.name, value)


def build_config(cls, values: Mapping[str, Any], source: str):
    """`cls(**values)` after the key and type checks; every failure is ConfigError
    "source: key: what is wrong" (one line)."""
    if not isinstance(values, Mapping):
        raise ConfigError(f"{source}: expected a mapping of {cls.__name__} settings, "
                          f"got {type(values).__name__}")
    types = config_types(cls)
    unknown = sorted(str(k)[:40] for k in values if k not in types)
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {', '.join(unknown)} for {cls.__name__}; "
                          f"known keys are {', '.join(sorted(types))}")
    try:
        checked = {k: check_value(v, types[k], k) for k, v in values.items()}
        return cls(**checked)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {_one_line(exc)}") from None
    except TypeError as exc:
        if "required" not in str(exc):
            raise ConfigError(f"{source}: {_one_line(exc)}") from None
        missing = re.findall(r"'(\w+)'", str(exc))
        raise ConfigError(f"{source}: missing required key(s) {', '.join(missing) or exc}") from None
    except ValueError as exc:
        raise ConfigError(f"{source}: {_one_line(exc)}") from None


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def load_yaml_mapping(path) -> Dict[str, Any]:
    """The mapping a YAML file holds ({} for an empty file); ConfigError naming the path when
    the file is missing, malformed (with its line) or not a mapping."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such config file")
    try:
        text = safe_files.read_bytes(path, safe_files.MAX_CONFIG_BYTES, ConfigError, follow_symlinks=True)
        loaded = safe_files.parse_yaml(text.decode("utf-8"), str(path), ConfigError)
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or type(exc).__name__
        raise ConfigError(f"{path}: malformed YAML{where} ({problem})") from None
    if loaded is None:
        return {}
    if not isinstance(loaded, dict):
        raise ConfigError(f"{path}: expected a mapping of settings, got {type(loaded).__name__}")
    return loaded


def parse_overrides(items: Optional[Iterable[str]], allowed: Optional[Iterable[str]] = None) -> Dict[str, Any]:
    """["key=value", "a.b=value", ...] -> {key: value, a: {b: value}} with values read as YAML.

    Args:
        allowed: the top-level keys that may be overridden (None = any; the config's own
            key check refuses unknown ones when it is built).
    Raises:
        ConfigError: "override 'item': ..." for a missing '=', an empty key, a key not in
            `allowed`, or a value that is not YAML; "override 'key': ..." for a value over a
            bound of `safe_files` (length, nesting, aliases).
    """
    out: Dict[str, Any] = {}
    allowed = None if allowed is None else tuple(allowed)
    for item in items or ():
        key, sep, raw = item.partition("=")
        path = [part.strip() for part in key.split(".")]
        if not sep or not all(path):
            raise ConfigError(f"override {item!r}: expected key=value")
        if allowed is not None and path[0] not in allowed:
            raise ConfigError(f"override {item!r}: {path[0]!r} is not an overridable setting "
                              f"({', '.join(allowed)})")
        try:
            value = safe_files.parse_yaml(raw, f"override {key.strip()[:40]!r}", ConfigError) \
                if raw.strip() else None
        except yaml.YAMLError:
            raise ConfigError(f"override {item!r}: value is not valid YAML") from None
        target = out
        for part in path[:-1]:
            target = target.setdefault(part, {})
            if not isinstance(target, dict):
                raise ConfigError(f"override {item!r}: {part!r} is set to a value and nested")
        target[path[-1]] = value
    return out


def merge_overrides(values: Mapping[str, Any], overrides: Optional[Mapping[str, Any]]) -> Dict[str, Any]:
    """`values` with `overrides` on top; nested mappings merge key by key."""
    out = dict(values)
    for key, value in (overrides or {}).items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge_overrides(out[key], value)
        else:
            out[key] = value
    return out


def load_config_file(cls, path=None, overrides: Optional[Mapping[str, Any]] = None,
                     source: Optional[str] = None):
    """`cls` from an optional YAML file with `overrides` (see parse_overrides) on top.
    Errors are ConfigError lines starting with the path (or `source`, or the class name)."""
    values = load_yaml_mapping(path) if path is not None else {}
    values = merge_overrides(values, overrides)
    return build_config(cls, values, source or (str(path) if path is not None else cls.__name__))


# ---------------------------------------------------------------------------- ROS parameters
def _ros_unset(tp: Any) -> Any:
    """The ROS stand-in for None of an Optional[tp] field."""
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    base = args[0] if len(args) == 1 else None
    stand_ins = {int: 0, float: 0.0, str: ""}
    if base not in stand_ins:
        raise TypeError(f"no ROS parameter form for {tp!r}")
    return stand_ins[base]


def _is_optional(tp: Any) -> bool:
    return typing.get_origin(tp) is typing.Union and type(None) in typing.get_args(tp)


def _is_str_list(tp: Any) -> bool:
    return typing.get_origin(tp) is list and typing.get_args(tp) == (str,)


def to_ros_params(cfg) -> Dict[str, Any]:
    """{field: ROS-typed value} of a flat config dataclass (see the module docstring)."""
    types = _field_types(type(cfg))
    out = {}
    for f in dataclasses.fields(cfg):
        value, tp = getattr(cfg, f.name), types[f.name]
        if value is None and _is_optional(tp):
            value = _ros_unset(tp)
        elif _is_str_list(tp) and not value:
            value = [""]
        out[f.name] = list(value) if isinstance(value, list) else value
    return out


def from_ros_params(cls, params: Mapping[str, Any], source: str = "ROS parameters"):
    """Inverse of `to_ros_params`: stand-ins back to None / [], then `build_config`."""
    types = config_types(cls)
    values = {}
    for key, value in params.items():
        tp = types.get(key)
        if tp is not None and _is_optional(tp) and value == _ros_unset(tp) and not isinstance(value, bool):
            value = None
        elif tp is not None and _is_str_list(tp) and isinstance(value, (list, tuple)):
            value = [v for v in value if v != ""]
        values[key] = value
    return build_config(cls, values, source)
