"""`act-eval run`: replay a pose suite across arms and seeds through the ROS 2 nodes.

Top layer (LeRobot's `eval_main`): the command line becomes one typed `RunRequest`; `run`
loads and checks the experiment (config, pose suite, the experiment record's hash: a
different config under the same name stops here, also when every cell is finished), runs
the selected cells in this process (grid.run_experiment) or in worker processes
(workers.run_workers), then writes the report. Layers below: grid.py (many episodes),
episode.py (one episode).
"""
from __future__ import annotations

import dataclasses
import os
import pathlib
import signal
import sys
import time
from typing import Optional, Tuple

from act_policy_node.core import numerics

from .core.experiment import load_experiment, load_experiment_suite, parse_overrides, resolve_path
from .core.experiment_record import check_experiment_record
from .episode import EpisodeFailed, IncompleteRecording  # noqa: F401  (the errors of a run)
from .grid import Selection, Shard, check_recorded_checkpoints, run_experiment, run_in_rounds
from .ray_config import RayConfig, load_ray_config
from .workers import run_workers


@dataclasses.dataclass(frozen=True)
class RunRequest:
    """What `act-eval run` was asked to do.

    Fields:
        config: experiment config file.
        overrides: top-level settings replacing the file's ("key=value", see parse_overrides).
        bags_root: bags root folder; None = <repository root>/bags.
        selection: arms, training seeds and shard to run (None = all).
        attach: drive sim and policy nodes the user started, in the current ROS_DOMAIN_ID.
        workers: local worker processes (each its own ROS domain and nodes); 1 = this process.
        progress: show a progress bar.
        report: write results.json / .md / .png at the end.
        stop_when_decided: record in rounds of `round_poses` poses and stop when the
            sequential paired test at level `alpha` decides (grid.run_in_rounds).
        ray: run on a Ray cluster with these settings (ray_workers.run_ray); None = locally.
    """

    config: pathlib.Path
    overrides: Tuple[str, ...] = ()
    bags_root: Optional[pathlib.Path] = None
    selection: Selection = Selection()
    attach: bool = False
    workers: int = 1
    progress: bool = True
    report: bool = True
    stop_when_decided: bool = False
    alpha: float = 0.05
    round_poses: int = 10
    ray: Optional[RayConfig] = None

    def __post_init__(self):
        if not isinstance(self.workers, int) or self.workers < 1:
            raise ValueError(f"--workers {self.workers!r}: expected a positive integer")
        if self.workers > 1 and self.attach:
            raise ValueError("--workers starts its own nodes; it cannot be combined with --attach")
        if self.ray is not None and (self.workers > 1 or self.attach):
            raise ValueError("--ray runs the episodes on Ray actors; it cannot be combined with "
                             "--workers or --attach")

    @classmethod
    def from_args(cls, args) -> "RunRequest":
        """From the parsed `act-eval run` options (missing attributes take the defaults)."""
        arms, seeds, shard = (getattr(args, k, None) for k in ("arm", "seed", "shard"))
        return cls(config=pathlib.Path(args.config), overrides=tuple(getattr(args, "set", None) or ()),
                   bags_root=pathlib.Path(args.bags) if getattr(args, "bags", None) else None,
                   selection=Selection(arms=tuple(arms) if arms else None,
                                       seeds=tuple(seeds) if seeds else None,
                                       shard=Shard.parse(shard) if shard is not None else None),
                   attach=bool(getattr(args, "attach", False)), workers=int(getattr(args, "workers", 1) or 1),
                   progress=not getattr(args, "quiet", False), report=not getattr(args, "no_report", False),
                   ray=_ray_config(args), **_sequential_args(args))


def _sequential_args(args) -> dict:
    """--stop-when-decided [--alpha A] [--round-poses N] as RunRequest fields."""
    alpha, rounds = getattr(args, "alpha", None), getattr(args, "round_poses", None)
    if not getattr(args, "stop_when_decided", False):
        if alpha is not None or rounds is not None:
            raise ValueError("--alpha and --round-poses belong to --stop-when-decided")
        return {}
    return {"stop_when_decided": True, **({"alpha": float(alpha)} if alpha is not None else {}),
            **({"round_poses": int(rounds)} if rounds is not None else {})}


def _ray_config(args) -> Optional[RayConfig]:
    """--ray [ADDRESS] [--actors N] [--ray-set k=v] as a RayConfig (None without --ray)."""
    if getattr(args, "ray", None) is None:
        if getattr(args, "actors", None) is not None or getattr(args, "ray_set", None):
            raise ValueError("--actors and --ray-set belong to --ray")
        return None
    return load_ray_config(overrides=args.ray_set, address=args.ray or None, actors=args.actors)


def oversubscription(cfg, workers: int, cpus: Optional[int] = None) -> Optional[str]:
    """A warning when `workers` local workers times the largest `num_threads` of the arms ask
    for more inference threads than this host has CPUs (`cpus`, default os.cpu_count()); else
    None. Threads beyond the cores only slow every query down (docs/performance.md)."""
    threads = max((arm.num_threads for arm in cfg.arms), default=1)
    cpus = cpus or os.cpu_count() or 1
    if threads == 1 or workers * threads <= cpus:
        return None
    return (f"{workers} worker(s) x num_threads {threads} = {workers * threads} inference threads on "
            f"{cpus} CPUs: queries will compete for cores and run slower, not faster")


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def run(request: RunRequest) -> dict:
    """Load, check and run the request's cells; returns the summary (see run_experiment)."""
    sel = request.selection
    cfg = load_experiment(request.config, parse_overrides(request.overrides), arms=sel.arms, seeds=sel.seeds)
    suite = load_experiment_suite(cfg)
    bags_root = request.bags_root or resolve_path("bags")
    check_experiment_record(cfg, bags_root / cfg.name)
    if cfg.runs_torch_policy:
        numerics.environment(cfg.numerics)   # NumericsError (one line) where the profile cannot hold
    if request.attach and len({(e.arm, e.seed) for e in sel.cells(cfg, suite)}) > 1:
        raise ValueError("--attach drives the nodes you started: name the one --arm and --seed they serve")
    oversubscribed = oversubscription(cfg, request.workers if request.ray is None else 1)
    if oversubscribed:
        print(f"act-eval run: warning: {oversubscribed}", file=sys.stderr)
    # SIGTERM behaves like Ctrl-C: nodes are stopped, only complete bags remain.
    signal.signal(signal.SIGTERM, _interrupt)

    def run_cells(selection: Selection) -> dict:
        # every backend and round: no episode of an (arm, seed) whose checkpoint was replaced
        check_recorded_checkpoints(cfg, suite, bags_root, selection.cells(cfg, suite))
        if request.ray is not None:
            from .ray_workers import run_ray   # lazily: imports ray

            return run_ray(cfg, suite, bags_root, selection, request.ray, progress=request.progress)
        if request.workers > 1:
            return run_workers(cfg, suite, bags_root, selection, request.workers, progress=request.progress)
        return run_experiment(cfg, suite, bags_root, selection, attach=request.attach, progress=request.progress)

    if request.stop_when_decided:
        return run_in_rounds(cfg, suite, bags_root, sel, request.round_poses, request.alpha, run_cells,
                             progress=request.progress)
    return run_cells(sel)


def write_run_report(folder: pathlib.Path) -> None:
    """results.json / results.md / results.png of the experiment folder, and the table printed."""
    from .core.report import build_results, write_report

    results = build_results([folder], warn=lambda m: print(f"act-eval run: warning: {m}"))
    json_path, md_path, png_path = write_report(results, folder)
    print(md_path.read_text(encoding="utf-8").split("\n## Per seed")[0].rstrip())
    print(f"\nreport: {md_path}\nresults: {json_path}\nplot: {png_path}")


def run_main(args) -> int:
    """CLI entry (`act-eval run CONFIG [--attach --arm A --seed S] [--bags DIR] [--set k=v]`)."""
    request = args if isinstance(args, RunRequest) else RunRequest.from_args(args)
    started = time.time()
    summary = run(request)
    print(f"{pathlib.Path(summary['bags']).name}: recorded {summary['recorded']} episode(s), skipped "
          f"{summary['skipped']} already finished, of {summary['grid']} in {time.time() - started:.0f} s "
          f"-> {summary['bags']}")
    if "sequential" in summary:
        print(f"sequential test: {summary['sequential']['reason']}; {summary['not_run']} episode(s) "
              f"of the grid not run")
    if request.report:
        write_run_report(pathlib.Path(summary["bags"]))
    return 0
