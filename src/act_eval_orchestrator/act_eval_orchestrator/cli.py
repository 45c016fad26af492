"""`act-eval`: the orchestrator's command line.

    act-eval poses --task transfer_cube --count 50 --seed 1000 --out config/poses/NAME.yaml
    act-eval run config/experiments/NAME.yaml [--bags DIR] [--set key=value ...] [--quiet]
    act-eval run config/experiments/NAME.yaml --attach --arm ARM --seed K
    act-eval run config/experiments/NAME.yaml --stop-when-decided [--alpha 0.05] [--round-poses 10]
    act-eval run config/experiments/NAME.yaml --ray [auto|local|HOST:PORT] [--actors N]
    act-eval report bags/NAME [bags/OTHER ...] [--out OUTDIR [--force]] [--compare ARM_A ARM_B]
    act-eval conditions bags/A bags/B ... --out OUTDIR [--force] [--compare ARM_A ARM_B]
    act-eval audit bags/NAME [--repolicy]          # exit 0: every bag passes, 1: problems
    act-eval replay BAG (--video out.mp4 | --publish [--max-gap 1.0]) [--rate 1.0]
    act-eval plan bags/NAME --effect 0.05 [--power 0.8]   # or --baseline P --seed-sd S

Errors (bad config, existing output, nothing to report) print one line and exit with status 2.
"""
from __future__ import annotations

import argparse
import pathlib
import sys

from act_sim_node.core.tasks import task_names


def _cmd_poses(args) -> int:
    from .core.pose_suite import generate_pose_suite, write_pose_suite

    suite = generate_pose_suite(args.task, args.count, args.seed)
    path = write_pose_suite(suite, args.out)
    print(f"{suite['task']}: {suite['count']} poses (seed {suite['seed']}), content hash "
          f"{suite['content_hash'][:16]} -> {path}")
    return 0


def _cmd_run(args) -> int:
    from .runner import run_main  # lazily: the runner imports rclpy and the node machinery

    result = run_main(args)
    return int(result or 0)


def _cmd_report(args) -> int:
    from .core.report import build_results, check_output_folder, write_report

    def warn(message: str) -> None:
        print(f"act-eval report: warning: {message}", file=sys.stderr)

    results = build_results(args.dirs, compare=args.compare, warn=warn)
    out = pathlib.Path(args.out) if args.out else pathlib.Path(args.dirs[0])
    check_output_folder(results, out, force=args.force)
    json_path, md_path, png_path = write_report(results, out)
    print(md_path.read_text(encoding="utf-8").split("\n## Per seed")[0].rstrip())
    print(f"\nreport: {md_path}\nresults: {json_path}\nplot: {png_path}")
    return 0


def _cmd_conditions(args) -> int:
    from .core.conditions import build_conditions, check_output_folder, write_conditions

    def warn(message: str) -> None:
        print(f"act-eval conditions: warning: {message}", file=sys.stderr)

    table = build_conditions(args.dirs, compare=args.compare, warn=warn)
    check_output_folder(table, args.out, force=args.force)
    json_path, md_path, png_path = write_conditions(table, args.out)
    print(md_path.read_text(encoding="utf-8").rstrip())
    print(f"\ntable: {md_path}\ndata: {json_path}\nplot: {png_path}")
    return 0


def _cmd_audit(args) -> int:
    from tqdm import tqdm

    from act_policy_node.core import numerics

    from .core.audit import DEFAULT_TOLERANCE, audit_experiment, check_tolerance, episode_folders
    from .core.experiment_record import load_experiment_record

    _, cfg = load_experiment_record(pathlib.Path(args.dir))   # a folder that is none: its one line, no bar
    tolerance = check_tolerance(DEFAULT_TOLERANCE if args.tolerance is None else args.tolerance)
    # The re-policy runs under the experiment's profile unless told otherwise; chosen before
    # the policy core loads torch.
    profile = numerics.apply(args.numerics or cfg.numerics)
    printed = set()
    # A bar over the bags on stderr (a 300-bag audit re-simulates for 15+ minutes); the
    # problems and the summary go to stdout as before.
    bar = tqdm(total=len(episode_folders(pathlib.Path(args.dir))), unit="bag", desc="audit",
               disable=args.quiet, file=sys.stderr, dynamic_ncols=True)

    def show(problem) -> None:
        bar.clear()
        print(f"{problem.kind:<10} {problem.bag}: {problem.message}", flush=True)
        bar.refresh()
        printed.add(id(problem))

    def after_bag(folder, problems) -> None:
        for problem in problems:
            show(problem)
        bar.update(1)

    try:
        report = audit_experiment(args.dir, repolicy=args.repolicy, seeds=args.seed, progress=after_bag,
                                  tolerance=tolerance)
    finally:
        bar.close()
    for problem in report.problems:   # experiment-level findings: grid, duplicates, hash
        if id(problem) not in printed:
            show(problem)
    s = report.summary
    kinds = ", ".join(f"{k} {n}" for k, n in sorted(s["by_kind"].items())) or "none"
    if s.get("dirty"):
        print(f"note: {s['dirty']} bag(s) were recorded from a checkout with uncommitted changes "
              f"(code_revision <sha>-dirty)")
    if args.repolicy and s["command_differences"]:
        largest = s["largest_within_tolerance"]
        print(f"repolicy (numerics {profile}, tolerance {tolerance:g}): {s['repolicy_identical']} bag(s) "
              f"identical, {s['repolicy_within_tolerance']} within tolerance"
              + (f" (largest |difference| {largest:.3g})" if largest is not None else "")
              + f", {s['repolicy_differs']} differ")
    if s.get("sequential"):
        stop = s["sequential"]
        print(f"sequential stop (alpha {stop['alpha']:g}, sequential.json): {stop['reason']}; "
              f"{stop['not_required']} grid episode(s) after the stop not required")
    print(f"audit {s['experiment']}: {'PASS' if not report.problems else 'FAIL'}: {s['passed']} of "
          f"{s['bags']} bag(s) pass, {s['missing']} of {s['grid']} grid episode(s) missing, "
          f"{s['resimulated']} re-simulated" + (f", {s['repolicy_checked']} re-policied" if args.repolicy else "")
          + f"; problems: {kinds}")
    return 0 if not report.problems else 1


def _cmd_replay(args) -> int:
    if args.video:
        from .core.replay import render_episode_video

        result = render_episode_video(args.bag, args.video, rate=args.rate)
        print(f"{result['path']}: {result['frames']} frames ({result['stored']} camera images from "
              f"the bag, {result['rerendered']} re-rendered from /sim_state, "
              f"{result['hash_mismatches']} differing from the recorded hashes, "
              f"{result['stored_mismatches']} stored images differing from their recorded hash "
              f"or the re-rendered frame)")
        return 0 if not (result["hash_mismatches"] or result["stored_mismatches"]) else 1
    from .republish import Terminated, republish_bag

    try:
        result = republish_bag(args.bag, rate=args.rate, wait_for_subscribers_s=args.wait_for_subscriber,
                               max_gap_s=args.max_gap)
    except KeyboardInterrupt as exc:   # the node and its ROS context are shut down by now
        name, code = ("SIGTERM", 143) if isinstance(exc, Terminated) else ("SIGINT", 130)
        print(f"act-eval replay: stopped by {name}; the ROS node is shut down", file=sys.stderr)
        return code
    counts = result["counts"]
    shortened = (f", {result['gaps_shortened']} gap(s) longer than {args.max_gap:g} s shortened to it"
                 if result["gaps_shortened"] else "")
    print(f"{args.bag}: republished {sum(counts.values())} messages on {len(counts)} topics{shortened}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="act-eval", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    poses = sub.add_parser("poses", help="draw a pose suite once and store it with its hash")
    poses.add_argument("--task", required=True, choices=task_names())
    poses.add_argument("--count", required=True, type=int, help="number of poses")
    poses.add_argument("--seed", required=True, type=int, help="seed of the pose generator")
    poses.add_argument("--out", required=True, help="suite file to create (never overwritten)")
    poses.set_defaults(handler=_cmd_poses)

    run = sub.add_parser("run", help="run an experiment through the ROS 2 nodes")
    run.add_argument("config", help="experiment config, e.g. config/experiments/NAME.yaml")
    run.add_argument("--attach", action="store_true",
                     help="drive sim and policy nodes already started with `ros2 run`")
    run.add_argument("--arm", action="append", default=None,
                     help="run only this arm (repeatable); with --attach: the one arm the "
                          "running policy node serves")
    run.add_argument("--seed", action="append", default=None, type=int,
                     help="run only this training seed (repeatable; only its checkpoints "
                          "need to exist); with --attach: the policy node's one seed")
    run.add_argument("--bags", default=None, help="bags root folder (default bags/)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--no-report", action="store_true", help="do not write the report at the end")
    run.add_argument("--workers", type=int, default=1,
                     help="run N sim/policy pairs in parallel, each in its own ROS domain")
    run.add_argument("--shard", default=None, metavar="I/N",
                     help="run only grid cells j with j %% N == I (e.g. one of N machines)")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a top-level experiment setting (repeatable)")
    run.add_argument("--stop-when-decided", action="store_true",
                     help="record the poses in rounds (every arm x seed each round, suite order) "
                          "and stop as soon as the sequential paired test decides "
                          "(docs/statistics.md)")
    run.add_argument("--alpha", type=float, default=None,
                     help="--stop-when-decided: level of the sequential test (default 0.05)")
    run.add_argument("--round-poses", type=int, default=None, metavar="N",
                     help="--stop-when-decided: poses per round (default 10; recorded, a "
                          "resume must use the same)")
    run.add_argument("--ray", nargs="?", const="", default=None, metavar="auto|local|HOST:PORT",
                     help="run the episodes on a Ray cluster, one sim/policy pair per actor "
                          "(default address from config/ray.yaml: auto; docs/scaling.md)")
    run.add_argument("--actors", type=int, default=None, help="--ray: number of actors (default 2)")
    run.add_argument("--ray-set", action="append", default=[], metavar="KEY=VALUE",
                     help="--ray: override a config/ray.yaml setting, e.g. num_gpus=1 (repeatable)")
    run.set_defaults(handler=_cmd_run)

    report = sub.add_parser("report", help="score finished episodes and compare arms")
    report.add_argument("dirs", nargs="+", help="experiment folders bags/<experiment>, one per "
                                                "task")
    report.add_argument("--out", default=None, help="output folder (default: the first DIR); "
                                                    "refused if it holds other experiments' results")
    report.add_argument("--force", action="store_true",
                        help="overwrite the results in --out even if they are of other experiments")
    report.add_argument("--compare", nargs=2, default=None, metavar=("ARM_A", "ARM_B"),
                        help="difference reported = ARM_A minus ARM_B (default: the "
                             "experiment's compare)")
    report.set_defaults(handler=_cmd_report)

    cond = sub.add_parser("conditions", help="one comparison across experiments that differ in task, "
                                             "execution mode, checkpoint selection or implementation: "
                                             "which conclusions change (docs/statistics.md)")
    cond.add_argument("dirs", nargs="+", help="experiment folders bags/<experiment>, one per task x condition")
    cond.add_argument("--out", required=True, help="output folder for conditions.json/.md/.png; refused if "
                                                   "it holds a table of other folders")
    cond.add_argument("--force", action="store_true", help="overwrite a table of other folders in --out")
    cond.add_argument("--compare", nargs=2, default=None, metavar=("ARM_A", "ARM_B"),
                      help="difference = ARM_A minus ARM_B (default: the experiments' compare)")
    cond.set_defaults(handler=_cmd_conditions)

    audit = sub.add_parser("audit", help="verify every bag of an experiment (re-score, "
                                         "re-simulate, provenance, completeness)")
    audit.add_argument("dir", help="experiment folder bags/<experiment>")
    audit.add_argument("--repolicy", action="store_true",
                       help="also re-run the experiment's policy of each bag's arm and seed in "
                            "closed loop on the re-simulated observations and check every "
                            "command (any record_images mode)")
    audit.add_argument("--tolerance", type=float, default=None, metavar="RAD",
                       help="largest |command difference| of a re-policy that counts as float32 "
                            "rounding (default 1e-4; 0 = bit for bit; docs/evaluation.md, Determinism)")
    audit.add_argument("--numerics", choices=("portable", "native"), default=None,
                       help="float32 kernels of the re-policy (default: the experiment's numerics)")
    audit.add_argument("--seed", action="append", type=int, default=None,
                       help="require the grid of these training seeds only (repeatable; "
                            "for an experiment run seed by seed)")
    audit.add_argument("--quiet", action="store_true", help="no progress bar")
    audit.set_defaults(handler=_cmd_audit)

    replay = sub.add_parser("replay", help="render an episode bag to video or republish it")
    replay.add_argument("bag", help="episode folder bags/<experiment>/<arm>/seed<k>/pose<i>")
    mode = replay.add_mutually_exclusive_group(required=True)
    mode.add_argument("--video", metavar="OUT.mp4", help="write the episode as an mp4")
    mode.add_argument("--publish", action="store_true",
                      help="republish the bag's topics with their recorded timing")
    replay.add_argument("--rate", type=float, default=1.0,
                        help="playback speed (1.0 = as recorded; the video runs at 50*rate fps)")
    replay.add_argument("--wait-for-subscriber", type=float, default=2.0, metavar="S",
                        help="--publish: wait up to S seconds for a first subscriber before playing "
                             "(discovery in a busy ROS domain can take longer than the default 2)")
    replay.add_argument("--max-gap", type=float, default=1.0, metavar="S",
                        help="--publish: wait at most S seconds between two messages (longer recorded "
                             "gaps, after --rate, are shortened to S and counted; default 1)")
    replay.set_defaults(handler=_cmd_replay)

    from .plan import add_plan_parser   # `plan` lives in plan.py (issue 12)
    add_plan_parser(sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except (ValueError, OSError, RuntimeError) as exc:  # RuntimeError: an episode that failed
        message = " ".join(str(exc).split()) or type(exc).__name__
        print(f"act-eval {args.command}: error: {message}", file=sys.stderr)
        return 2
    except ImportError as exc:
        print(f"act-eval {args.command}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"act-eval {args.command}: interrupted; finished episodes are kept, a rerun "
              f"completes the grid", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
