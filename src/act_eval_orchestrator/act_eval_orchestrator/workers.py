"""`act-eval run --workers N`: N local worker processes over disjoint blocks of one grid.

Each worker is a fresh Python process (multiprocessing, spawn: no forked rclpy or DDS state)
that gets the loaded experiment, its pose suite and its `Selection` (limited to its block of
cells) as objects, claims a ROS domain of its own and starts its own sim and policy nodes
(grid.run_experiment). The blocks are contiguous runs of the unfinished cells in grid order
(seed, arm, pose), as equal in size as they can be: a worker then serves few (arm, seed)
checkpoints one after the other, and each change of checkpoint starts a policy node (10-15 s
here), which a round-robin split of the cells made every worker pay for every checkpoint.
Episodes are deterministic and the cells disjoint, so the bags equal those of one worker. A
worker gets SIGTERM when the parent dies (then stops its nodes like on Ctrl-C); its output goes
to bags/<experiment>/logs/worker<i>.log.
"""
from __future__ import annotations

import dataclasses
import multiprocessing
import os
import pathlib
import signal
import sys
import time

from .core.experiment_record import write_experiment_record
from .episode import EpisodeFailed
from .grid import Selection, remove_stale_staging, run_experiment, unfinished
from .launch import die_with_parent


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def contiguous_blocks(cells: list, count: int) -> list:
    """`cells` cut into `count` contiguous blocks, in order, whose sizes differ by at most one
    (the first ones are the larger; a block is empty when there are fewer cells than blocks)."""
    size, extra = divmod(len(cells), count)
    blocks, start = [], 0
    for i in range(count):
        end = start + size + (1 if i < extra else 0)
        blocks.append(cells[start:end])
        start = end
    return blocks


def _worker_main(cfg, suite, bags_root: str, selection: Selection, log_path: str, parent_pid: int,
                 label: str = "") -> None:
    """Body of one worker process: run its shard, exit 0 (done), 2 (error, one line in the
    log) or 130 (interrupted)."""
    die_with_parent(parent_pid)
    signal.signal(signal.SIGTERM, _interrupt)
    try:   # never through a symlink planted at the log's path
        log = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC | os.O_NOFOLLOW, 0o644)
    except OSError as exc:
        print(f"error: {log_path}: cannot open the worker log ({exc.strerror}; a symlink there is refused)",
              file=sys.stderr, flush=True)
        sys.exit(2)
    for fd in (1, 2):
        os.dup2(log, fd)   # also what native code (rclpy, DDS) prints
    try:
        summary = run_experiment(cfg, suite, bags_root, selection, progress=False, clean_staging=False)
        print(f"{cfg.name} {label}: recorded "
              f"{summary['recorded']}, skipped {summary['skipped']} of {summary['grid']}", flush=True)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr, flush=True)
        sys.exit(130)
    except (ValueError, OSError, RuntimeError) as exc:
        print(f"error: {' '.join(str(exc).split()) or type(exc).__name__}", file=sys.stderr, flush=True)
        sys.exit(2)


def run_workers(cfg, suite, bags_root, selection: Selection, workers: int, progress: bool = True) -> dict:
    """Run the selected cells in `workers` processes (worker i takes block i of the unfinished
    cells: `contiguous_blocks`); returns
    {"grid", "skipped", "recorded", "bags"}. Raises EpisodeFailed naming the first failed worker."""
    from tqdm import tqdm

    if selection.shard is not None:
        raise ValueError("--workers shards the grid itself; it cannot be combined with --shard")
    bags_root = pathlib.Path(bags_root)
    grid = selection.cells(cfg, suite)
    write_experiment_record(cfg, bags_root / cfg.name)
    remove_stale_staging(unfinished(grid, bags_root, cfg), bags_root, cfg)   # before any worker writes
    logs = bags_root / cfg.name / "logs"
    logs.mkdir(parents=True, exist_ok=True)

    def done() -> int:
        return len(grid) - len(unfinished(grid, bags_root, cfg))

    finished_before = done()
    blocks = contiguous_blocks(unfinished(grid, bags_root, cfg), workers)
    spawn = multiprocessing.get_context("spawn")
    children = []
    try:
        for i, block in enumerate(blocks):
            if not block:
                continue
            mine = dataclasses.replace(selection, only=tuple(block))
            proc = spawn.Process(target=_worker_main, name=f"act-eval-worker{i}",
                                 args=(cfg, suite, str(bags_root), mine, str(logs / f"worker{i}.log"),
                                       os.getpid(), f"worker {i}/{workers} ({len(block)} cells)"))
            proc.start()
            children.append((i, proc))
        with tqdm(total=len(grid), initial=finished_before, desc=f"{cfg.name} x{workers}", unit="ep",
                  disable=not progress) as bar:
            while any(p.is_alive() for _, p in children):
                time.sleep(0.5)
                bar.update(done() - bar.n)
        failed = [(i, p) for i, p in children if p.exitcode != 0]
        if failed:
            index, proc = failed[0]
            tail = (logs / f"worker{index}.log").read_text(errors="replace").strip().splitlines()[-1:]
            raise EpisodeFailed(f"worker {index} failed (exit {proc.exitcode}): {' '.join(tail)}")
    finally:
        for _, proc in children:
            if proc.is_alive():
                os.kill(proc.pid, signal.SIGINT)
        for _, proc in children:
            proc.join(timeout=30)
            if proc.is_alive():
                proc.kill()
                proc.join()
    return {"grid": len(grid), "skipped": finished_before, "recorded": done() - finished_before,
            "bags": str(bags_root / cfg.name)}
