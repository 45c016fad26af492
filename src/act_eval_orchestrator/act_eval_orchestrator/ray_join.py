"""Joining a Ray cluster for `act-eval run --ray`: which cluster (`auto` only if its head has
the project's label, ray_config.PROJECT_LABEL), reaching a head on loopback, which nodes can
run an actor (`check_node` on each), and noticing that the head is gone (`HeadWatch`).
"""
from __future__ import annotations

import logging
import os
import pathlib
import re
import socket
import time
from typing import List, Optional, Tuple

import ray
from ray.exceptions import RayTaskError

from .ray_config import PROJECT_LABEL, RayConfig, is_loopback

#: Seconds to wait for a TCP connection to the head before calling it unreachable.
CONNECT_TIMEOUT_S = 5.0
#: The head's GCS port refusing or not answering connections this long (seconds) during a run:
#: the head is lost and the run stops. Ray's own limit is 60 s (gcs_rpc_server_reconnect_timeout_s),
#: after which it ends the driver process at once, without any clean-up of ours.
HEAD_LOSS_S = 20.0
#: How long each node gets to answer the driver's check of the project (seconds).
NODE_CHECK_TIMEOUT_S = 60.0


def _one_line(text) -> str:
    return " ".join(str(text).split())


def parse_address(address: str) -> Tuple[str, int]:
    """(host, port) of "HOST:PORT" or "ray://HOST:PORT"; ValueError (one line) otherwise."""
    match = re.fullmatch(r"(?:ray://)?(\[[^\]]+\]|[^:/\s]+):(\d{1,5})", address)
    if not match or not 0 < int(match.group(2)) < 65536:
        raise ValueError(f"--ray {address!r}: expected auto, local or HOST:PORT (the head's GCS port, "
                         f"6379 by default)")
    return match.group(1).strip("[]"), int(match.group(2))


def check_reachable(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """RuntimeError naming the host and cause when nothing listens at HOST:PORT (Ray itself
    would retry for a minute or more before giving up)."""
    host, port = parse_address(address)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except socket.timeout:
        raise RuntimeError(f"--ray {address}: Ray head {host} unreachable: no answer on port {port} "
                           f"within {timeout_s:g} s") from None
    except OSError as exc:
        raise RuntimeError(f"--ray {address}: Ray head {host} unreachable: "
                           f"{exc.strerror or _one_line(exc)} (port {port})") from None


def auto_address() -> str:
    """The HOST:PORT that `--ray auto` means: $RAY_ADDRESS when it names one, else the address
    the last `ray start` on this host recorded (<RAY_TMPDIR, TMPDIR or /tmp>/ray/
    ray_current_cluster). Unlike ray.init(address="auto"), a Ray instance found only by its
    process name (anyone's, on this host) is never used. RuntimeError (one line) if none."""
    from ray._common.utils import get_ray_address_file

    named = os.environ.get("RAY_ADDRESS", "").strip()
    if named and named not in ("auto", "local"):
        return named
    try:
        recorded = pathlib.Path(get_ray_address_file(None)).read_text().strip()
    except OSError:
        recorded = ""
    if not recorded:
        raise RuntimeError(f"--ray auto: no running Ray cluster found on {socket.gethostname()} "
                           f"(start one with `ray start --head --labels {'='.join(PROJECT_LABEL)}`, "
                           f"or give --ray HOST:PORT or --ray local; docs/scaling.md)")
    return recorded


def _keep_on_loopback() -> None:
    """Let this process reach a head on loopback and register itself as 127.0.0.1. Ray
    replaces a loopback address given to ray.init (the head's and the driver's own) by this
    host's external one (services.resolve_ip_for_localhost) unless its cluster mode is off,
    which RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 decides when Ray is imported. Ray is imported
    here already, so the same switch is turned off in the loaded module."""
    import ray._private.ray_constants as ray_constants

    ray_constants.ENABLE_RAY_CLUSTER = False


def connect(rc: RayConfig) -> Tuple[str, str]:
    """ray.init for `rc.address`; returns (the GCS address to watch for head loss, a line
    saying which cluster this is). RuntimeError (one line naming the host) if joining fails,
    or if `auto` finds a cluster whose head lacks the project's label (PROJECT_LABEL): such a
    cluster is used only when named with --ray HOST:PORT."""
    quiet = {"logging_level": logging.ERROR, "log_to_driver": False}
    label = "=".join(PROJECT_LABEL)
    if rc.address == "local":
        # A busy machine can take longer than Ray's 30 s to start a raylet; no usage reports.
        os.environ.setdefault("RAY_raylet_start_wait_time_s", "120")
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        _keep_on_loopback()
        ray.init(address="local", num_cpus=max(1, int(round(rc.actors * rc.num_cpus + 0.499))),
                 num_gpus=int(round(rc.actors * rc.num_gpus + 0.499)), include_dashboard=False,
                 object_store_memory=rc.local_object_store_mb * 2 ** 20, _node_ip_address="127.0.0.1",
                 labels=dict([PROJECT_LABEL]), **quiet)
        gcs = ray.get_runtime_context().gcs_address
        return gcs, f"Ray: a private instance of this run at {gcs}"
    address = auto_address() if rc.address == "auto" else rc.address
    flag = f"--ray auto ({address})" if rc.address == "auto" else f"--ray {address}"
    try:
        check_reachable(address)
    except RuntimeError as exc:
        raise RuntimeError(str(exc).replace(f"--ray {address}", flag, 1)) from None
    host, _ = parse_address(address)
    extra = {}
    if not address.startswith("ray://") and is_loopback(host):
        _keep_on_loopback()
        extra["_node_ip_address"] = "127.0.0.1"
    try:
        ray.init(address=address, **quiet, **extra)
    except ConnectionError as exc:
        raise RuntimeError(f"{flag}: cannot join the Ray cluster: {_one_line(exc)[:300]}") from None
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    head = next((n for n in nodes if "node:__internal_head__" in n.get("Resources", {})), None)
    ours = head is not None and (head.get("Labels") or {}).get(PROJECT_LABEL[0]) == PROJECT_LABEL[1]
    if rc.address == "auto" and not ours:
        ray.shutdown()
        raise RuntimeError(f"--ray auto found the Ray cluster at {address}, which was not started for "
                           f"this project (its head has no label {label}); to run on it anyway, name it: "
                           f"--ray {address} (docs/scaling.md)")
    total = ray.cluster_resources()
    text = (f"Ray cluster {address}: {len(nodes)} node(s), {float(total.get('CPU', 0)):g} CPU(s), "
            f"{float(total.get('GPU', 0)):g} GPU(s); "
            + ("this project's (head label " + label + ")" if ours else "named on the command line"))
    gcs = address if address.startswith("ray://") else ray.get_runtime_context().gcs_address
    return gcs, text


@ray.remote(num_cpus=0, max_retries=0)
def check_node() -> dict:
    """On one node: the project imports here (this function is found by its module name), the
    ament index has its nodes, and which code revision this host runs."""
    from act_sim_node.core.provenance import code_revision

    from .launch import executable_path

    executable_path("act_sim_node", "sim")
    return {"node_id": ray.get_runtime_context().get_node_id(), "host": socket.gethostname(),
            "revision": code_revision(mark_dirty=True)}


def usable_nodes(rc: RayConfig, revision: str, warn) -> Tuple[List[str], bool]:
    """(node ids, whether any was left out): the alive nodes that can hold an actor
    (`num_cpus`/`num_gpus` of their own) and pass `check_node` with the driver's code
    revision. Each other node with room is left out with one `warn` line saying why.
    RuntimeError (one line) when no node is usable."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    nodes = [n for n in ray.nodes() if n.get("Alive")
             and float(n["Resources"].get("CPU", 0)) >= rc.num_cpus
             and float(n["Resources"].get("GPU", 0)) >= rc.num_gpus]
    refs = {check_node.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False))
            .remote(): n for n in nodes}
    done, _ = ray.wait(list(refs), num_returns=len(refs), timeout=NODE_CHECK_TIMEOUT_S)
    good, reasons = [], []
    for ref, node in refs.items():
        where = f"node {node['NodeManagerAddress']} ({node['NodeID'][:8]})"
        if ref not in done:
            why = f"did not answer within {NODE_CHECK_TIMEOUT_S:g} s"
        else:
            try:
                info = ray.get(ref)
            except Exception as exc:   # noqa: BLE001 - whatever the node raised, it is left out
                why = error_cause(exc)
            else:
                if info["revision"] == revision:
                    good.append(node["NodeID"])
                    continue
                why = f"runs code revision {info['revision']}, the driver {revision}"
        reasons.append(f"{where}: {why}")
        warn(f"{where} left out: {why} (is the project installed there, at the driver's commit, and "
             f"env.sh sourced before `ray start`? docs/scaling.md)")
    if not good:
        raise RuntimeError("no node of the Ray cluster can run an actor: "
                           + ("; ".join(reasons) if reasons else
                              f"none has {rc.num_cpus:g} CPU(s) and {rc.num_gpus:g} GPU(s) free for one"))
    return good, bool(reasons)


def check_resources(rc: RayConfig, node_ids: Optional[List[str]] = None) -> int:
    """How many actors the cluster (its nodes `node_ids`, default all) can hold at once (at
    least 1, else RuntimeError naming what is missing)."""
    cpus = gpus = 0.0
    fit = 0
    for node in ray.nodes():
        if node.get("Alive") and (node_ids is None or node["NodeID"] in node_ids):
            c, g = float(node["Resources"].get("CPU", 0.0)), float(node["Resources"].get("GPU", 0.0))
            cpus, gpus = cpus + c, gpus + g
            here = int(c // rc.num_cpus)
            if rc.num_gpus > 0:
                here = min(here, int(g // rc.num_gpus))
            fit += here
    if fit < 1:
        raise RuntimeError(f"the Ray cluster has {cpus:g} CPU(s) and {gpus:g} GPU(s) in all; one actor "
                           f"asks for {rc.num_cpus:g} CPU(s) and {rc.num_gpus:g} GPU(s) (--ray-set "
                           f"num_cpus=... / num_gpus=...)")
    return fit


class HeadLost(RuntimeError):
    """The head's GCS stopped answering for HEAD_LOSS_S during a run."""


class HeadWatch:
    """TCP connections to the head's GCS port, at most one a second: `check` raises HeadLost
    once none has succeeded for HEAD_LOSS_S."""

    def __init__(self, gcs_address: str):
        self.address = gcs_address
        self.host, self.port = parse_address(gcs_address)
        self.last_ok = self.next_try = time.monotonic()
        self.lost = False

    def answering(self) -> bool:
        """Whether the last connection, at most about a second ago, succeeded."""
        return time.monotonic() - self.last_ok < 2.5

    def check(self) -> None:
        now = time.monotonic()
        if now < self.next_try:
            return
        self.next_try = now + 1.0
        try:
            with socket.create_connection((self.host, self.port), timeout=1.0):
                self.last_ok = time.monotonic()
        except OSError:
            if time.monotonic() - self.last_ok > HEAD_LOSS_S:
                self.lost = True
                raise HeadLost(f"lost the Ray cluster's head {self.address}: no answer on its port for "
                               f"{HEAD_LOSS_S:g} s") from None


def error_cause(exc) -> str:
    """The first line that says why, from a Ray error (its wrapped exception when there is one)."""
    inner = getattr(exc, "cause", None)
    if isinstance(exc, RayTaskError) and isinstance(inner, BaseException):
        return f"{type(inner).__name__}: {_one_line(inner)}"[:400]
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    for ln in reversed(lines):   # a Python traceback inside: its last line is the exception
        if re.match(r"^[A-Za-z_][\w.]*(Error|Exception)\b", ln):
            return ln[:400]
    return _one_line(exc)[:400]
