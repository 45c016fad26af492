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
