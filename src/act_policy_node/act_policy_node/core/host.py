"""The CPU a policy runs (or trains) on, as provenance.

Float32 results of the same model on the same input differ in the last bits between
instruction sets: torch's CPU kernels dispatch on the CPU (AVX512 on the AMX Xeon that trained
the zoo, AVX2 on an AMD EPYC), and so do oneDNN's and MKL's. Measured on one AMD EPYC with
`ATEN_CPU_CAPABILITY=default` against its own AVX2: the actions of
zoo/cpu_insertion_encoder_s0/final differ by up to 1.7e-7 (scripts/bench_isa_rounding.py). A
rollout is bit-for-bit repeatable on one kind of CPU, so training records this (trainer.py)
and so does every recorded episode (the orchestrator's episode record, key `host`); the audit
names both machines when a re-run differs from a bag recorded on another kind.
"""
from __future__ import annotations

from functools import lru_cache
from typing import Optional

from act_sim_node.core.provenance import cpu_identity


def host_cpu(cpuinfo: Optional[str] = None) -> dict:
    """{"model": /proc/cpuinfo's first model name (None if unreadable), "native_bf16": AMX or
    AVX512-BF16 among its flags (None if unreadable), "torch_cpu_capability": the instruction
    set torch's CPU kernels use here (torch.backends.cpu.get_cpu_capability(), which honours
    ATEN_CPU_CAPABILITY)}. Imports torch."""
    import torch

    cpu = cpu_identity(cpuinfo)
    return {"model": cpu["model"], "native_bf16": cpu["native_bf16"],
            "torch_cpu_capability": torch.backends.cpu.get_cpu_capability()}


@lru_cache(maxsize=1)
def _this_host_once() -> dict:
    return host_cpu()


def this_host() -> dict:
    """host_cpu() of this process, computed once (a copy is returned each time)."""
    return dict(_this_host_once())


def same_kind(a: Optional[dict], b: Optional[dict]) -> bool:
    """Whether two host_cpu() records describe the same kind of CPU for float32 results: same
    model name and same torch CPU capability (native_bf16 follows from the model)."""
    return bool(a) and bool(b) and a.get("model") == b.get("model") \
        and a.get("torch_cpu_capability") == b.get("torch_cpu_capability")


def describe(host: Optional[dict]) -> str:
    """'<model> (<capability>)', or 'an unrecorded CPU'."""
    if not host:
        return "an unrecorded CPU"
    return f"{host.get('model') or 'an unnamed CPU'} ({host.get('torch_cpu_capability') or '?'})"
