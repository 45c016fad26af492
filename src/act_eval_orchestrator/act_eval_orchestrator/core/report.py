"""The report: finished episodes -> per-seed rates, paired differences -> results.json/.md/.png.

Layout read: bags/<experiment>/<arm>/seed<k>/pose<i>/episode.json, one per finished episode
(folders with '.partial' in their name, and hidden staging folders such as '.staging-<pid>',
are unfinished and skipped). Success is re-scored from each episode's recorded rewards (and
must agree with the max_reward it records). Which two arms are compared comes from the
`compare` argument, else `compare` in <experiment>/experiment.yaml or experiment.json (the
resolved config beside the bags), else, with exactly two arms, their sorted names (warned).

Trust: an experiment.json whose recorded hash is not its content's is refused (its grid and
checks would be a forger's); episode folders left out are named in results.md ("Not verified");
a sequential.json is used only when it is the record this experiment's run writes, and a
verified early stop limits the grid to the poses the test used. Outputs are replaced atomically
and never written through a symlink (core/output_files.py); `--out` is refused when it holds
results of other experiments by name and config hash.

Rates are fractions in results.json and percent in results.md and the plot.
"""
from __future__ import annotations

import json
import pathlib
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import yaml

from . import episode_stats, sequential, stats
from .episode_record import (EPISODE_FILE, EpisodeRecordError, experiment_disagreements,
                             read_episode_record, regular_file_problem)
from act_sim_node.core.tasks import get_task, task_names

from .experiment import episode_grid, load_experiment_suite, selected_pose_indices
from .experiment_record import hash_problem, load_experiment_record
from .output_files import (read_json_file, refuse_foreign_output, refuse_links, write_figure, write_json,
                           write_text)
from .scoring import N_STAGES, score_episode

RESULTS_FORMAT = "act-results/1"
TASK_TITLES = {name: get_task(name).title for name in task_names()}   # the task registry's titles


class ReportError(ValueError):
    """Nothing to report or an unreadable episode; the message is one line naming the path."""


def collect_episodes(experiment_dir, warn: Callable[[str], None] = lambda m: None,
                     not_counted: Optional[List[List[str]]] = None) -> List[Dict[str, Any]]:
    """Every finished episode under `experiment_dir` that counts, re-scored, in path order.

    An episode counts when its folder holds a finished bag (episode.json with metadata.yaml
    and its .mcap as regular files) and, where the folder's experiment.json is usable, the
    folder is a cell of the experiment's grid named after the record and the record is the
    experiment's (core/episode_record.experiment_disagreements: policy kind, checkpoint,
    execution, episode length, record mode, sim config and cameras). Others are skipped with a warning naming them;
    folders named '*.partial*' or starting with '.' (staging) are skipped silently.

    Each returned dict is the record plus `score` (see `score_episode`) and `folder`
    (the episode folder relative to `experiment_dir`); each folder left out is appended to
    `not_counted` (when given) as [folder, why].
    Raises:
        ReportError: a missing folder, an experiment.json whose recorded hash is not its
            content's (edited: its grid and checks cannot be trusted), an invalid record
            (core/episode_record.py), a recorded max_reward that disagrees with the rewards,
            or the same (arm, seed, pose) twice.
    """
    root = pathlib.Path(experiment_dir)
    if not root.is_dir():
        raise ReportError(f"{root}: no such experiment folder")
    try:
        exp_record, cfg = load_experiment_record(root)
        grid = {tuple(c) for c in episode_grid(cfg, load_experiment_suite(cfg))}
    except (ValueError, OSError):   # no usable experiment.json: every finished bag counts
        exp_record, cfg, grid = None, None, None
    if cfg is not None and hash_problem(exp_record, cfg):
        raise ReportError(f"{root / 'experiment.json'}: {hash_problem(exp_record, cfg)}; the report "
                          f"does not count bags against an unverified experiment record")
    sim_config = _experiment_sim_config(cfg)
    episodes, seen = [], {}
    for path in sorted(root.rglob(EPISODE_FILE)):
        rel = path.relative_to(root)
        if any(".partial" in part or part.startswith(".") for part in rel.parts):
            continue  # unfinished: a '*.partial*' folder or a hidden staging folder
        try:
            record = read_episode_record(path.parent)
        except EpisodeRecordError as exc:
            raise ReportError(str(exc)) from None
        why = _not_counted(path.parent, rel.parent, record, cfg, exp_record, grid, sim_config)
        if why:
            warn(f"{root}: {rel.parent} not counted: {why}")
            if not_counted is not None:
                not_counted.append([str(rel.parent), why])
            continue
        try:
            score = score_episode(record["rewards"])
        except (TypeError, ValueError) as exc:
            raise ReportError(f"{path}: {exc}") from None
        if record["max_reward"] != score["max_reward"]:
            raise ReportError(f"{path}: max_reward {record['max_reward']} disagrees with its "
                              f"rewards (max {score['max_reward']})")
        key = (record["experiment"], record["arm"], record["seed"], record["pose_index"])
        if key in seen:
            raise ReportError(f"{path}: episode {key[1:]} also recorded in {seen[key]}")
        seen[key] = rel.parent
        episodes.append(dict(record, score=score, folder=str(rel.parent)))
    return episodes


def _experiment_sim_config(cfg) -> Optional[Dict[str, Any]]:
    """The experiment's SimConfig as episode records hold it; None if not loadable."""
    if cfg is None:
        return None
    from act_sim_node.core.config import load_sim_config

    from .experiment import resolve_path
    try:
        return load_sim_config(resolve_path(cfg.sim_config), cfg.sim_overrides()).to_dict()
    except (ValueError, OSError):
        return None


def _not_counted(folder: pathlib.Path, rel: pathlib.Path, record, cfg, exp_record, grid,
                 sim_config) -> Optional[str]:
    """Why an episode folder does not count (None when it does); see `collect_episodes`."""
    for name in ("metadata.yaml", record["bag"] or ".mcap"):
        if regular_file_problem(folder / name):
            return f"no finished bag ({name} {regular_file_problem(folder / name)})"
    if cfg is None:
        return None
    cell = (record["arm"], record["seed"], record["pose_index"])
    if rel.parts != (record["arm"], f"seed{record['seed']}", f"pose{record['pose_index']}"):
        return f"the folder is not the cell {'/'.join(map(str, cell))} its record names"
    if cell not in grid:
        return f"{record['arm']}/seed{record['seed']}/pose{record['pose_index']} is not in the experiment's grid"
    if record["experiment_hash"] != exp_record.get("experiment_hash"):
        return "experiment_hash is not experiment.json's"
    problems = experiment_disagreements(record, cfg, sim_config, check_pose_suite=False)
    return "; ".join(problems) if problems else None


def _read_compare(experiment_dir: pathlib.Path) -> Optional[List[str]]:
    for name in ("experiment.yaml", "experiment.json"):
        path = experiment_dir / name
        if path.is_file():
            try:
                data = yaml.safe_load(path.read_text(encoding="utf-8"))  # JSON is YAML too
            except yaml.YAMLError:
                raise ReportError(f"{path}: malformed experiment record") from None
            if isinstance(data, dict) and data.get("compare"):
                return list(data["compare"])
    return None


def _choose_compare(folder: pathlib.Path, arms: List[str], compare, warn) -> Optional[List[str]]:
    """The two arms to difference: `compare` as given (an unknown arm is an error), else the
    experiment record's (an arm with no episodes yet - a run of some arms only - gives a
    warning and no difference), else the only two arms there are."""
    recorded = not compare
    compare = list(compare) if compare else _read_compare(folder)
    if compare:
        unknown = [a for a in compare if a not in arms]
        if recorded and len(compare) == 2 and unknown:
            warn(f"{folder}: no paired difference yet: compare arm(s) {', '.join(unknown)} "
                 f"have no episodes")
            return None
        if len(compare) != 2 or unknown:
            raise ReportError(f"{folder}: compare {compare} must name two of the arms "
                              f"{', '.join(arms)}")
        return compare
    if len(arms) == 2:
        warn(f"{folder}: no compare arms recorded; reporting {arms[0]} minus {arms[1]}")
        return sorted(arms)
    if len(arms) > 2:
        warn(f"{folder}: {len(arms)} arms and no compare recorded; no paired difference")
    return None


def summarize_experiment(folder, episodes: Sequence[Dict[str, Any]], compare=None,
                         confidence: float = 0.95,
                         warn: Callable[[str], None] = lambda m: None,
                         not_counted: Sequence[Sequence[str]] = ()) -> Dict[str, Any]:
    """One experiment's results from its episodes (all of one experiment and task).

    Returns:
        experiment, task, compare, arms {arm: {per_seed {seed: {success_rate,
        stage_reach_rates [4], n_episodes}}, mean, sd, n_seeds, stage_reach_means [4]}},
        difference (see `stats.summarize_differences`, rates as fractions) or None,
        provenance (with `not_counted`: the [folder, why] of episode folders left out),
        sequential (the recomputed --stop-when-decided block or None) and
        sequential_problem (why the folder's sequential.json was not used, or None).
    """
    folder = pathlib.Path(folder)
    names = sorted({e["experiment"] for e in episodes})
    tasks = sorted({e["task"] for e in episodes})
    if len(names) > 1 or len(tasks) > 1:
        raise ReportError(f"{folder}: holds episodes of several experiments/tasks "
                          f"({', '.join(names + tasks)}); pass each experiment folder")
    cells: Dict[str, Dict[int, List[Dict[str, Any]]]] = {}
    for e in episodes:
        cells.setdefault(e["arm"], {}).setdefault(int(e["seed"]), []).append(e)
    arms = {}
    for arm in sorted(cells):
        per_seed = {}
        for seed in sorted(cells[arm]):
            scores = [e["score"] for e in cells[arm][seed]]
            per_seed[seed] = {
                "success_rate": stats.success_rate([s["success"] for s in scores]),
                "stage_reach_rates": [stats.success_rate([s["stages_reached"][k] for s in scores])
                                      for k in range(N_STAGES)],
                "n_episodes": len(scores),
            }
        summary = stats.summarize_arm({s: c["success_rate"] for s, c in per_seed.items()})
        summary["per_seed"] = per_seed
        summary["stage_reach_means"] = [
            stats.mean_sd([c["stage_reach_rates"][k] for c in per_seed.values()])[0]
            for k in range(N_STAGES)]
        arms[arm] = summary
    block, block_problem = _sequential_block(folder, episodes, warn)
    stopped = block is not None and block["status"] in ("decided", "futile")
    grid = _grid_status(folder, cells, warn,
                        poses=block["required_poses"] if stopped else None)
    if grid is None or not grid["not_run"]:   # a grid shortfall was already named above
        _warn_incomplete(folder, cells, warn)
    chosen = _choose_compare(folder, sorted(arms), compare, warn)
    difference = None
    if chosen:
        rates = [{s: c["success_rate"] for s, c in arms[a]["per_seed"].items()} for a in chosen]
        if set(rates[0]) != set(rates[1]):
            warn(f"{folder}: {chosen[0]} has seeds {sorted(rates[0])}, {chosen[1]} has "
                 f"{sorted(rates[1])}; the difference uses the seeds both have")
        try:
            difference = stats.compare_arms(rates[0], rates[1], confidence)
        except ValueError as exc:
            raise ReportError(f"{folder}: {exc}") from None
    provenance = dict(_provenance(folder, cells, grid, warn), not_counted=[list(n) for n in not_counted])
    return {"experiment": names[0], "task": tasks[0], "compare": chosen, "arms": arms,
            "difference": difference, "provenance": provenance,
            # issue 12: per-cell intervals and the pose-paired comparison (docs/statistics.md)
            **episode_stats.episode_statistics(cells, chosen, difference, confidence),
            "sequential": block, "sequential_problem": block_problem,
            # the stage each episode reached (max reward 0..4): results.png's outcome matrix
            "pose_stages": {arm: {seed: {int(e["pose_index"]): int(e["score"]["max_reward"])
                                         for e in sorted(eps, key=lambda e: e["pose_index"])}
                                  for seed, eps in sorted(cells[arm].items())}
                            for arm in sorted(cells)}}


def _sequential_block(folder, episodes, warn) -> Tuple[Optional[Dict[str, Any]], Optional[str]]:
    """(the --stop-when-decided test recomputed from the bags with the settings of the
    folder's sequential.json (core/sequential.py), why the record was not used): (None, None)
    for a run without one. A record that is malformed, or (with a usable experiment.json) not
    the one a run of this experiment writes, or whose pose order lacks a pose of the compared
    arms' counted bags, gives (None, the sentence) and one warning: the other statistics stand.
    The block's `required_poses` are the poses the grid needs after its stop (all without one)."""
    path = pathlib.Path(folder) / sequential.RECORD_FILE
    try:
        record = sequential.read_record(folder)
    except ValueError as exc:
        warn(f"{exc}; no sequential block")
        return None, " ".join(str(exc).split())
    if record is None:
        return None, None
    compared = [e for e in episodes if e["arm"] in record["compare"]]
    try:
        _, cfg = load_experiment_record(folder)
        suite = load_experiment_suite(cfg)
    except (ValueError, OSError):   # no usable experiment.json: checked against the bags only
        problems = sequential.record_disagreements(
            record, record["compare"], record["seeds"], record["pose_order"],
            [int(e["pose_index"]) for e in compared])
    else:
        shared = sorted(set(cfg.arm(cfg.compare[0]).seeds) & set(cfg.arm(cfg.compare[1]).seeds)) \
            if cfg.compare else []
        problems = sequential.record_disagreements(
            record, cfg.compare or [], shared, selected_pose_indices(cfg, suite),
            [int(e["pose_index"]) for e in compared])
    if problems:
        problem = f"{path}: not the record of this experiment's sequential run: {'; '.join(problems)}"
        warn(f"{problem}; no sequential block")
        return None, problem
    block = sequential.test_from_episodes(episodes, record)
    block["required_poses"] = sequential.required_poses(block, record)
    later = sorted({int(e["pose_index"]) for e in episodes}
                   - set(record["pose_order"][:block["poses_used"]]))
    block["poses_recorded_after_stop"] = later
    if later and block["status"] != "continue":
        warn(f"{folder}: {len(later)} pose(s) recorded beyond the sequential test's stop "
             f"(another run); the other statistics count them")
    return block, None


def _warn_incomplete(folder, cells, warn) -> None:
    """Warn when arm/seed cells hold different numbers of episodes or different poses (the
    check for folders without a usable experiment.json, or whose grid is otherwise covered)."""
    counts = {(arm, seed): len(eps) for arm, by_seed in cells.items() for seed, eps in
              by_seed.items()}
    poses = {key: sorted(e["pose_index"] for e in cells[key[0]][key[1]]) for key in counts}
    if len(set(counts.values())) > 1:
        listing = ", ".join(f"{a}/seed{s}: {n}" for (a, s), n in sorted(counts.items()))
        warn(f"{folder}: incomplete grid, episodes per arm/seed differ ({listing})")
    elif len({tuple(p) for p in poses.values()}) > 1:
        warn(f"{folder}: arms/seeds ran different poses; pairs are not on the same poses")


def _grid_status(folder, cells, warn, poses: Optional[Sequence[int]] = None) -> Optional[Dict[str, Any]]:
    """How much of the experiment's grid (from its experiment.json) the episodes cover:
    {grid_episodes, recorded, not_run [[arm, seed], ...], after_sequential_stop}; None
    without a usable record. `poses`: the poses a verified sequential stop used (the grid
    is then those poses only; `after_sequential_stop` counts the cells the stop saved)."""
    try:
        _, cfg = load_experiment_record(folder)
        grid = set(episode_grid(cfg, load_experiment_suite(cfg)))
    except (ValueError, OSError):   # ExperimentError is a ValueError
        return None
    saved = 0
    if poses is not None:
        kept = {c for c in grid if c[2] in set(poses)}
        grid, saved = kept, len(grid) - len(kept)
    recorded = {(arm, seed, int(e["pose_index"])) for arm, by_seed in cells.items()
                for seed, eps in by_seed.items() for e in eps}
    missing = grid - recorded
    not_run = sorted({(a, s) for a, s, _ in missing})
    if missing:
        warn(f"{folder}: {len(grid) - len(missing)} of {len(grid)} grid episodes recorded; "
             f"missing episodes of {', '.join(f'{a}/seed{s}' for a, s in not_run)}")
    status = {"grid_episodes": len(grid), "recorded": len(grid & recorded), "not_run": [list(c) for c in not_run]}
    return status if poses is None else dict(status, after_sequential_stop=saved)


def _unique(values, what: str, warn) -> Any:
    distinct = sorted({v for v in values if v is not None}, key=str)
    if len(distinct) > 1:
        warn(f"{what}: several values seen ({', '.join(map(str, distinct))})")
        return distinct
    return distinct[0] if distinct else None


def _provenance(folder, cells, grid, warn) -> Dict[str, Any]:
    every = [e for by_seed in cells.values() for eps in by_seed.values() for e in eps]
    checkpoints = {arm: {seed: _unique([e.get("checkpoint_sha256") for e in eps],
                                       f"{folder}: {arm}/seed{seed} checkpoint sha256", warn)
                         for seed, eps in by_seed.items()} for arm, by_seed in cells.items()}
    return {
        "experiment_hash": _unique([e["experiment_hash"] for e in every],
                                   f"{folder}: experiment hash", warn),
        "pose_suite": _unique([e.get("pose_suite") for e in every], f"{folder}: pose suite",
                              lambda m: None),
        "pose_suite_hash": _unique([e["pose_suite_hash"] for e in every],
                                   f"{folder}: pose suite hash", warn),
        "code_revisions": sorted({str(e.get("code_revision")) for e in every}),
        "checkpoint_sha256": checkpoints,
        "episodes_per_arm_seed": {arm: {seed: len(eps) for seed, eps in by_seed.items()}
                                  for arm, by_seed in cells.items()},
        "n_episodes": len(every),
        "grid": grid,
    }


def build_results(experiment_dirs: Sequence, compare=None, confidence: float = 0.95,
                  warn: Callable[[str], None] = lambda m: None) -> Dict[str, Any]:
    """Results over one or more experiment folders (one task each), aggregated with equal
    task weights when there are several.

    Raises:
        ReportError: a folder with no finished episodes, or two folders for the same task.
    """
    per_task: Dict[str, Dict[str, Any]] = {}
    for folder in experiment_dirs:
        skipped: List[List[str]] = []
        episodes = collect_episodes(folder, warn, not_counted=skipped)
        if not episodes:
            raise ReportError(f"{folder}: no finished episodes (episode.json) to report")
        result = summarize_experiment(folder, episodes, compare, confidence, warn, not_counted=skipped)
        if result["task"] in per_task:
            raise ReportError(f"{folder}: a second experiment for task {result['task']} "
                              f"({per_task[result['task']]['experiment']} is the first); to compare "
                              f"one task under several conditions use `act-eval conditions`")
        per_task[result["task"]] = result
    aggregate = None
    if len(per_task) > 1:
        compares = {tuple(r["compare"] or ()) for r in per_task.values()}
        if len(compares) > 1:
            warn(f"experiments compare different arms ({sorted(compares)}); no aggregate "
                 f"difference")
        aggregate = stats.aggregate_tasks(
            {task: {"arms": {a: {s: c["success_rate"] for s, c in arm["per_seed"].items()}
                             for a, arm in r["arms"].items()},
                    "difference": r["difference"]["per_seed"]
                    if r["difference"] and len(compares) == 1 else None}
             for task, r in per_task.items()}, confidence)
    return {"format": RESULTS_FORMAT, "confidence": confidence,
            "experiments": [r["experiment"] for r in per_task.values()],
            "tasks": per_task, "aggregate": aggregate}


def _pct(value: Optional[float], signed: bool = False) -> str:
    return episode_stats.format_points(value, signed)


def per_seed_points(diff: Dict[str, Any]) -> str:
    """A paired `difference` block's per-seed values as signed percentage points:
    "s0: +6.0, s1: +10.0" (results.md and zoo/README.md both show it)."""
    return ", ".join(f"s{s}: {_pct(d, True)}" for s, d in diff["per_seed"].items())


def signed_points(value: Optional[float]) -> str:
    """A fraction as signed percentage points with one decimal ("+7.3"); "-" for None."""
    return _pct(value, True)


def render_markdown(results: Dict[str, Any]) -> str:
    """results.md: the arms table (like ACT's Table II), then the paired-difference table."""
    tasks = list(results["tasks"])
    aggregate = results["aggregate"]
    columns = [TASK_TITLES.get(t, t) for t in tasks] + (["Aggregate"] if aggregate else [])
    arms = sorted({a for r in results["tasks"].values() for a in r["arms"]})
    conf = round(100 * results["confidence"])
    lines = [f"# Results: {', '.join(results['experiments'])}", "",
             "Success rate (%) per arm: mean (SD) across training seeds, n = seeds; every arm "
             "ran the same pose suite" + ("; aggregate = equal task weights." if aggregate
                                          else "."), "",
             "| Arm | " + " | ".join(columns) + " |",
             "|:--|" + "--:|" * len(columns)]
    for arm in arms:
        cells = []
        for summary in [results["tasks"][t]["arms"].get(arm) for t in tasks] + (
                [aggregate["arms"].get(arm)] if aggregate else []):
            cells.append("-" if summary is None else
                         f"{_pct(summary['mean'])} ({_pct(summary['sd'])}), n={summary['n_seeds']}")
        lines.append(f"| {arm} | " + " | ".join(cells) + " |")
    rows = [(TASK_TITLES.get(t, t), r["difference"], r["compare"])
            for t, r in results["tasks"].items() if r["difference"]]
    if aggregate and aggregate["difference"]:
        rows.append(("Aggregate", aggregate["difference"], rows[0][2]))
    if rows:
        a, b = rows[0][2]
        lines += ["", f"## Paired difference: {a} minus {b} (percentage points, paired by seed)",
                  "", f"| Task | Mean | SD | {conf}% CI (t) | n seeds | Per seed |",
                  "|:--|--:|--:|--:|--:|:--|"]
        for title, diff, _ in rows:
            ci = diff["ci"]
            ci_text = f"[{_pct(ci[0], True)}, {_pct(ci[1], True)}]" if ci else "-"
            lines.append(f"| {title} | {_pct(diff['mean'], True)} | {_pct(diff['sd'])} | "
                         f"{ci_text} | {diff['n_seeds']} | {per_seed_points(diff)} |")
    lines += episode_stats.paired_markdown(results["tasks"], TASK_TITLES, results["confidence"])
    for task, r in results["tasks"].items():
        if r.get("sequential"):
            lines += sequential.sequential_markdown(TASK_TITLES.get(task, task), r["sequential"])
        elif r.get("sequential_problem"):
            lines += ["", f"## Sequential evaluation ({TASK_TITLES.get(task, task)}): not verified", "",
                      f"**Not verified**: {r['sequential_problem']}. No stopping decision is reported; "
                      f"the statistics above use every counted episode."]
    lines += ["", "## Per seed (success %, then stages 1-4 reached %)", "",
              "| Task | Arm | Seed | Episodes | Success | Stage 1 | Stage 2 | Stage 3 | Stage 4 |",
              "|:--|:--|--:|--:|--:|--:|--:|--:|--:|"]
    for task, r in results["tasks"].items():
        for arm, summary in r["arms"].items():
            for seed, cell in summary["per_seed"].items():
                stages = " | ".join(_pct(v) for v in cell["stage_reach_rates"])
                lines.append(f"| {TASK_TITLES.get(task, task)} | {arm} | {seed} | "
                             f"{cell['n_episodes']} | {_pct(cell['success_rate'])} | {stages} |")
    lines += episode_stats.cell_intervals_markdown(results["tasks"], TASK_TITLES,
                                                   results["confidence"])
    lines += ["", "## Provenance", ""]
    for task, r in results["tasks"].items():
        p = r["provenance"]
        lines.append(f"- {r['experiment']} ({task}): experiment hash {p['experiment_hash']}, "
                     f"pose suite {p['pose_suite']} ({p['pose_suite_hash']}), "
                     f"{p['n_episodes']} episodes, code {', '.join(p['code_revisions'])}")
        note = incomplete_note(p.get("grid"))
        if note:
            lines.append(f"- {note}")
        if (p.get("grid") or {}).get("after_sequential_stop"):
            lines.append(f"- {p['grid']['after_sequential_stop']} episode(s) of the experiment's grid, on the "
                         f"poses after the sequential stop, not run (not needed by the test)")
        skipped = p.get("not_counted") or []
        if skipped:
            lines.append(f"- **Not verified**: {len(skipped)} episode folder(s) here are not counted: "
                         + "; ".join(f"{f} ({why})" for f, why in skipped[:5])
                         + ("; ..." if len(skipped) > 5 else "") + " (`act-eval audit` checks each)")
    return "\n".join(lines) + "\n"


def incomplete_note(grid: Optional[Dict[str, Any]]) -> Optional[str]:
    """The markdown sentence naming what a provenance `grid` block lacks; None when complete
    or unknown (results.md and zoo/README.md both state it)."""
    if not grid or grid["recorded"] >= grid["grid_episodes"]:
        return None
    return (f"**Incomplete**: {grid['recorded']} of {grid['grid_episodes']} episodes of the "
            f"experiment's grid recorded; missing episodes of "
            + ", ".join(f"{a}/seed{s}" for a, s in grid["not_run"]))


def plot_results(results: Dict[str, Any], path) -> pathlib.Path:
    """results.png. Top row: one panel per task (+ aggregate): per-seed success marks
    (jittered) per arm and the arm's mean with an SD error bar, like ACT's Fig. 1b. Then per
    task: the per-pose outcome matrix (rows (arm, seed), columns poses, colour the stage
    reached: max reward 0..4, white = not run) and every (arm, seed) success rate with its
    Wilson interval."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    panels = [(TASK_TITLES.get(t, t), {a: (s["per_seed"], s["mean"], s["sd"])
                                        for a, s in r["arms"].items()})
              for t, r in results["tasks"].items()]
    if results["aggregate"]:
        panels.append(("Aggregate", {a: (s["per_seed"], s["mean"], s["sd"])
                                     for a, s in results["aggregate"]["arms"].items()}))
    arms = sorted({a for _, by_arm in panels for a in by_arm})
    detail = [(TASK_TITLES.get(t, t), r) for t, r in results["tasks"].items()
              if r.get("pose_stages")]
    rng = np.random.default_rng(0)  # fixed jitter: the same results give the same picture
    width = max(1.2 + 2.4 * len(panels), 10.0 if detail else 0.0)
    fig = plt.figure(figsize=(width, 3.6 + 3.0 * len(detail)))
    grid = fig.add_gridspec(1 + len(detail), 1, height_ratios=[3.6] + [3.0] * len(detail))
    top = grid[0].subgridspec(1, len(panels))
    axes = [fig.add_subplot(top[0, i]) for i in range(len(panels))]
    for ax, (title, by_arm) in zip(axes, panels, strict=True):
        for x, arm in enumerate(arms):
            if arm not in by_arm:
                continue
            per_seed, mean, sd = by_arm[arm]
            rates = [c["success_rate"] if isinstance(c, dict) else c for c in per_seed.values()]
            ax.scatter(x + rng.uniform(-0.12, 0.12, len(rates)), 100 * np.array(rates),
                       s=18, alpha=0.7, color=f"C{x}", zorder=2)
            ax.errorbar(x + 0.28, 100 * mean, yerr=None if sd is None else 100 * sd, fmt="D",
                        color="black", capsize=4, markersize=5, zorder=3)
        ax.set_title(f"{title}: dots seeds, diamond mean ± SD", fontsize=9)
        ax.set_xticks(range(len(arms)))
        ax.set_xticklabels(arms, rotation=20, ha="right", fontsize=8)
        ax.set_xlim(-0.6, len(arms) - 0.2)
        ax.set_ylim(-5, 105)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("success rate (%)")
    for k, (title, r) in enumerate(detail, start=1):
        row = grid[k].subgridspec(1, 2, width_ratios=[2.6, 1.0], wspace=0.55)
        _plot_outcome_matrix(fig.add_subplot(row[0, 0]), title, r["pose_stages"], np)
        _plot_wilson(fig.add_subplot(row[0, 1]), r.get("cell_intervals") or {}, arms,
                     round(100 * results["confidence"]), np)
    fig.tight_layout()
    try:
        return write_figure(fig, path)
    finally:
        plt.close(fig)


def _plot_outcome_matrix(ax, title, pose_stages, np) -> None:
    """Rows (arm, seed), columns the poses any cell ran (sorted), colour = max reward."""
    from matplotlib.colors import BoundaryNorm, ListedColormap

    rows = [(arm, seed) for arm in pose_stages for seed in pose_stages[arm]]
    poses = sorted({int(p) for arm in pose_stages for by_pose in pose_stages[arm].values()
                    for p in by_pose})
    column = {p: j for j, p in enumerate(poses)}
    matrix = np.full((len(rows), len(poses)), np.nan)
    for i, (arm, seed) in enumerate(rows):
        for pose, stage in pose_stages[arm][seed].items():
            matrix[i, column[int(pose)]] = stage
    palette = ["#d7301f", "#fc8d59", "#fdcc8a", "#91bfdb", "#1a9850"]   # max reward 0..4
    colours = ListedColormap(palette).with_extremes(bad="white")
    ax.imshow(np.ma.masked_invalid(matrix), aspect="auto", interpolation="nearest",
              cmap=colours, norm=BoundaryNorm(np.arange(-0.5, N_STAGES + 1), colours.N))
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels([f"{arm} s{seed}" for arm, seed in rows], fontsize=7)
    step = max(1, len(poses) // 25)
    ax.set_xticks(range(0, len(poses), step))
    ax.set_xticklabels([str(poses[j]) for j in range(0, len(poses), step)], fontsize=7)
    ax.set_xlabel("pose index", fontsize=8)
    ax.set_title(f"{title}: stage reached per pose (max reward)", fontsize=9)
    from matplotlib.patches import Patch

    names = ["0 none"] + [f"stage {k}" for k in range(1, N_STAGES)] + [f"{N_STAGES} success"]
    handles = [Patch(facecolor=c, label=n) for c, n in zip(palette, names, strict=True)]
    handles.append(Patch(facecolor="white", edgecolor="grey", label="not run"))
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.16),
              ncol=len(handles), fontsize=7, frameon=False, handlelength=1.2)


def _plot_wilson(ax, cell_intervals, arms, confidence_pct, np) -> None:
    """Every (arm, seed) success rate with its Wilson interval, grouped by arm."""
    labels = []
    for arm in arms:
        for seed, cell in (cell_intervals.get(arm) or {}).items():
            s = cell["success"]
            y = len(labels)
            low, high = 100 * s["wilson"][0], 100 * s["wilson"][1]
            ax.errorbar(100 * s["rate"], y, xerr=[[100 * s["rate"] - low], [high - 100 * s["rate"]]],
                        fmt="o", color=f"C{arms.index(arm)}", capsize=3, markersize=4)
            labels.append(f"{arm} s{seed} ({s['successes']}/{s['n']})")
    ax.set_yticks(range(len(labels)))
    ax.set_yticklabels(labels, fontsize=7)
    ax.set_ylim(len(labels) - 0.5, -0.5)   # first cell on top
    ax.set_xlim(-2, 102)
    ax.set_xlabel(f"success (%), Wilson {confidence_pct}%", fontsize=8)
    ax.grid(axis="x", alpha=0.3)
    ax.set_title("per seed", fontsize=9)


RESULT_FILES = ("results.json", "results.md", "results.png")


def results_identity(results: Dict[str, Any]) -> List[List[Any]]:
    """[[experiment name, experiment hash], ...] of a results dict, one per task in order:
    which experiments - by config, not only by name - a results.json is of."""
    return [[r["experiment"], r["provenance"]["experiment_hash"]] for r in results["tasks"].values()]


def _show_identity(identity) -> str:
    return ", ".join(f"{name} (config {str(h)[:12]})" for name, h in identity)


def check_output_folder(results: Dict[str, Any], out_dir, force: bool = False) -> None:
    """Refuse (OutputError, a ValueError) to write `results` into a folder holding other
    results: its results.json must be of the same experiments by name and config hash (or
    absent, with no results.md / .png), and an experiment.json there (a bags folder) must be
    of one of them; `force` skips the check."""
    if force:
        return
    expected = json.loads(json.dumps(results_identity(results)))   # as results.json holds it
    refuse_foreign_output(out_dir, RESULT_FILES, results_identity, expected, "results", _show_identity)
    record = read_json_file(pathlib.Path(out_dir) / "experiment.json")
    if isinstance(record, dict) and [record.get("name"), record.get("experiment_hash")] not in expected:
        raise ReportError(f"{out_dir} is the bags folder of another experiment ({record.get('name')}, "
                          f"config {str(record.get('experiment_hash'))[:12]}), not of "
                          f"{_show_identity(expected)}; choose another --out, or pass --force to write there")


def write_report(results: Dict[str, Any], out_dir) -> Tuple[pathlib.Path, ...]:
    """Write results.json, results.md and results.png into `out_dir` (created), each replaced
    atomically and none through a symbolic link (core/output_files.py); their paths."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    refuse_links([out / name for name in RESULT_FILES])   # before any of them changes
    json_path = write_json(out / "results.json", results, indent=2, sort_keys=False)
    md_path = write_text(out / "results.md", render_markdown(results))
    return json_path, md_path, plot_results(results, out / "results.png")
