"""The report's per-episode statistics: per-cell intervals and the pose-paired comparison.

Pure: scored episodes in (dicts as `report.collect_episodes` returns them, grouped into
cells {arm: {seed: [episode]}}), dicts and markdown lines out. report.py calls
`episode_statistics` per task and the two `*_markdown` functions; docs/statistics.md says
what each number means and which interval is primary (fixed before any result was seen).
"""
from __future__ import annotations

from typing import Any, Dict, List, Mapping, Optional, Sequence

from . import paired, stats
from .scoring import N_STAGES

PRIMARY = "t_over_seeds"
PRIMARY_REASON = ("the claim is about the arms' training recipes, so training seeds are the "
                  "unit of replication; with 3 seeds only the t interval keeps its nominal "
                  "coverage when the effect varies between seeds (docs/statistics.md)")
INTERVAL_TITLES = {
    "t_over_seeds": "t over seeds",
    "cluster_bootstrap": "two-way cluster bootstrap (seeds, then poses)",
    "gee_seeds_fixed": "GEE, seeds fixed (pose pairs as clusters)",
}


def cell_intervals(cells: Mapping[str, Mapping[int, Sequence[Dict[str, Any]]]],
                   confidence: float = 0.95) -> Dict[str, Dict[int, Dict[str, Any]]]:
    """{arm: {seed: {success: `stats.proportion_summary`, stages: [summary] * 4}}} for every
    (arm, seed) cell, from each episode's `score` (success, stages_reached)."""
    out: Dict[str, Dict[int, Dict[str, Any]]] = {}
    for arm in sorted(cells):
        out[arm] = {}
        for seed in sorted(cells[arm]):
            scores = [e["score"] for e in cells[arm][seed]]
            out[arm][seed] = {
                "success": stats.proportion_summary([s["success"] for s in scores], confidence),
                "stages": [stats.proportion_summary([s["stages_reached"][k] for s in scores],
                                                    confidence) for k in range(N_STAGES)],
            }
    return out


def _outcomes(by_seed: Mapping[int, Sequence[Dict[str, Any]]]) -> Dict[int, Dict[int, bool]]:
    return {int(seed): {int(e["pose_index"]): bool(e["score"]["success"]) for e in eps}
            for seed, eps in by_seed.items()}


def paired_block(cells: Mapping[str, Mapping[int, Sequence[Dict[str, Any]]]],
                 compare: Optional[Sequence[str]], difference: Optional[Dict[str, Any]],
                 confidence: float = 0.95) -> Optional[Dict[str, Any]]:
    """`paired.compare_paired` of compare[0] minus compare[1], plus `intervals`: one entry per
    method {method, title, estimate, ci, random (what it treats as random), primary} with the
    existing t-over-seeds row (from `difference`, `stats.summarize_differences`) first, and
    `primary` (the method name) and `primary_reason`. None without two compared arms."""
    if not compare or len(compare) != 2 or any(a not in cells for a in compare):
        return None
    block = paired.compare_paired(_outcomes(cells[compare[0]]), _outcomes(cells[compare[1]]),
                                  confidence)
    block["compare"] = list(compare)
    t_ci = difference["ci"] if difference else None
    boot = block["cluster_bootstrap"]
    gee = block["gee"]
    block["intervals"] = [
        {"method": "t_over_seeds", "estimate": difference["mean"] if difference else None,
         "ci": t_ci, "random": "seeds"},
        {"method": "cluster_bootstrap", "estimate": block["mean"], "ci": boot["ci"],
         "random": "seeds and poses"},
        {"method": "gee_seeds_fixed", "estimate": gee["estimate"], "ci": gee["ci"],
         "random": "poses"},
    ]
    for row in block["intervals"]:
        row["title"] = INTERVAL_TITLES[row["method"]]
        row["primary"] = row["method"] == PRIMARY
    if t_ci is None:
        block["notes"].append("t over seeds needs >= 2 seeds")
    elif any(t["unpaired_a"] or t["unpaired_b"] for t in block["per_seed"].values()):
        block["notes"].append("t over seeds uses every episode of its cells: with poses run by "
                              "one arm only it compares different poses")
    block["primary"], block["primary_reason"] = PRIMARY, PRIMARY_REASON
    return block


def episode_statistics(cells, compare, difference, confidence: float = 0.95) -> Dict[str, Any]:
    """The two new per-task keys of results.json: cell_intervals and paired (or None)."""
    return {"cell_intervals": cell_intervals(cells, confidence),
            "paired": paired_block(cells, compare, difference, confidence)}


def format_points(value: Optional[float], signed: bool = True) -> str:
    """A fraction as percentage points with one decimal ("+7.3", or "83.3" unsigned); "-" for
    None. A value that rounds to zero prints as "+0.0", never "-0.0"."""
    if value is None:
        return "-"
    points = round(100 * value, 1) + 0.0        # + 0.0 turns -0.0 into 0.0
    return f"{points:+.1f}" if signed else f"{points:.1f}"


def _ci(ci: Optional[Sequence[float]], signed: bool = True) -> str:
    if ci is None:
        return "-"
    if signed:
        return f"[{format_points(ci[0])}, {format_points(ci[1])}]"
    return f"[{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def _p(value: Optional[float]) -> str:
    return "-" if value is None else (f"{value:.3g}" if value >= 0.001 else f"{value:.1e}")


def paired_markdown(tasks: Mapping[str, Dict[str, Any]], titles: Mapping[str, str],
                    confidence: float = 0.95) -> List[str]:
    """results.md lines for the pose-paired comparison of every task that has one."""
    blocks = [(titles.get(t, t), r.get("paired")) for t, r in tasks.items() if r.get("paired")]
    if not blocks:
        return []
    a, b = blocks[0][1]["compare"]
    conf = round(100 * confidence)
    lines = ["", f"## Paired by pose: {a} minus {b} (both arms ran each pose under each seed)",
             "", "Pairs: (seed, pose) episodes both arms ran. A only / B only: discordant pairs "
             "(that arm succeeded, the other failed); McNemar: exact two-sided p.", "",
             "| Task | Seed | Pairs | Both | A only | B only | Neither | Difference | McNemar p |",
             "|:--|--:|--:|--:|--:|--:|--:|--:|--:|"]
    for title, block in blocks:
        for seed, t in block["per_seed"].items():
            lines.append(f"| {title} | {seed} | {t['shared_poses']} | {t['both']} | "
                         f"{t['a_only']} | {t['b_only']} | {t['neither']} | "
                         f"{format_points(t['difference'])} | {_p(t['mcnemar_p'])} |")
        lines.append(f"| {title} | all | {block['n_pairs']} | "
                     f"{sum(t['both'] for t in block['per_seed'].values())} | "
                     f"{block['a_only']} | {block['b_only']} | "
                     f"{sum(t['neither'] for t in block['per_seed'].values())} | "
                     f"{format_points(block['mean'])} | {_p(block['pooled_mcnemar_p'])} (pooled) |")
    lines += ["", f"Mean difference, percentage points, {conf}% intervals. **Primary: "
              f"{INTERVAL_TITLES[PRIMARY]}**: {PRIMARY_REASON}.", "",
              "| Task | Interval | Estimate | CI | Treats as random |", "|:--|:--|--:|--:|:--|"]
    for title, block in blocks:
        for row in block["intervals"]:
            name = row["title"] + (" (primary)" if row["primary"] else "")
            if row["method"] == "cluster_bootstrap":
                boot = block["cluster_bootstrap"]
                name += f", {boot['n_resamples']} resamples, rng seed {boot['rng_seed']}"
            lines.append(f"| {title} | {name} | {format_points(row['estimate'])} | {_ci(row['ci'])} | "
                         f"{row['random']} |")
    notes = [(title, n) for title, block in blocks for n in block["notes"]]
    if notes:
        lines += [""] + [f"- {title}: not computed or not paired: {n}" for title, n in notes]
    return lines


def cell_intervals_markdown(tasks: Mapping[str, Dict[str, Any]], titles: Mapping[str, str],
                            confidence: float = 0.95) -> List[str]:
    """results.md lines: every (arm, seed) rate with its Wilson and Clopper-Pearson
    intervals, and the Wilson interval of each stage's reach rate."""
    conf = round(100 * confidence)
    lines = ["", f"## Per cell {conf}% intervals (success %: Wilson, Clopper-Pearson; "
                 f"stages 1-4 reached %: Wilson)", "",
             "| Task | Arm | Seed | Successes | Success | Wilson | Clopper-Pearson | Stage 1 | "
             "Stage 2 | Stage 3 | Stage 4 |", "|:--|:--|--:|--:|--:|--:|--:|--:|--:|--:|--:|"]
    for task, r in tasks.items():
        for arm, by_seed in (r.get("cell_intervals") or {}).items():
            for seed, cell in by_seed.items():
                s = cell["success"]
                stages = " | ".join(f"{100 * g['rate']:.0f} {_ci(g['wilson'], False)}"
                                    for g in cell["stages"])
                lines.append(f"| {titles.get(task, task)} | {arm} | {seed} | {s['successes']}/"
                             f"{s['n']} | {100 * s['rate']:.1f} | {_ci(s['wilson'], False)} | "
                             f"{_ci(s['clopper_pearson'], False)} | {stages} |")
    return lines
