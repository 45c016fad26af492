"""Bounds on every file the harness reads, and the readers that keep them.

Every bound is checked before the memory it protects is allocated: a file's size before it is
read (`read(max + 1)`), JSON and YAML nesting and YAML's expanded size (aliases counted each time
they are used) before anything is built from them, an HDF5 dataset's shape and dtype (its
metadata) before its data is read, a pose count before a pose is drawn.

    bound                    value       what it bounds (the largest real use)
    MAX_CONFIG_BYTES         1 MiB       a config YAML file, one `--set` value (configs: < 4 KiB)
    MAX_POSE_SUITE_BYTES     4 MiB       a pose suite file (512 insertion poses: 72 KiB)
    MAX_POSES                10_000      poses of a suite, `act-eval poses --count` (512)
    MAX_JSON_BYTES           64 MiB      a JSON file: manifest, LeRobot config / pipeline, records
    MAX_NESTING_DEPTH        100         JSON and YAML containers inside containers (< 10)
    MAX_YAML_NODES           1_000_000   YAML nodes after alias expansion (a 512-pose suite: 7.7k)
    MAX_EPISODE_STEPS        100_000     steps of one HDF5 episode (2000 s at 50 Hz; 500)
    MAX_STATE_DIM            64          values per step of a 2-D HDF5 dataset, (T, D) (14)
    MAX_IMAGE_SIDE_PX        4096        height and width of an HDF5 image dataset (480 x 640)
    MAX_HDF5_DATASET_BYTES   4 GiB       one HDF5 dataset read whole (500 x 480 x 640 x 3: 0.46 GB)

`ACT_FILE_LIMITS_SCALE=K` (an integer 1..1000) multiplies every bound by K, for a legitimate
file larger than these; every refusal names the bound and this variable.

Readers raise `error` (default FileBoundError, a ValueError), so a caller keeps its own error
type: `read_bytes(path, MAX_CONFIG_BYTES, error=ConfigError)`. Messages are one line naming the
file. No ROS here (sim core): all three packages use it.
"""
from __future__ import annotations

import json
import os
import re
import stat
from typing import Any, Optional, Sequence, Type

import numpy as np
import yaml

MAX_CONFIG_BYTES = 1 << 20
MAX_POSE_SUITE_BYTES = 4 << 20
MAX_POSES = 10_000
MAX_JSON_BYTES = 64 << 20
MAX_NESTING_DEPTH = 100
MAX_YAML_NODES = 1_000_000
MAX_EPISODE_STEPS = 100_000
MAX_STATE_DIM = 64
MAX_IMAGE_SIDE_PX = 4096
MAX_HDF5_DATASET_BYTES = 4 << 30
SCALE_ENV = "ACT_FILE_LIMITS_SCALE"
_MAX_SCALE = 1000


class FileBoundError(ValueError):
    """A file that is not a regular file or exceeds a bound of this module (one line)."""


def limit(base: int, error: Type[Exception] = FileBoundError) -> int:
    """`base` times $ACT_FILE_LIMITS_SCALE (1 when unset); refuses a scale that is not an integer
    in 1..1000."""
    raw = os.environ.get(SCALE_ENV, "").strip()
    if not raw:
        return base
    if not raw.isdigit() or not 1 <= int(raw) <= _MAX_SCALE:
        raise error(f"{SCALE_ENV}={raw[:20]!r}: expected an integer from 1 to {_MAX_SCALE}")
    return base * int(raw)


def over(what: str, bound: int, unit: str = "") -> str:
    """A refusal's text: what is over which bound, where the bounds live, how to raise them."""
    return (f"{what} over the bound of {bound}{unit} (act_sim_node/core/safe_files.py; "
            f"{SCALE_ENV}=K multiplies every file bound by K)")


# ---------------------------------------------------------------------------- plain files
def regular_file_problem(path, follow_symlinks: bool = False) -> Optional[str]:
    """None if `path` is a regular file, else why not (a FIFO, a device, a folder; a symbolic
    link unless `follow_symlinks`). Only stats the path: nothing is opened."""
    try:
        mode = (os.stat if follow_symlinks else os.lstat)(path).st_mode
    except FileNotFoundError:
        return "does not exist"
    except OSError as exc:
        return f"cannot be inspected ({exc.strerror})"
    if stat.S_ISLNK(mode):
        return "is a symbolic link, not a regular file"
    if not stat.S_ISREG(mode):
        return "is not a regular file"
    return None


def read_bytes(path, max_bytes: int, error: Type[Exception] = FileBoundError,
               follow_symlinks: bool = False) -> bytes:
    """The bytes of a regular file of at most `max_bytes` (scaled, see `limit`): refused without
    being opened when it is not a regular file, and without being read when larger."""
    bound = limit(max_bytes, error)
    problem = regular_file_problem(path, follow_symlinks)
    if problem:
        raise error(f"{path}: {problem}")
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0)
    if not follow_symlinks:
        flags |= getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise error(f"{path}: cannot be opened ({exc.strerror})") from None
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):   # swapped since the stat
            raise error(f"{path}: is not a regular file")
        data = f.read(bound + 1)
    if len(data) > bound:
        raise error(f"{path}: " + over("size", bound, " bytes"))
    return data


def read_text(path, max_bytes: int, error: Type[Exception] = FileBoundError,
              follow_symlinks: bool = False) -> str:
    """`read_bytes` decoded as UTF-8 (refused, one line, when it is not)."""
    try:
        return read_bytes(path, max_bytes, error, follow_symlinks).decode("utf-8")
    except UnicodeDecodeError:
        raise error(f"{path}: not UTF-8 text") from None


# ---------------------------------------------------------------------------- JSON
_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)


def json_nesting_depth(text: str) -> int:
    """How deep JSON `text`'s arrays and objects nest (0 for a scalar), counted without
    recursion: brackets outside strings, running sum. Malformed text gives some number; the
    parser refuses it afterwards."""
    codes = np.frombuffer(_JSON_STRING.sub('""', text).encode("utf-8"), np.uint8) | 0x20
    # "[" | 0x20 is "{" and "]" | 0x20 is "}": one comparison per kind of bracket
    brackets = codes[(codes == ord("{")) | (codes == ord("}"))]
    steps = np.where(brackets == ord("{"), 1, -1).astype(np.int32)
    return int(np.cumsum(steps).max(initial=0))


def parse_json(text: str, where: str, error: Type[Exception] = FileBoundError,
               max_depth: int = MAX_NESTING_DEPTH, **loads_kwargs) -> Any:
    """json.loads(text) after the nesting bound; ValueError (JSONDecodeError) from the parser
    passes through for the caller's own message."""
    bound = limit(max_depth, error)
    depth = json_nesting_depth(text)
    if depth > bound:
        raise error(f"{where}: " + over(f"JSON nesting depth {depth}", bound))
    try:
        return json.loads(text, **loads_kwargs)
    except RecursionError:   # only reachable with a large scale
        raise error(f"{where}: JSON nested too deep for Python's parser") from None


def read_json(path, error: Type[Exception] = FileBoundError, max_bytes: int = MAX_JSON_BYTES,
              follow_symlinks: bool = True, **loads_kwargs) -> Any:
    """The JSON value of a bounded regular file; every failure is `error` naming the path."""
    text = read_text(path, max_bytes, error, follow_symlinks)
    try:
        return parse_json(text, str(path), error, **loads_kwargs)
    except json.JSONDecodeError as exc:
        raise error(f"{path}: not valid JSON ({exc})") from None
    except ValueError as exc:   # e.g. a parse_constant that refuses NaN
        if isinstance(exc, error):
            raise
        raise error(f"{path}: not valid JSON ({' '.join(str(exc).split())})") from None


# ---------------------------------------------------------------------------- YAML
class _BoundedComposer(yaml.SafeLoader):
    """PyYAML's safe loader with a nesting bound while it composes (the composer recurses)."""

    max_depth = MAX_NESTING_DEPTH
    _depth = 0

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > self.max_depth:
                raise _TooDeep()
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


class _TooDeep(Exception):
    pass


def _children(node) -> Sequence:
    if isinstance(node, yaml.SequenceNode):
        return node.value
    if isinstance(node, yaml.MappingNode):
        return [part for pair in node.value for part in pair]
    return ()


def yaml_expanded_size(root, max_nodes: int, max_depth: int) -> Optional[str]:
    """None if YAML node graph `root`, with every alias expanded, has at most `max_nodes` nodes
    nested at most `max_depth` deep, else what is over. Iterative, O(distinct nodes): each node's
    expanded size is computed once. A node that contains itself is refused."""
    size, depth = {}, {}
    on_path = set()
    stack = [(root, False)]
    while stack:
        node, finished = stack.pop()
        key = id(node)
        if finished:
            on_path.discard(key)
            kids = _children(node)
            size[key] = 1 + sum(size[id(c)] for c in kids)
            depth[key] = 1 + max((depth[id(c)] for c in kids), default=0)
            if size[key] > max_nodes:
                return over("YAML node count with aliases expanded", max_nodes)
            if depth[key] > max_depth:
                return over("YAML nesting depth with aliases expanded", max_depth)
            continue
        if key in size:
            continue
        if key in on_path:
            return "a YAML alias inside the node it names (a recursive structure)"
        on_path.add(key)
        stack.append((node, True))
        stack.extend((c, False) for c in _children(node) if id(c) not in size)
    return None


def parse_yaml(text: str, where: str, error: Type[Exception] = FileBoundError,
               max_bytes: int = MAX_CONFIG_BYTES, max_nodes: int = MAX_YAML_NODES,
               max_depth: int = MAX_NESTING_DEPTH) -> Any:
    """yaml.safe_load(text) within the length, nesting and expanded-size bounds, checked on the
    composed nodes before any Python object is built. yaml.YAMLError passes through (the caller
    words a syntax error or a tag its own way)."""
    length_bound, depth_bound = limit(max_bytes, error), limit(max_depth, error)
    node_bound = limit(max_nodes, error)
    if len(text) > length_bound:
        raise error(f"{where}: " + over("YAML text length", length_bound, " characters"))
    loader = _BoundedComposer(text)
    loader.max_depth = depth_bound
    try:
        try:
            node = loader.get_single_node()
        except _TooDeep:
            raise error(f"{where}: " + over("YAML nesting depth", depth_bound)) from None
        if node is None:
            return None
        problem = yaml_expanded_size(node, node_bound, depth_bound)
        if problem:
            raise error(f"{where}: {problem}")
        return loader.construct_document(node)
    finally:
        loader.dispose()


# ---------------------------------------------------------------------------- HDF5 and counts
def check_hdf5_dataset(dataset, where: str, error: Type[Exception] = FileBoundError,
                       ndim: Optional[int] = None, kinds: str = "fiu",
                       max_bytes: int = MAX_HDF5_DATASET_BYTES) -> tuple:
    """The shape of h5py `dataset`, checked from its metadata only (nothing is read): `ndim`
    dimensions, a numeric dtype of a kind in `kinds` ("f" float, "i"/"u" integer), at most
    MAX_EPISODE_STEPS along axis 0, at most MAX_STATE_DIM values per step of a 2-D dataset,
    image sides (axes 1, 2 of a 4-D dataset) at most MAX_IMAGE_SIDE_PX, at most `max_bytes` in
    all. Returns the shape."""
    shape, dtype = tuple(int(d) for d in dataset.shape), dataset.dtype
    if dtype.kind not in kinds or dtype.fields is not None or dtype.itemsize > 16:
        raise error(f"{where}: dtype {dtype} is not a plain {'/'.join(kinds)} number")
    if ndim is not None and len(shape) != ndim:
        raise error(f"{where}: shape {shape} has {len(shape)} dimension(s), expected {ndim}")
    steps_bound, side_bound = limit(MAX_EPISODE_STEPS, error), limit(MAX_IMAGE_SIDE_PX, error)
    if shape and shape[0] > steps_bound:
        raise error(f"{where}: " + over(f"shape {shape}: {shape[0]} steps", steps_bound))
    dim_bound = limit(MAX_STATE_DIM, error)
    if len(shape) == 2 and shape[1] > dim_bound:
        raise error(f"{where}: " + over(f"shape {shape}: {shape[1]} values per step", dim_bound))
    if len(shape) == 4 and max(shape[1:3]) > side_bound:
        raise error(f"{where}: " + over(f"shape {shape}: image side {max(shape[1:3])}", side_bound, " px"))
    size = int(np.prod(shape, dtype=object)) * dtype.itemsize
    bytes_bound = limit(max_bytes, error)
    if size > bytes_bound:
        raise error(f"{where}: " + over(f"shape {shape} {dtype}: {size} bytes", bytes_bound, " bytes"))
    return shape


def check_count(count: int, base_bound: int, what: str, error: Type[Exception] = FileBoundError) -> int:
    """`count` if it is at most `base_bound` (scaled), else `error` naming `what` and the bound."""
    bound = limit(base_bound, error)
    if count > bound:
        raise error(over(f"{what} {count}", bound))
    return count
