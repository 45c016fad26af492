"""RayConfig: the settings of `act-eval run --ray` (config/ray.yaml, overridable on the CLI).

No Ray import here: the config is read and checked before anything connects.
"""
from __future__ import annotations

import dataclasses
import ipaddress
from typing import Iterable, Optional

from act_sim_node.core.typed_config import (ConfigError, build_config, load_yaml_mapping, merge_overrides,
                                           parse_overrides)

from .core.experiment import resolve_path

COMMIT_MODES = ("auto", "driver", "actors")
#: (key, value) of the Ray node label that marks a cluster started for this project: its head
#: is started with `ray start --head --labels act-harness=1` (docs/scaling.md), the test and
#: benchmark clusters with the same label. `--ray auto` uses only a cluster whose head has it.
PROJECT_LABEL = ("act-harness", "1")


def is_loopback(host: str) -> bool:
    """127.0.0.0/8, ::1, an IPv4-mapped loopback address (::ffff:127.0.0.1) or "localhost"."""
    try:
        address = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        return host == "localhost"
    mapped = getattr(address, "ipv4_mapped", None)
    return (mapped or address).is_loopback


@dataclasses.dataclass
class RayConfig:
    """How a run uses a Ray cluster.

    Fields:
        address: "auto" (the cluster this host joined with `ray start`, if its head has
            PROJECT_LABEL), "local" (a private one-machine instance for this run, on
            127.0.0.1) or HOST:PORT of the head's GCS, any cluster (`ray://HOST:PORT` for Ray
            Client).
        actors: number of Ray actors; each starts its own sim + policy node pair.
        num_cpus: CPUs Ray reserves per actor (> 0; its two node processes run on them).
        num_gpus: GPUs per actor (>= 0); the policy node inherits the actor's CUDA_VISIBLE_DEVICES.
        commit: "driver" (the actor returns the episode's messages + record through the object
            store and the driver writes the bag), "actors" (each actor writes into the bags
            folder, which every host must see at the same path) or "auto" (actors when they see
            the driver's bags folder, else the driver).
        max_restarts: how often Ray restarts one actor that died (kill -9, its node removed,
            killed as hung); Ray places the new process on any node with the resources.
        local_object_store_mb: object store size of an `address: local` instance, MiB.
    """

    address: str = "auto"
    actors: int = 2
    num_cpus: float = 1.0
    num_gpus: float = 0.0
    commit: str = "auto"
    max_restarts: int = 3
    local_object_store_mb: int = 200

    def __post_init__(self):
        if not isinstance(self.address, str) or not self.address.strip():
            raise ConfigError("address must be auto, local or HOST:PORT")
        self.address = self.address.strip()
        if not _is_int(self.actors) or self.actors < 1:
            raise ConfigError(f"actors={self.actors!r}: expected a positive integer")
        for name, low in (("num_cpus", 0.0), ("num_gpus", 0.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value < low \
                    or (name == "num_cpus" and value == 0):
                raise ConfigError(f"{name}={value!r}: expected a number "
                                  f"{'> 0' if name == 'num_cpus' else '>= 0'}")
            setattr(self, name, float(value))
        if self.commit not in COMMIT_MODES:
            raise ConfigError(f"commit={self.commit!r}: expected one of {', '.join(COMMIT_MODES)}")
        if not _is_int(self.max_restarts) or self.max_restarts < 0:
            raise ConfigError(f"max_restarts={self.max_restarts!r}: expected an integer >= 0")
        if not _is_int(self.local_object_store_mb) or self.local_object_store_mb < 80:
            raise ConfigError(f"local_object_store_mb={self.local_object_store_mb!r}: expected an "
                              f"integer >= 80 (Ray's minimum is 75 MiB)")


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def load_ray_config(path=None, overrides: Optional[Iterable[str]] = None, address: Optional[str] = None,
                    actors: Optional[int] = None) -> RayConfig:
    """RayConfig from `path` (default config/ray.yaml), then "key=value" `overrides`
    (--ray-set), then --ray ADDRESS and --actors N. ConfigError (one line) on bad input."""
    path = resolve_path(path or "config/ray.yaml")
    values = load_yaml_mapping(path) if path.is_file() or path != resolve_path("config/ray.yaml") else {}
    values = merge_overrides(values, parse_overrides(overrides or ()))
    if address is not None:
        values["address"] = address
    if actors is not None:
        values["actors"] = actors
    return build_config(RayConfig, values, str(path))
