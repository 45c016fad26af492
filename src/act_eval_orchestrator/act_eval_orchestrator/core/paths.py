"""Where config paths point: the repository root and paths made absolute against it (a module
of its own, which the experiment config, the policy kinds and the report share)."""
from __future__ import annotations

import os
import pathlib


def repo_root(root=None) -> pathlib.Path:
    """`root` if given, else $ACT_HARNESS_ROOT, else the working directory."""
    return pathlib.Path(root if root is not None else os.environ.get("ACT_HARNESS_ROOT", "."))


def resolve_path(path: str, root=None) -> pathlib.Path:
    """A config path made absolute against the repository root (absolute paths unchanged)."""
    p = pathlib.Path(path)
    return p if p.is_absolute() else repo_root(root) / p
