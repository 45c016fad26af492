"""One comparison under several conditions: does the conclusion survive them?

The forensic re-run's finding is that the answer to "does the CVAE encoder help?" can flip
with the task, the checkpoint selection (best validation loss vs the final weights) and the
execution mode (chunked vs temporal ensembling). `act-eval conditions DIR [DIR ...]` puts the
same paired comparison (compare[0] minus compare[1]) of several experiment folders into one
table (the re-run's Table II layout: one row per task x implementation x execution x
selection), adds the equal-weight aggregate over tasks for every condition that has more than
one task, and states which conclusions change when only the execution mode, only the
selection or only the implementation changes.

A condition is read from the episodes, never from folder names:
- execution: the compared arms' recorded `execution` (e.g. "chunked", "temporal_ensemble");
- selection: the checkpoint each compared arm served, by its stem ("best" = lowest validation
  loss, "final" = the last step's weights, "step_000400", ...; a LeRobot `pretrained_model`
  folder by its parent, e.g. "last"); None for policies without checkpoints;
- implementation: "lerobot" for a LeRobot checkpoint folder, "ours" for our safetensors stems.
Arms or seeds that disagree give "mixed (a / b)": such a row is reported but compared with no
other.

The conclusion of a row comes from the report's primary interval (t over seeds,
docs/statistics.md): "A ahead" when the whole interval is above 0, "B ahead" when below, "not
shown" when it contains 0, "not computable" without one (fewer than 2 seeds). The pose-paired
cluster bootstrap interval stands beside it.

Pure (no rclpy): summarize_experiment's results in, a JSON-able dict / markdown / plot out.
"""
from __future__ import annotations

import itertools
import os
import pathlib
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

from act_sim_node.core.provenance import code_revision

from . import stats
from .output_files import refuse_foreign_output, refuse_links, write_figure, write_json, write_text
from .report import TASK_TITLES, ReportError, collect_episodes, signed_points, summarize_experiment

CONDITIONS_FORMAT = "act-conditions/1"
FACTORS = ("implementation", "execution", "selection")
#: File names `write_conditions` writes.
OUTPUT_FILES = ("conditions.json", "conditions.md", "conditions.png")
AGGREGATE = "aggregate"


def _mixed(values) -> Optional[str]:
    distinct = sorted({v for v in values}, key=str)
    if len(distinct) == 1:
        return distinct[0]
    return "mixed (" + " / ".join(str(v) for v in distinct) + ")"


def checkpoint_selection(checkpoint: Optional[str]) -> Optional[str]:
    """The selection a checkpoint path names: its stem ("best", "final", "step_000400"), or
    for a LeRobot `.../<name>/pretrained_model` folder that <name>; None without a path."""
    if not checkpoint:
        return None
    path = pathlib.PurePosixPath(str(checkpoint).rstrip("/"))
    if path.name == "pretrained_model" and path.parent.name:
        return path.parent.name
    return path.name


def checkpoint_implementation(checkpoint: Optional[str], resolve: Callable[[str], pathlib.Path]) -> str:
    """"lerobot" for a folder with LeRobot's config.json and model.safetensors, "ours" for a
    stem with its .safetensors, "none" without a checkpoint, else "unknown" (not found here)."""
    if not checkpoint:
        return "none"
    path = resolve(str(checkpoint))
    if path.is_dir() and (path / "config.json").is_file() and (path / "model.safetensors").is_file():
        return "lerobot"
    if path.with_name(path.name + ".safetensors").is_file():
        return "ours"
    return "unknown"


def experiment_condition(episodes: Sequence[Mapping[str, Any]], compare: Sequence[str],
                         resolve: Callable[[str], pathlib.Path]) -> Dict[str, Optional[str]]:
    """{implementation, execution, selection} of the compared arms' episodes (module doc)."""
    chosen = [e for e in episodes if e["arm"] in compare]
    return {
        "implementation": _mixed(checkpoint_implementation(e.get("checkpoint"), resolve) for e in chosen),
        "execution": _mixed(str(e.get("execution")) for e in chosen),
        "selection": _mixed(checkpoint_selection(e.get("checkpoint")) for e in chosen),
    }


def conclusion(ci: Optional[Sequence[float]]) -> str:
    """"A ahead" / "B ahead" / "not shown" / "not computable" from an interval of A - B."""
    if ci is None:
        return "not computable"
    if ci[0] > 0:
        return "A ahead"
    if ci[1] < 0:
        return "B ahead"
    return "not shown"


def _bootstrap_ci(result: Mapping[str, Any]) -> Optional[List[float]]:
    paired = result.get("paired") or {}
    for row in paired.get("intervals", []):
        if row["method"] == "cluster_bootstrap":
            return row["ci"]
    return None


def _row(result: Mapping[str, Any], condition: Mapping[str, Optional[str]], folder: str) -> Dict[str, Any]:
    a, b = result["compare"]
    diff = result["difference"]
    arms = result["arms"]
    return {
        "task": result["task"], "experiment": result["experiment"], "folder": folder,
        **{k: condition[k] for k in FACTORS},
        "arms": {arm: {"mean": arms[arm]["mean"], "sd": arms[arm]["sd"], "n_seeds": arms[arm]["n_seeds"]}
                 for arm in (a, b)},
        "difference": diff["mean"], "per_seed": diff["per_seed"], "n_seeds": diff["n_seeds"],
        "t_ci": diff["ci"], "bootstrap_ci": _bootstrap_ci(result),
        "conclusion": conclusion(diff["ci"]),
        "episodes": _episode_count(result),
        "provenance": {k: result["provenance"].get(k) for k in
                       ("experiment_hash", "pose_suite", "pose_suite_hash", "code_revisions", "checkpoint_sha256")},
    }


def _episode_count(result: Mapping[str, Any]) -> Dict[str, Optional[int]]:
    """{recorded, grid}: the folder's counted episodes and its grid's size (None without a
    usable experiment.json)."""
    prov = result["provenance"]
    grid = prov.get("grid")
    return {"recorded": prov["n_episodes"], "grid": grid["grid_episodes"] if grid else None}


def _aggregate_rows(rows: Sequence[Dict[str, Any]], per_task_rates, compare, confidence) -> List[Dict[str, Any]]:
    """One equal-weight aggregate row per condition with more than one task (seeds every task
    of the condition has; stats.aggregate_tasks)."""
    out = []
    key = lambda r: tuple(str(r[k]) for k in FACTORS)   # noqa: E731
    for _, group in itertools.groupby(sorted(rows, key=key), key=key):
        group = list(group)
        if len({r["task"] for r in group}) < 2:
            continue
        agg = stats.aggregate_tasks({r["task"]: {"arms": per_task_rates[r["folder"]],
                                                 "difference": r["per_seed"]} for r in group}, confidence)
        diff = agg["difference"]
        if diff is None or not diff["seeds"]:
            continue
        out.append({
            "task": AGGREGATE, "tasks": agg["tasks"], "experiment": None, "folder": None,
            **{k: group[0][k] for k in FACTORS},
            "arms": {arm: {"mean": agg["arms"][arm]["mean"], "sd": agg["arms"][arm]["sd"],
                           "n_seeds": agg["arms"][arm]["n_seeds"]} for arm in compare if arm in agg["arms"]},
            "difference": diff["mean"], "per_seed": diff["per_seed"], "n_seeds": diff["n_seeds"],
            "t_ci": diff["ci"], "bootstrap_ci": None, "conclusion": conclusion(diff["ci"]),
            "episodes": {"recorded": sum(r["episodes"]["recorded"] for r in group),
                         "grid": None if any(r["episodes"]["grid"] is None for r in group)
                         else sum(r["episodes"]["grid"] for r in group)},
        })
    return out


def _mixed_value(value) -> bool:
    return isinstance(value, str) and value.startswith("mixed (")


def conclusion_changes(rows: Sequence[Dict[str, Any]]) -> List[Dict[str, Any]]:
    """Pairs of rows of one task (or the aggregate) that differ in exactly one factor and
    whose conclusions differ, or whose point estimates have opposite signs:
    [{task, factor, from, to, conclusions [a, b], differences [a, b], sign_flip}]."""
    changes = []
    for r1, r2 in itertools.combinations(rows, 2):
        if r1["task"] != r2["task"]:
            continue
        differing = [k for k in FACTORS if r1[k] != r2[k]]
        if len(differing) != 1 or any(_mixed_value(r[differing[0]]) for r in (r1, r2)):
            continue
        sign_flip = (r1["difference"] or 0) * (r2["difference"] or 0) < 0
        if r1["conclusion"] == r2["conclusion"] and not sign_flip:
            continue
        factor = differing[0]
        changes.append({"task": r1["task"], "factor": factor, "from": r1[factor], "to": r2[factor],
                        "fixed": {k: r1[k] for k in FACTORS if k != factor},
                        "conclusions": [r1["conclusion"], r2["conclusion"]],
                        "differences": [r1["difference"], r2["difference"]], "sign_flip": sign_flip})
    return changes


def build_conditions(experiment_dirs: Sequence, compare=None, confidence: float = 0.95,
                     resolve: Optional[Callable[[str], pathlib.Path]] = None,
                     warn: Callable[[str], None] = lambda m: None) -> Dict[str, Any]:
    """The conditions table over experiment folders (each one task, one condition).

    Args:
        resolve: checkpoint path (as recorded) -> local path, to tell LeRobot folders from
            our stems (default: against the repository root, core/experiment.resolve_path).
    Raises:
        ReportError: a folder without finished episodes or without a paired difference, the
            same folder twice, folders comparing different arms, or two folders of one
            task under the same condition.
    """
    if resolve is None:
        from .experiment import resolve_path as resolve
    folders = [pathlib.Path(os.path.normpath(d)) for d in experiment_dirs]
    if len({f.resolve() for f in folders}) != len(folders):
        raise ReportError("the same experiment folder is given twice")
    rows, per_task_rates, compares = [], {}, set()
    for folder in folders:
        episodes = collect_episodes(folder, warn)
        if not episodes:
            raise ReportError(f"{folder}: no finished episodes (episode.json) to compare")
        result = summarize_experiment(folder, episodes, compare, confidence, warn)
        if not result["difference"]:
            raise ReportError(f"{folder}: no paired difference (two arms to compare; pass --compare A B)")
        compares.add(tuple(result["compare"]))
        condition = experiment_condition(episodes, result["compare"], resolve)
        rows.append(_row(result, condition, str(folder)))
        per_task_rates[str(folder)] = {a: {s: c["success_rate"] for s, c in arm["per_seed"].items()}
                                       for a, arm in result["arms"].items()}
    if len(compares) > 1:
        raise ReportError(f"the folders compare different arms ({', '.join(' - '.join(c) for c in sorted(compares))}); "
                          f"pass --compare A B")
    seen: Dict[Tuple, str] = {}
    for r in rows:
        key = (r["task"],) + tuple(str(r[k]) for k in FACTORS)
        if key in seen:
            raise ReportError(f"{r['folder']} and {seen[key]}: the same task and condition "
                              f"({', '.join(f'{k} {r[k]}' for k in FACTORS)}); one table row each")
        seen[key] = r["folder"]
    for task in sorted({r["task"] for r in rows}):
        suites = {str(r["provenance"]["pose_suite_hash"]) for r in rows if r["task"] == task}
        if len(suites) > 1:
            warn(f"{task}: the folders ran different pose suites ({len(suites)} hashes); rows of "
                 f"this task are not on the same poses")
    compare_pair = list(next(iter(compares)))
    rows.sort(key=lambda r: (r["task"],) + tuple(str(r[k]) for k in FACTORS))
    rows += _aggregate_rows(rows, per_task_rates, compare_pair, confidence)
    return {"format": CONDITIONS_FORMAT, "confidence": confidence, "compare": compare_pair,
            "code_revision": code_revision(),
            "folders": [str(f) for f in folders],
            "experiments": [r["experiment"] for r in rows if r["experiment"]],
            "rows": rows, "changes": conclusion_changes(rows)}


# ---------------------------------------------------------------------------- output
def _title(task: str) -> str:
    return "Aggregate (equal task weights)" if task == AGGREGATE else TASK_TITLES.get(task, task)


def _rate(arm: Optional[Mapping[str, Any]]) -> str:
    if not arm or arm["mean"] is None:
        return "-"
    sd = "" if arm["sd"] is None else f" ({100 * arm['sd']:.1f})"
    return f"{100 * arm['mean']:.1f}{sd}"


def _episodes(count: Mapping[str, Optional[int]]) -> str:
    grid = count["grid"]
    if grid is None or grid == count["recorded"]:
        return str(count["recorded"])
    return f"{count['recorded']} of {grid} (incomplete)"


def _interval(ci: Optional[Sequence[float]]) -> str:
    return "-" if ci is None else f"[{signed_points(ci[0])}, {signed_points(ci[1])}]"


def _verdict(text: str, a: str, b: str) -> str:
    return {"A ahead": f"{a} ahead", "B ahead": f"{b} ahead", "not shown": "no difference shown",
            "not computable": "not computable (< 2 seeds)"}[text]


def render_markdown(table: Mapping[str, Any]) -> str:
    a, b = table["compare"]
    conf = round(100 * table["confidence"])
    lines = [f"# {a} vs {b} under each condition", "",
             f"Success rates in percent: mean over training seeds (SD between seeds). Difference = "
             f"{a} minus {b} in points; t over seeds is the primary {conf}% interval "
             f"(docs/statistics.md), the pose-paired two-way cluster bootstrap stands beside it. "
             f"Conclusion: from the primary interval. Aggregate rows weight tasks equally.", "",
             f"| Task | Implementation | Execution | Selection | Episodes | {a} | {b} | Difference | "
             f"t over seeds | pose-paired bootstrap | Conclusion |",
             "|:--|:--|:--|:--|--:|--:|--:|--:|:--|:--|:--|"]
    for r in table["rows"]:
        lines.append(f"| {_title(r['task'])} | {r['implementation']} | {r['execution']} | {r['selection']} | "
                     f"{_episodes(r['episodes'])} | {_rate(r['arms'].get(a))} | {_rate(r['arms'].get(b))} | "
                     f"{signed_points(r['difference'])} | "
                     f"{_interval(r['t_ci'])} | {_interval(r['bootstrap_ci'])} | "
                     f"{_verdict(r['conclusion'], a, b)} |")
    lines += ["", "## What changes with the condition", ""]
    if not table["changes"]:
        comparable = any(sum(r1[k] != r2[k] for k in FACTORS) == 1 and r1["task"] == r2["task"]
                         for r1, r2 in itertools.combinations(table["rows"], 2))
        lines.append("No conclusion and no sign changes between rows that differ in one factor."
                     if comparable else "No two rows of one task differ in exactly one factor: "
                     "nothing to compare.")
    for c in table["changes"]:
        fixed = ", ".join(f"{k} {v}" for k, v in c["fixed"].items())
        what = [f"{_verdict(v, a, b)} ({signed_points(d)})"
                for v, d in zip(c["conclusions"], c["differences"], strict=True)]
        flip = "; the point estimate changes sign" if c["sign_flip"] else ""
        lines.append(f"- {_title(c['task'])}, {fixed}: {c['factor']} {c['from']} -> {what[0]}, "
                     f"{c['factor']} {c['to']} -> {what[1]}{flip}.")
    lines += ["", "Folders: " + ", ".join(f"`{f}`" for f in table["folders"]), ""]
    return "\n".join(lines)


#: A difference of two success rates lies in [-100, +100] points; the plot shows that range.
POINTS_RANGE = 100.0


def clip_interval_points(ci) -> tuple[float, float, bool, bool]:
    """An interval (fractions) -> (low, high) in points clipped to +-POINTS_RANGE, and whether
    each end was cut. A t interval over 2-3 seeds can be far wider than any difference can be;
    drawn to scale it would squeeze every other row to a dot."""
    low, high = 100 * float(ci[0]), 100 * float(ci[1])
    return (max(low, -POINTS_RANGE), min(high, POINTS_RANGE), low < -POINTS_RANGE, high > POINTS_RANGE)


def plot_conditions(table: Mapping[str, Any], path) -> pathlib.Path:
    """conditions.png: one line per row, the difference with its primary (thick) and
    pose-paired bootstrap (thin) intervals, in points, on the possible range -100..+100 (an
    interval reaching past it is cut there and ends in an arrow); 0 marked."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = table["rows"]
    a, b = table["compare"]
    fig, ax = plt.subplots(figsize=(9, 0.45 * len(rows) + 1.8))
    labels = []
    any_cut = False
    for y, r in enumerate(reversed(rows)):
        labels.append(f"{_title(r['task'])}: {r['implementation']}, {r['execution']}, {r['selection']}")
        for ci, dy, style in ((r["bootstrap_ci"], 0.12, {"color": "tab:orange", "lw": 1.5}),
                              (r["t_ci"], 0.0, {"color": "tab:blue", "lw": 4, "solid_capstyle": "butt"})):
            if ci is None:
                continue
            low, high, cut_low, cut_high = clip_interval_points(ci)
            ax.plot([low, high], [y + dy] * 2, **style)
            for cut, x, marker in ((cut_low, low, "<"), (cut_high, high, ">")):
                if cut:
                    any_cut = True
                    ax.plot([x], [y + dy], marker, color=style["color"], ms=7, clip_on=False)
        if r["difference"] is not None:
            ax.plot([100 * r["difference"]], [y], "o", color="black", ms=5)
    ax.axvline(0, color="grey", lw=1, ls="--")
    ax.set_xlim(-POINTS_RANGE - 4, POINTS_RANGE + 4)
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels(labels, fontsize=8)
    ax.set_ylim(-0.6, len(rows) - 0.4)
    ax.set_xlabel(f"{a} minus {b}, success (points)")
    conf = round(100 * table["confidence"])
    cut_note = "\nan arrow at +-100: the interval goes on past the possible range" if any_cut else ""
    ax.set_title(f"{conf}% intervals: t over seeds (blue, primary), pose-paired bootstrap (orange)"
                 f"{cut_note}", fontsize=9)
    fig.tight_layout()
    try:
        return write_figure(fig, path)
    finally:
        plt.close(fig)


def check_output_folder(table: Mapping[str, Any], out_dir, force: bool = False) -> None:
    """Refuse (OutputError, a ValueError) to overwrite a conditions table of other folders in `out_dir`."""
    if not force:
        refuse_foreign_output(out_dir, OUTPUT_FILES, lambda old: old["folders"], list(table["folders"]),
                              "a conditions table", lambda folders: ", ".join(map(str, folders)))


def write_conditions(table: Mapping[str, Any], out_dir) -> Tuple[pathlib.Path, ...]:
    """conditions.json, conditions.md and conditions.png in `out_dir` (created), each replaced
    atomically and none through a symbolic link (core/output_files.py)."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    refuse_links([out / name for name in OUTPUT_FILES])   # before any of them changes
    json_path = write_json(out / OUTPUT_FILES[0], table, indent=2)
    md_path = write_text(out / OUTPUT_FILES[1], render_markdown(table))
    return json_path, md_path, plot_conditions(table, out / OUTPUT_FILES[2])
