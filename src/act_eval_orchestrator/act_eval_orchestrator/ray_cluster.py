"""A multi-node Ray cluster on one machine (ray.cluster_utils.Cluster), for tests/test_ray.py
and scripts/bench_ray.py: a head with 0 CPUs (the driver's node) and worker nodes of 1 CPU,
each with its own raylet and object store, as separate hosts would have.

Every process of it listens on 127.0.0.1 only (`LOOPBACK`), and it keeps its session files
and its address in a Ray temp folder of its own (RAY_TMPDIR while a node starts or stops;
removed at shutdown): `--ray auto` of another run on this host never finds it (nor is the
host's own address file /tmp/ray/ray_current_cluster written or deleted), and a driver given
`LoopbackCluster.env()` finds only it. Its head carries the project's label
(ray_config.PROJECT_LABEL) unless started as someone else's.
"""
from __future__ import annotations

import contextlib
import ipaddress
import os
import pathlib
import shutil
import signal
import tempfile
from typing import Dict, List, Tuple

from ray.cluster_utils import Cluster

from .ray_config import PROJECT_LABEL

#: Each node's object store, MiB (an episode of 400 steps with every 20th image is ~1 MiB).
OBJECT_STORE_MB = 80
#: The only address the cluster's processes bind to.
LOOPBACK = "127.0.0.1"


def descendants(pid: int) -> list:
    """Pids of the processes below `pid` (from /proc), children first."""
    children = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                ppid = int(pathlib.Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry))
    out, todo = [], list(children.get(pid, []))
    while todo:
        child = todo.pop()
        out.append(child)
        todo += children.get(child, [])
    return out


def cpu_seconds(pids) -> float:
    """utime + stime of the live processes `pids`, seconds (from /proc/<pid>/stat; a process
    gone meanwhile counts 0)."""
    total, tick = 0, os.sysconf("SC_CLK_TCK")
    for pid in pids:
        try:
            fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12])
    return total / tick


def _proc_net_address(hex_address: str) -> str:
    """"0100007F:1F90" (/proc/net/tcp) or its 32-digit IPv6 form -> the IP as text."""
    raw = bytes.fromhex(hex_address.split(":")[0])
    # the kernel prints each 32-bit word in host (little-endian) order
    raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
    return str(ipaddress.ip_address(raw))


def listening_sockets(pids) -> List[Tuple[int, str, str, int]]:
    """(pid, protocol, local IP, port) of every listening TCP socket and bound UDP socket that
    the processes `pids` hold (from /proc/<pid>/fd and /proc/<pid>/net/*; a process gone
    meanwhile has none)."""
    out = []
    for pid in pids:
        try:
            inodes = {os.readlink(f"/proc/{pid}/fd/{fd}")[8:-1] for fd in os.listdir(f"/proc/{pid}/fd")
                      if os.readlink(f"/proc/{pid}/fd/{fd}").startswith("socket:[")}
        except OSError:
            continue
        for proto in ("tcp", "tcp6", "udp", "udp6"):
            try:
                lines = pathlib.Path(f"/proc/{pid}/net/{proto}").read_text().splitlines()[1:]
            except OSError:
                continue
            for line in lines:
                fields = line.split()
                listening = fields[3] == "0A" if proto.startswith("tcp") else fields[3] == "07"
                if listening and fields[9] in inodes:
                    out.append((pid, proto, _proc_net_address(fields[1]), int(fields[1].split(":")[1], 16)))
    return out


@contextlib.contextmanager
def _ray_temp_dir(path: str):
    """RAY_TMPDIR=`path` in this process for the duration (Ray reads it when a node starts,
    and ray.cluster_utils writes and deletes the `--ray auto` address file below it)."""
    before = os.environ.get("RAY_TMPDIR")
    os.environ["RAY_TMPDIR"] = path
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("RAY_TMPDIR", None)
        else:
            os.environ["RAY_TMPDIR"] = before


class LoopbackCluster(Cluster):
    """ray.cluster_utils.Cluster whose nodes bind to LOOPBACK, with a Ray temp folder of its
    own (`temp_dir`, removed by `shutdown`). Every process it starts (daemons, workers, and
    drivers given `env()`) carries RAY_TMPDIR=`temp_dir` in its environment, which is how
    `processes` finds them, also those that outlived their node (a raylet that lost its head
    leaves its agents running); `shutdown` ends them."""

    def __init__(self, temp_dir: str, head_node_args: dict):
        self.temp_dir = temp_dir
        with _ray_temp_dir(temp_dir):
            super().__init__(initialize_head=True, head_node_args=head_node_args)

    def env(self) -> Dict[str, str]:
        """The environment for a driver process: `--ray auto` there finds this cluster."""
        return {**os.environ, "RAY_TMPDIR": self.temp_dir}

    def add_node(self, wait: bool = True, **node_args):
        node_args.setdefault("node_ip_address", LOOPBACK)
        with _ray_temp_dir(self.temp_dir):
            return super().add_node(wait=wait, **node_args)

    def processes(self) -> List[int]:
        """Pids of the live processes (other than this one) whose environment has this
        cluster's RAY_TMPDIR."""
        mark = f"RAY_TMPDIR={self.temp_dir}".encode()
        found = []
        for entry in os.listdir("/proc"):
            if entry.isdigit() and int(entry) != os.getpid():
                try:
                    if mark in pathlib.Path(f"/proc/{entry}/environ").read_bytes().split(b"\0"):
                        found.append(int(entry))
                except OSError:
                    continue
        return found

    def shutdown(self):
        try:
            with _ray_temp_dir(self.temp_dir):
                super().shutdown()
        finally:
            for pid in self.processes():
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            shutil.rmtree(self.temp_dir, ignore_errors=True)


def start_cluster(worker_nodes: int = 2, attempts: int = 3, object_store_mb: int = OBJECT_STORE_MB,
                  head_cpus: int = 0, project: bool = True) -> LoopbackCluster:
    """Head with `head_cpus` CPUs (0: only the driver's node) + `worker_nodes` nodes of 1 CPU
    (worker_nodes=0, head_cpus=N: one host's single-node Ray), all on LOOPBACK; the head has
    the project's label unless `project` is False (a cluster of someone else). Ray gives a new
    node a fixed 30 s to register, which a heavily loaded 2-core machine can miss: then the Ray
    processes this attempt started are killed (by pid) and it is tried again."""
    os.environ.setdefault("RAY_raylet_start_wait_time_s", "120")   # the raylet's own wait
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    store = object_store_mb * 2 ** 20
    head = {"num_cpus": head_cpus, "object_store_memory": store, "include_dashboard": False,
            "node_ip_address": LOOPBACK}
    if project:
        head["labels"] = dict([PROJECT_LABEL])
    for attempt in range(1, attempts + 1):
        before = set(descendants(os.getpid()))
        # short: Ray's Unix socket paths live below it (at most 107 bytes)
        temp_dir = tempfile.mkdtemp(prefix="act-ray-", dir="/tmp")
        c = None
        try:
            c = LoopbackCluster(temp_dir, head)
            for _ in range(worker_nodes):
                c.add_node(num_cpus=1, object_store_memory=store)
            return c
        except Exception:   # noqa: BLE001 - Ray raises a bare Exception on a start-up timeout
            if c is not None:
                c.shutdown()
            for pid in set(descendants(os.getpid())) - before:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            shutil.rmtree(temp_dir, ignore_errors=True)
            if attempt == attempts:
                raise
