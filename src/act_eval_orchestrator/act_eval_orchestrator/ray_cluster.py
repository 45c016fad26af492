"""A multi-node Ray cluster on one machine (ray.cluster_utils.Cluster), for tests/test_ray.py
and scripts/bench_ray.py: a head with 0 CPUs (the driver's node) and worker nodes of 1 CPU,
each with its own raylet and object store, as separate hosts would have.
"""
from __future__ import annotations

import os
import pathlib
import signal

from ray.cluster_utils import Cluster

#: Each node's object store, MiB (an episode of 400 steps with every 20th image is ~1 MiB).
OBJECT_STORE_MB = 80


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


def start_cluster(worker_nodes: int = 2, attempts: int = 3, object_store_mb: int = OBJECT_STORE_MB,
                  head_cpus: int = 0) -> Cluster:
    """Head with `head_cpus` CPUs (0: only the driver's node) + `worker_nodes` nodes of 1 CPU
    (worker_nodes=0, head_cpus=N: one host's single-node Ray). Ray gives a new node a fixed
    30 s to register, which a heavily loaded 2-core machine can miss: then the Ray processes
    this attempt started are killed (by pid) and it is tried again."""
    os.environ.setdefault("RAY_raylet_start_wait_time_s", "120")   # the raylet's own wait
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    store = object_store_mb * 2 ** 20
    for attempt in range(1, attempts + 1):
        before = set(descendants(os.getpid()))
        c = None
        try:
            c = Cluster(initialize_head=True, head_node_args={"num_cpus": head_cpus, "object_store_memory": store,
                                                              "include_dashboard": False})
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
            if attempt == attempts:
                raise
