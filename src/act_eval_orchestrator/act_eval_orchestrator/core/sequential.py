"""Sequential paired test for `act-eval run --stop-when-decided` (pure: outcomes in, decision out).

The run records the pose suite in rounds (every arm x seed on the next `round_poses` poses, in
suite order) and, after each round, recomputes this test from the recorded bags. It stops as
soon as the test decides, or the remaining poses can no longer make it decide, or the suite
is exhausted. docs/statistics.md says why this test and what it conditions on.

The unit is the pose. With the compared arms A and B and the seeds S both have, pose p gives
    D_p = (1/|S|) sum_{s in S} (yA_sp - yB_sp)  in [-1, 1]   (y: success, 0/1),
the pose's paired difference averaged over seeds with equal weights (its mean over the pose
distribution is the report's estimand: the mean over seeds of the per-seed rate difference).
Poses of a suite are independent draws, so D_1, D_2, ... are independent; the null is
    H0: E[D_p] = 0   (the recorded checkpoints, averaged over seeds, succeed equally often),
conditional on the trained checkpoints (a new training seed is not covered).

Test by betting (two-sided): two bettors start with wealth 1; before pose i they stake the
fractions lambda_i^+ on "D > 0" and lambda_i^- on "D < 0", chosen from poses 1..i-1 only
(predictable plug-in, approximately growth-optimal: lambda ~ E[D] / E[D^2]):
    raw_i = S_{i-1} / (q0 + Q_{i-1}),  S = sum of earlier D,  Q = sum of earlier D^2,
    lambda_i^+ = clip(raw_i, 0, c),  lambda_i^- = clip(-raw_i, 0, c),
    K_n^+ = prod_{i<=n} (1 + lambda_i^+ D_i),  K_n^- = prod_{i<=n} (1 - lambda_i^- D_i),
    E_n = (K_n^+ + K_n^-) / 2.
Under H0 each K is a nonnegative martingale with mean 1 (each factor has conditional mean
1), so E_n is one too, and Ville's inequality gives P(sup_n E_n >= 1/alpha) <= alpha: the
test may be looked at after every pose, and stopped whenever, without inflating its error.
It rejects at the first pose n with E_n >= 1/alpha; the direction is the bettor that won
(K^+ >= K^-: A better), wrong with probability <= alpha too (K^+ alone is a supermartingale
when E[D] <= 0). Futility: a bettor's wealth at most multiplies by (1 + c) per pose, so if
E_N (1 + c)^(poses left) < 1/alpha the test cannot reject any more and the run stops.
"""
from __future__ import annotations

import math
import os
import pathlib
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from act_sim_node.core import safe_files

from .output_files import write_json

RECORD_FILE = "sequential.json"
RECORD_FORMAT = "act-sequential/1"
METHOD = "betting e-process on pose-level paired differences (two-sided, Ville's inequality)"
DEFAULT_ALPHA = 0.05
DEFAULT_ROUND_POSES = 10
BET_CAP = 0.75              # c: largest fraction of wealth staked on one pose (< 1: no ruin at D = -+1)
PRIOR_SECOND_MOMENT = 1.0   # q0: one pseudo-pose with D^2 = 1 keeps the first bets small

Outcomes = Mapping[int, Mapping[int, bool]]   # {seed: {pose_index: success}}


def betting_e_process(differences, cap: float = BET_CAP,
                      prior_second_moment: float = PRIOR_SECOND_MOMENT) -> Dict[str, np.ndarray]:
    """The two bettors' wealth after every pose (see the module docstring).

    Args:
        differences: (..., n) pose-level paired differences D in [-1, 1], in pose order
            (leading axes: independent experiments, for simulation).
        cap: c in (0, 1), the largest stake.
        prior_second_moment: q0 > 0.
    Returns:
        {lambda_plus, lambda_minus, e_plus, e_minus, e_value}: arrays of the input's shape;
        e_value[..., k] = (K^+ + K^-) / 2 after pose k + 1.
    Raises:
        ValueError: a difference outside [-1, 1] or not finite, cap outside (0, 1), q0 <= 0.
    """
    d = np.asarray(differences, dtype=np.float64)
    if not 0.0 < cap < 1.0:
        raise ValueError(f"bet cap must be in (0, 1), got {cap}")
    if not prior_second_moment > 0.0:
        raise ValueError(f"prior second moment must be > 0, got {prior_second_moment}")
    if d.size and (not np.all(np.isfinite(d)) or np.any(np.abs(d) > 1.0)):
        raise ValueError("pose differences must be finite and in [-1, 1]")
    s_prev = np.cumsum(d, axis=-1) - d            # sum of D over earlier poses
    q_prev = np.cumsum(d * d, axis=-1) - d * d    # sum of D^2 over earlier poses
    raw = s_prev / (prior_second_moment + q_prev)
    lam_plus = np.clip(raw, 0.0, cap)
    lam_minus = np.clip(-raw, 0.0, cap)
    e_plus = np.exp(np.cumsum(np.log1p(lam_plus * d), axis=-1))
    e_minus = np.exp(np.cumsum(np.log1p(-lam_minus * d), axis=-1))
    return {"lambda_plus": lam_plus, "lambda_minus": lam_minus, "e_plus": e_plus,
            "e_minus": e_minus, "e_value": 0.5 * (e_plus + e_minus)}


def pose_level_differences(outcomes_a: Outcomes, outcomes_b: Outcomes, seeds: Sequence[int],
                           pose_order: Sequence[int]) -> Dict[str, Any]:
    """D_p for the leading poses of `pose_order` that both arms ran under every seed.

    Args:
        outcomes_a, outcomes_b: {seed: {pose_index: success}} of arm A and arm B.
        seeds: the seeds the test averages over (recorded with the run).
        pose_order: the suite's poses in the order the run records them.
    Returns:
        {poses [pose indices of the complete prefix], differences (n,) float64,
        next_pose (first pose not complete, None when all are)}. The prefix stops at the
        first pose some (arm, seed) has not run: later poses are not used.
    Raises:
        ValueError: no seeds.
    """
    if not seeds:
        raise ValueError("the sequential test needs at least one seed both arms have")
    poses, diffs = [], []
    next_pose = None
    for pose in pose_order:
        pairs = []
        for seed in seeds:
            a, b = outcomes_a.get(seed, {}), outcomes_b.get(seed, {})
            if pose not in a or pose not in b:
                break
            pairs.append(float(bool(a[pose])) - float(bool(b[pose])))
        if len(pairs) < len(seeds):
            next_pose = pose
            break
        poses.append(int(pose))
        diffs.append(sum(pairs) / len(seeds))
    return {"poses": poses, "differences": np.array(diffs, dtype=np.float64),
            "next_pose": next_pose}


def decide_in_rounds(differences, n_suite_poses: int, round_poses: int,
                     alpha: float = DEFAULT_ALPHA, cap: float = BET_CAP,
                     prior_second_moment: float = PRIOR_SECOND_MOMENT) -> Dict[str, Any]:
    """Look at the e-process after each complete round and say whether the run stops.

    Args:
        differences: (n,) D of the complete prefix of poses (n <= n_suite_poses).
        n_suite_poses: poses in the whole suite (the last round may be shorter).
        round_poses: poses per round, >= 1.
        alpha: in (0, 1); the threshold is 1 / alpha.
    Returns:
        status: "decided" (E reached 1/alpha by the end of a round), "futile" (cannot reach
        it on the poses left), "exhausted" (suite done, undecided) or "continue" (run the
        next round); rounds_done, total_rounds, poses_used (poses of the rounds looked at),
        decided_at_pose (1-based count of poses when E first reached 1/alpha, or None),
        e_value (E at the stop, or after the last complete round), e_max (its maximum so
        far), e_plus, e_minus (the bettors' wealth at that point), direction ("A" / "B" /
        None), threshold, rounds [{round, poses, e_value, e_max, mean_difference}].
    """
    d = np.asarray(differences, dtype=np.float64).ravel()
    if isinstance(round_poses, bool) or int(round_poses) != round_poses or round_poses < 1:
        raise ValueError(f"round size must be a positive number of poses, got {round_poses!r}")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    if n_suite_poses < 1 or d.size > n_suite_poses:
        raise ValueError(f"{d.size} pose differences for a suite of {n_suite_poses} poses")
    threshold = 1.0 / alpha
    total_rounds = math.ceil(n_suite_poses / round_poses)
    proc = betting_e_process(d, cap, prior_second_moment)
    e = proc["e_value"]
    out: Dict[str, Any] = {"status": "continue", "rounds_done": 0, "total_rounds": total_rounds,
                           "poses_used": 0, "decided_at_pose": None, "e_value": 1.0,
                           "e_max": 1.0, "e_plus": 1.0, "e_minus": 1.0, "direction": None,
                           "threshold": threshold, "rounds": []}
    for r in range(1, total_rounds + 1):
        end = min(r * round_poses, n_suite_poses)
        if d.size < end:
            break   # this round is not complete yet
        crossed = np.nonzero(e[:end] >= threshold)[0]
        at = int(crossed[0]) if crossed.size else end - 1
        out.update(rounds_done=r, poses_used=end, e_value=float(e[at]),
                   e_max=float(e[:end].max()), e_plus=float(proc["e_plus"][at]),
                   e_minus=float(proc["e_minus"][at]))
        out["rounds"].append({"round": r, "poses": end, "e_value": float(e[end - 1]),
                              "e_max": out["e_max"], "mean_difference": float(d[:end].mean())})
        if crossed.size:
            out.update(status="decided", decided_at_pose=at + 1,
                       direction="A" if out["e_plus"] >= out["e_minus"] else "B")
            return out
        if end == n_suite_poses:
            out["status"] = "exhausted"
            return out
        if float(e[end - 1]) * (1.0 + cap) ** (n_suite_poses - end) < threshold:
            out["status"] = "futile"
            return out
    return out


def sequential_test(outcomes_a: Outcomes, outcomes_b: Outcomes, settings: Mapping[str, Any]
                    ) -> Dict[str, Any]:
    """The run's stopping decision from recorded outcomes and its recorded settings.

    Args:
        outcomes_a, outcomes_b: {seed: {pose_index: success}} of compare[0] and compare[1].
        settings: a sequential record (`make_record`): compare, seeds, pose_order,
            round_poses, alpha, bet_cap, prior_second_moment.
    Returns:
        `decide_in_rounds`'s dict plus method, compare, seeds, alpha, round_poses, bet_cap,
        prior_second_moment, n_suite_poses, winner (arm name or None), stopped_early (the
        run stopped before the suite was exhausted), next_pose (first pose still to run),
        mean_difference (mean D over poses_used, None without poses) and reason (a sentence).
    """
    seeds = [int(s) for s in settings["seeds"]]
    order = [int(p) for p in settings["pose_order"]]
    prefix = pose_level_differences(outcomes_a, outcomes_b, seeds, order)
    out = decide_in_rounds(prefix["differences"], len(order), int(settings["round_poses"]),
                           float(settings["alpha"]), float(settings["bet_cap"]),
                           float(settings["prior_second_moment"]))
    a, b = settings["compare"]
    used = prefix["differences"][:out["poses_used"]]
    out.update(method=METHOD, compare=[a, b], seeds=seeds, alpha=float(settings["alpha"]),
               round_poses=int(settings["round_poses"]), bet_cap=float(settings["bet_cap"]),
               prior_second_moment=float(settings["prior_second_moment"]),
               n_suite_poses=len(order), next_pose=prefix["next_pose"],
               mean_difference=float(used.mean()) if used.size else None,
               winner={"A": a, "B": b}.get(out["direction"]),
               stopped_early=out["status"] in ("decided", "futile")
               and out["poses_used"] < len(order),
               discordant_poses=int(np.count_nonzero(used)))
    out["reason"] = _reason(out)
    return out


def _reason(t: Mapping[str, Any]) -> str:
    a, b = t["compare"]
    thr, e = t["threshold"], t["e_value"]
    where = f"after {t['poses_used']} of {t['n_suite_poses']} poses (round {t['rounds_done']} " \
            f"of {t['total_rounds']}, {len(t['seeds'])} seed(s) per pose)"
    if t["status"] == "decided":
        loser = b if t["winner"] == a else a
        return (f"decided {where}: the e-value reached {e:.3g} >= 1/alpha = {thr:g} at pose "
                f"{t['decided_at_pose']}: {t['winner']} succeeds more often than {loser} "
                f"(these checkpoints, averaged over seeds)")
    if t["status"] == "futile":
        return (f"stopped for futility {where}: the e-value is {e:.3g}; even winning every bet "
                f"on the {t['n_suite_poses'] - t['poses_used']} poses left at the cap "
                f"{t['bet_cap']} could not reach 1/alpha = {thr:g}: undecided")
    if t["status"] == "exhausted":
        return (f"suite exhausted {where}: the e-value is {e:.3g} (max {t['e_max']:.3g}) < "
                f"1/alpha = {thr:g}: no difference shown at level {t['alpha']:g}")
    return (f"still running {where}: e-value {e:.3g} < 1/alpha = {thr:g}; next pose "
            f"{t['next_pose']}")


# ------------------------------------------------------------------------- the record
def make_record(compare: Sequence[str], seeds: Sequence[int], pose_order: Sequence[int],
                round_poses: int = DEFAULT_ROUND_POSES, alpha: float = DEFAULT_ALPHA,
                cap: float = BET_CAP, prior_second_moment: float = PRIOR_SECOND_MOMENT
                ) -> Dict[str, Any]:
    """bags/<experiment>/sequential.json: the settings the decision is recomputed with."""
    if isinstance(round_poses, bool) or int(round_poses) != round_poses or round_poses < 1:
        raise ValueError(f"--round-poses must be a positive integer, got {round_poses!r}")
    if not 0.0 < float(alpha) < 1.0:
        raise ValueError(f"--alpha must be in (0, 1), got {alpha}")
    if not seeds:
        raise ValueError("--stop-when-decided: the compared arms share no selected seed")
    return {"format": RECORD_FORMAT, "method": METHOD, "compare": list(compare),
            "seeds": sorted(int(s) for s in seeds), "pose_order": [int(p) for p in pose_order],
            "round_poses": int(round_poses), "alpha": float(alpha), "bet_cap": float(cap),
            "prior_second_moment": float(prior_second_moment)}


def _non_negative_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def record_shape_problem(record: Mapping[str, Any]) -> Optional[str]:
    """Why `record` (sequential.json's parsed JSON) is not a well-formed record of this
    format, None when it is: every key of `make_record` present with its type and bounds
    (compare two distinct arm names, seeds and pose_order non-empty lists of distinct
    non-negative integers, round_poses a positive integer, alpha and bet_cap in (0, 1),
    prior_second_moment finite and > 0) and no other key."""
    keys = {"format", "method", "compare", "seeds", "pose_order", "round_poses", "alpha", "bet_cap",
            "prior_second_moment"}
    if set(record) != keys:
        missing, extra = sorted(keys - set(record)), sorted(set(record) - keys)
        return "keys " + "; ".join(filter(None, [missing and f"missing {', '.join(missing)}",
                                                 extra and f"unknown {', '.join(extra)}"]))
    compare = record["compare"]
    if not (isinstance(compare, list) and len(compare) == 2 and all(isinstance(a, str) for a in compare)
            and compare[0] != compare[1]):
        return f"compare must name two different arms, got {compare!r:.80}"
    for key in ("seeds", "pose_order"):
        values = record[key]
        if not (isinstance(values, list) and values and all(_non_negative_int(v) for v in values)):
            return f"{key} must be a non-empty list of non-negative integers, got {values!r:.80}"
        if len(set(values)) != len(values):
            repeated = sorted({v for v in values if values.count(v) > 1})
            return f"{key} names {', '.join(map(str, repeated))} more than once"
    if not (_non_negative_int(record["round_poses"]) and record["round_poses"] >= 1):
        return f"round_poses must be a positive integer, got {record['round_poses']!r:.40}"
    for key in ("alpha", "bet_cap"):
        if not (_number(record[key]) and 0.0 < record[key] < 1.0):
            return f"{key} must be a number in (0, 1), got {record[key]!r:.40}"
    if not (_number(record["prior_second_moment"]) and record["prior_second_moment"] > 0.0):
        return f"prior_second_moment must be a finite number > 0, got {record['prior_second_moment']!r:.40}"
    if record["method"] != METHOD:
        return f"method {record['method']!r:.80} is not this harness's"
    return None


def read_record(folder) -> Optional[Dict[str, Any]]:
    """The sequential record of an experiment folder; None if it has none.
    Raises ValueError (one line) for an unreadable or malformed one (`record_shape_problem`);
    a symbolic link there is refused unread."""
    path = pathlib.Path(folder) / RECORD_FILE
    if not os.path.lexists(path):
        return None
    if path.is_symlink() or not path.is_file():
        raise ValueError(f"{path}: unreadable sequential record (not a regular file)")
    try:
        record = safe_files.read_json(path, ValueError, follow_symlinks=False)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"{path}: unreadable sequential record ({' '.join(str(exc).split())})") from None
    if not isinstance(record, dict) or record.get("format") != RECORD_FORMAT:
        raise ValueError(f"{path}: not a sequential record of format {RECORD_FORMAT}")
    problem = record_shape_problem(record)
    if problem:
        raise ValueError(f"{path}: malformed sequential record ({problem})")
    return dict(record, alpha=float(record["alpha"]), bet_cap=float(record["bet_cap"]),
                prior_second_moment=float(record["prior_second_moment"]))


def record_disagreements(record: Mapping[str, Any], compare: Sequence[str], shared_seeds: Sequence[int],
                         pose_order: Sequence[int], recorded_poses=()) -> List[str]:
    """Why a well-formed `record` is not one `act-eval run --stop-when-decided` wrote for this
    experiment (empty when it is).

    Args:
        compare: the experiment's compared arms.
        shared_seeds: the seeds both compared arms have (a run with --seed records a subset).
        pose_order: the experiment's poses in the order a run records them.
        recorded_poses: the pose indices of the compared arms' counted bags: all must be in
            the record's pose order.
    Returns: one sentence per disagreement (compare, seeds, pose order, bet cap, prior).
    """
    out = []
    if list(record["compare"]) != list(compare):
        out.append(f"compare {record['compare']} is not the experiment's {list(compare)}")
    extra = sorted(set(record["seeds"]) - set(shared_seeds))
    if extra:
        out.append(f"seeds {extra} are not seeds of both compared arms")
    if list(record["pose_order"]) != list(pose_order):
        out.append(f"pose_order is not the experiment's pose order ({len(record['pose_order'])} poses "
                   f"recorded, the experiment runs {len(pose_order)})")
    outside = sorted(set(recorded_poses) - set(record["pose_order"]))
    if outside:
        out.append(f"bags of poses {outside[:10]} are not in its pose_order")
    if float(record["bet_cap"]) != BET_CAP or float(record["prior_second_moment"]) != PRIOR_SECOND_MOMENT:
        out.append(f"bet_cap {record['bet_cap']:g} / prior {record['prior_second_moment']:g} are not the "
                   f"harness's {BET_CAP:g} / {PRIOR_SECOND_MOMENT:g} (a run never records others)")
    return out


def required_poses(test: Mapping[str, Any], record: Mapping[str, Any]) -> List[int]:
    """The poses an experiment stopped by the test must hold (every arm x seed): the whole
    pose order, or after a stop (decided / futile) only the poses the test used."""
    if test["status"] in ("decided", "futile"):
        return list(record["pose_order"][:test["poses_used"]])
    return list(record["pose_order"])


def write_record(folder, record: Dict[str, Any]) -> pathlib.Path:
    """Write `record` as folder/sequential.json, or check it equals the one there: a run
    resumed with another round size, alpha, seeds or pose order would not be the same test
    (ValueError naming the difference)."""
    path = pathlib.Path(folder) / RECORD_FILE
    old = read_record(folder)
    if old is not None:
        changed = [k for k in record if old.get(k) != record[k]]
        if changed:
            raise ValueError(f"{path} was recorded with other settings ("
                             + ", ".join(f"{k} {old.get(k)!r} not {record[k]!r}"
                                         for k in changed if k != 'pose_order')
                             + (", another pose order" if "pose_order" in changed else "")
                             + "); resume with the recorded ones or use another --bags folder")
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_json(path, record, indent=1, sort_keys=True)


def sequential_markdown(task_title: str, t: Mapping[str, Any]) -> List[str]:
    """results.md lines of one task's sequential block."""
    a, b = t["compare"]
    head = ("stopped early" if t["stopped_early"] else
            "ran the whole suite" if t["status"] in ("decided", "exhausted") else "in progress")
    lines = ["", f"## Sequential evaluation ({task_title}): {head}", "",
             f"`--stop-when-decided`: {t['method']}; {a} minus {b}, null: these checkpoints "
             f"succeed equally often averaged over seeds {t['seeds']}; alpha {t['alpha']:g}, "
             f"rounds of {t['round_poses']} poses, bet cap {t['bet_cap']:g}, prior q0 "
             f"{t['prior_second_moment']:g} (docs/statistics.md).", "",
             f"**{t['reason'][0].upper() + t['reason'][1:]}.**", "",
             "| Round | Poses | E-value at round end | Max so far | Mean D (points) |",
             "|--:|--:|--:|--:|--:|"]
    for r in t["rounds"]:
        lines.append(f"| {r['round']} | {r['poses']} | {r['e_value']:.3g} | {r['e_max']:.3g} | "
                     f"{100 * r['mean_difference']:+.1f} |")
    lines.append("")
    lines.append(f"Episodes used by the test: {t['poses_used']} poses x {len(t['seeds'])} "
                 f"seed(s) x 2 arms = {2 * t['poses_used'] * len(t['seeds'])}; poses with a "
                 f"non-zero difference: {t['discordant_poses']}. The decision conditions on the "
                 f"trained checkpoints; the claim about the recipes stays with the t interval "
                 f"over seeds above.")
    return lines


def test_from_outcomes(outcomes: Iterable[Tuple[str, int, int, bool]], record: Mapping[str, Any]
                       ) -> Dict[str, Any]:
    """`sequential_test` on recorded outcomes, (arm, seed, pose_index, success) per counted bag,
    with the recorded settings: the decision is always recomputed from what the bags hold, so a
    resumed run, the report and the audit take the same decision."""
    a, b = record["compare"]
    by_arm: Dict[str, Dict[int, Dict[int, bool]]] = {a: {}, b: {}}
    for arm, seed, pose, success in outcomes:
        if arm in by_arm:
            by_arm[arm].setdefault(int(seed), {})[int(pose)] = bool(success)
    return sequential_test(by_arm[a], by_arm[b], record)


def test_from_episodes(episodes: Sequence[Mapping[str, Any]], record: Mapping[str, Any]
                       ) -> Dict[str, Any]:
    """`test_from_outcomes` of scored episodes (dicts as `report.collect_episodes` returns them:
    arm, seed, pose_index, score.success)."""
    return test_from_outcomes(((e["arm"], e["seed"], e["pose_index"], e["score"]["success"])
                               for e in episodes), record)
