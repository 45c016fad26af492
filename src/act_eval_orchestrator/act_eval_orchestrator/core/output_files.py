"""Files the orchestrator writes into a bags or report folder: never through a symlink, never half-written.

`write_file(path, write)` hands `write` a new temporary file in the target's folder (created
with O_CREAT | O_EXCL | O_NOFOLLOW, mode 0o666 less the umask, as `Path.write_text` does),
flushes and fsyncs it, then `os.replace`s it onto the target: a reader sees the old file or the
new one, never a mix, and an error leaves no temporary file behind. A target that is a
symbolic link, or exists as anything but a regular file, is refused (`OutputError`, one line)
before anything is written; `os.replace` replaces a link that appears in between instead of
following it. `refuse_links` checks several targets first, so that a refusal changes none of
them. `refuse_foreign_output` is the guard of a folder holding another run's outputs (results
of another experiment, a conditions table of other folders).
"""
from __future__ import annotations

import contextlib
import json
import os
import pathlib
import secrets
import stat
from typing import Any, BinaryIO, Callable, Optional, Sequence

from act_sim_node.core import safe_files


class OutputError(ValueError):
    """An output the orchestrator may not write; the message is one line naming the path."""


def refuse_links(paths: Sequence) -> None:
    """Raise OutputError if any of `paths` is a symbolic link or exists as a non-regular file."""
    for path in map(pathlib.Path, paths):
        try:
            mode = os.lstat(path).st_mode
        except FileNotFoundError:
            continue
        if stat.S_ISLNK(mode):
            raise OutputError(f"{path} is a symbolic link; refusing to write through it (remove the "
                              f"link or choose another folder)")
        if not stat.S_ISREG(mode):
            raise OutputError(f"{path} exists and is not a regular file; refusing to replace it")


def write_file(path, write: Callable[[BinaryIO], None]) -> pathlib.Path:
    """Write `path` atomically: `write(f)` fills a temporary file beside it (binary), which
    then replaces `path`. Raises OutputError for a symlinked or non-regular target; any
    error of `write` propagates with the temporary file removed. Returns `path`."""
    path = pathlib.Path(path)
    refuse_links([path])
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def write_text(path, text: str) -> pathlib.Path:
    """`write_file` of `text` as UTF-8."""
    data = text.encode("utf-8")
    return write_file(path, lambda handle: handle.write(data))


def write_json(path, value: Any, **dumps_options) -> pathlib.Path:
    """`write_text` of `json.dumps(value, **dumps_options)` plus one trailing newline."""
    return write_text(path, json.dumps(value, **dumps_options) + "\n")


def write_figure(fig, path, dpi: int = 110) -> pathlib.Path:
    """`write_file` of a matplotlib figure as PNG at `dpi`."""
    import io

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    return write_file(path, lambda handle: handle.write(buffer.getvalue()))


def read_json_file(path) -> Optional[Any]:
    """The JSON in a regular file `path` (never through a link); None if unreadable."""
    try:
        path = pathlib.Path(path)
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return None
        return safe_files.read_json(path, ValueError, follow_symlinks=False)
    except (OSError, ValueError):
        return None


def refuse_foreign_output(out_dir, files: Sequence[str], identity: Callable[[dict], Any], expected,
                          what: str, show: Callable[[Any], str] = str) -> None:
    """Raise OutputError unless `out_dir` may take these outputs: `files[0]` (a JSON file)
    absent with none of the other `files` present, or holding a mapping whose
    `identity(mapping)` equals `expected`. `what` names the outputs in the message ("results",
    "a conditions table"); `show(identity)` writes one identity for it."""
    out = pathlib.Path(out_dir)
    json_path = out / files[0]
    if os.path.lexists(json_path):
        old = read_json_file(json_path)
        try:
            old_value = identity(old) if isinstance(old, dict) else None
        except (KeyError, TypeError, AttributeError):
            old_value = None
        if old_value is not None and old_value == expected:
            return
        held = (f"{what} of {show(old_value)}" if old_value is not None
                else f"a {files[0]} that is not readable as {what}")
    elif any(os.path.lexists(out / name) for name in files[1:]):
        held = f"{' / '.join(files[1:])} without a {files[0]}"
    else:
        return
    raise OutputError(f"{out} holds {held}, not of {show(expected)}; choose another --out, or pass "
                      f"--force to overwrite them")
