"""Provenance helpers shared by every artefact writer (imports nothing heavy)."""
from __future__ import annotations

import os
import pathlib
import subprocess


def code_revision(mark_dirty: bool = True) -> str:
    """`git rev-parse HEAD` of the harness checkout (+ "-dirty" if `mark_dirty` and tracked
    files are modified), or "unknown"."""
    here = os.environ.get("ACT_HARNESS_ROOT") or pathlib.Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                             text=True, timeout=5).stdout.strip()
        dirty = mark_dirty and subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
            capture_output=True, text=True, timeout=5).stdout.strip()
        return (rev + ("-dirty" if dirty else "")) if rev else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


#: /proc/cpuinfo flags that decide which code paths a float computation takes here (SIMD width,
#: fused multiply-add, native bf16): what tells two kinds of x86 CPU apart for bit-exactness.
VECTOR_FLAGS = ("sse4_2", "avx", "fma", "avx2", "avx512f", "avx512_bf16", "amx_bf16")


def read_cpuinfo(cpuinfo: str | None = None) -> tuple:
    """(/proc/cpuinfo's first model name, the set of its first `flags` line), each None when
    absent or unreadable (a non-x86 CPU has no `flags` line). `cpuinfo`: its text, for tests."""
    if cpuinfo is None:
        try:
            cpuinfo = pathlib.Path("/proc/cpuinfo").read_text()
        except OSError:
            cpuinfo = ""
    model, flags = None, None
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "model name" and model is None:
            model = value.strip()
        elif key.strip() == "flags" and flags is None:
            flags = set(value.split())
    return model, flags


def cpu_identity(cpuinfo: str | None = None) -> dict:
    """{"model": /proc/cpuinfo's first model name, "native_bf16": AMX or AVX512-BF16 among its
    flags, "vector_flags": which of VECTOR_FLAGS it has (in that order)}; model and native_bf16
    are None, vector_flags [] when /proc/cpuinfo is unreadable. `cpuinfo`: its text, for tests.

    The same command gives different scripted demonstrations on an AVX-512 Xeon and an AVX2-only
    AMD EPYC (content hashes in docs/evaluation.md, Determinism), so demos record this."""
    model, flags = read_cpuinfo(cpuinfo)
    return {"model": model,
            "native_bf16": None if flags is None else bool(flags & {"amx_bf16", "avx512_bf16"}),
            "vector_flags": [f for f in VECTOR_FLAGS if flags and f in flags]}
