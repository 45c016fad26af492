"""core/sequential.py against cases with known answers: hand-computed wealth, the exact mean
of the e-process under the null (all sequences enumerated), the rounds' stopping rule and the
record that a resumed run must match."""
import itertools
import json

import numpy as np
import pytest

from act_eval_orchestrator.core import sequential as sq


def test_wealth_on_all_wins_matches_hand_computation():
    # D = 1 every pose: lambda_i = min(0.75, (i-1) / (1 + (i-1))) = 0, 1/2, 2/3, 3/4, 3/4, ...
    out = sq.betting_e_process([1.0] * 8)
    np.testing.assert_allclose(out["lambda_plus"], [0, 0.5, 2 / 3, 0.75, 0.75, 0.75, 0.75, 0.75])
    assert np.all(out["lambda_minus"] == 0) and np.all(out["e_minus"] == 1)
    k = np.cumprod([1, 1.5, 5 / 3, 1.75, 1.75, 1.75, 1.75, 1.75])
    np.testing.assert_allclose(out["e_plus"], k)
    np.testing.assert_allclose(out["e_value"], (k + 1) / 2)
    assert out["e_value"][6] < 20 <= out["e_value"][7]     # 12.22 at pose 7, 21.02 at pose 8


def test_mirror_sequence_gives_the_mirror_bettor():
    d = np.array([0.0, 1 / 3, -1.0, 2 / 3, 1.0, 0.0, -1 / 3])
    plus, minus = sq.betting_e_process(d), sq.betting_e_process(-d)
    np.testing.assert_allclose(plus["e_plus"], minus["e_minus"])
    np.testing.assert_allclose(plus["e_value"], minus["e_value"])


def test_the_e_process_has_mean_one_under_the_null_exactly():
    """Every sequence of 5 poses with D in {-1, -1/3, 0, 1/3, 1} (a symmetric law: mean 0):
    the probability-weighted mean of E_n is 1 for every n (a martingale), not just <= 1."""
    values = np.array([-1.0, -1 / 3, 0.0, 1 / 3, 1.0])
    probs = np.array([0.05, 0.15, 0.6, 0.15, 0.05])
    seqs = np.array(list(itertools.product(range(5), repeat=5)))      # (3125, 5)
    weights = probs[seqs].prod(axis=1)
    e = sq.betting_e_process(values[seqs])
    for key in ("e_plus", "e_minus", "e_value"):
        np.testing.assert_allclose(weights @ e[key], np.ones(5), atol=1e-12)
    # an asymmetric law with mean 0 too: D in {-1, +1/2} with probabilities 1/3, 2/3
    values, probs = np.array([-1.0, 0.5]), np.array([1 / 3, 2 / 3])
    seqs = np.array(list(itertools.product(range(2), repeat=8)))
    e = sq.betting_e_process(values[seqs])
    np.testing.assert_allclose(probs[seqs].prod(axis=1) @ e["e_value"], np.ones(8), atol=1e-12)


def test_rejection_rate_under_repeated_looks_stays_below_alpha():
    """4000 simulated null runs of 200 poses (3 seeds, 80% success, arms independent), looked
    at after every pose: Ville's bound 5%. A bet that peeked at the current pose would not
    stay below it (checked: the same data with lambda from the current D rejects far more)."""
    rng = np.random.default_rng(7)
    y = rng.random((2, 4000, 3, 200)) < 0.8
    d = (y[0].astype(float) - y[1].astype(float)).mean(axis=1)          # (4000, 200)
    e = sq.betting_e_process(d)["e_value"]
    rate = float((e.max(axis=1) >= 20).mean())
    assert rate <= 0.05, rate
    cheat = np.exp(np.cumsum(np.log1p(0.75 * np.abs(d)), axis=1))       # knows the sign
    assert float((cheat.max(axis=1) >= 20).mean()) > 0.5


def test_decide_in_rounds_stops_at_the_round_that_crosses():
    out = sq.decide_in_rounds(np.ones(20), n_suite_poses=50, round_poses=5, alpha=0.05)
    assert out["status"] == "decided" and out["direction"] == "A"
    assert out["decided_at_pose"] == 8 and out["rounds_done"] == 2 and out["poses_used"] == 10
    assert out["e_value"] == pytest.approx((np.prod([1.5, 5 / 3] + [1.75] * 5) + 1) / 2)
    assert [r["poses"] for r in out["rounds"]] == [5, 10]
    down = sq.decide_in_rounds(-np.ones(10), 50, 5)
    assert down["status"] == "decided" and down["direction"] == "B"


def test_an_incomplete_round_is_not_looked_at():
    out = sq.decide_in_rounds(np.ones(9), n_suite_poses=50, round_poses=5)
    assert out["status"] == "continue" and out["rounds_done"] == 1 and out["poses_used"] == 5
    assert sq.decide_in_rounds([], 50, 5)["rounds_done"] == 0


def test_no_discordant_pose_runs_out_or_is_futile():
    out = sq.decide_in_rounds(np.zeros(50), 50, 10)
    assert out["status"] == "exhausted" and out["e_value"] == 1.0 and out["rounds_done"] == 5
    # 12 poses, rounds of 10: after round 1, E = 1 and 1.75^2 < 20: futile
    out = sq.decide_in_rounds(np.zeros(10), 12, 10)
    assert out["status"] == "futile" and out["poses_used"] == 10


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        sq.betting_e_process([0.5, 1.5])
    with pytest.raises(ValueError, match="cap"):
        sq.betting_e_process([0.0], cap=1.0)
    with pytest.raises(ValueError, match="round size"):
        sq.decide_in_rounds([0.0], 10, 0)
    with pytest.raises(ValueError, match="alpha"):
        sq.decide_in_rounds([0.0], 10, 5, alpha=1.5)
    with pytest.raises(ValueError, match="suite"):
        sq.decide_in_rounds(np.zeros(11), 10, 5)


def outcomes(table):
    """{seed: "1011"} -> {seed: {pose: bool}}."""
    return {s: {p: c == "1" for p, c in enumerate(row) if c in "01"} for s, row in table.items()}


def test_pose_level_differences_average_seeds_and_stop_at_the_first_incomplete_pose():
    a = outcomes({0: "1110", 1: "1101"})
    b = outcomes({0: "0110", 1: "11.1"})       # seed 1 has not run pose 2 for arm B
    out = sq.pose_level_differences(a, b, [0, 1], [0, 1, 2, 3])
    assert out["poses"] == [0, 1] and out["next_pose"] == 2
    np.testing.assert_allclose(out["differences"], [0.5, 0.0])
    # pose order is the run's, not numeric
    out = sq.pose_level_differences(a, b, [0], [3, 0])
    assert out["poses"] == [3, 0] and list(out["differences"]) == [0.0, 1.0]
    with pytest.raises(ValueError, match="seed"):
        sq.pose_level_differences(a, b, [], [0])


def test_sequential_test_names_the_winner_and_says_why():
    record = sq.make_record(["ours", "theirs"], [0], list(range(30)), round_poses=5)
    a = outcomes({0: "0" * 30})
    b = outcomes({0: "1" * 30})
    t = sq.sequential_test(a, b, record)
    assert t["status"] == "decided" and t["winner"] == "theirs" and t["stopped_early"]
    assert t["poses_used"] == 10 and t["decided_at_pose"] == 8
    assert "theirs succeeds more often than ours" in t["reason"]
    assert t["mean_difference"] == -1.0 and t["discordant_poses"] == 10
    json.dumps(t)   # results.json must take it as it is
    same = sq.sequential_test(a, a, record)
    assert same["status"] == "futile" and same["winner"] is None and "futility" in same["reason"]
    lines = "\n".join(sq.sequential_markdown("Transfer Cube", t))
    assert "stopped early" in lines and "| 2 | 10 |" in lines


def test_the_record_a_resume_must_match(tmp_path):
    record = sq.make_record(["a", "b"], [1, 0], [0, 1, 2], round_poses=2, alpha=0.1)
    assert record["seeds"] == [0, 1]
    sq.write_record(tmp_path, record)
    assert sq.read_record(tmp_path) == record
    sq.write_record(tmp_path, dict(record))     # the same settings: accepted
    with pytest.raises(ValueError, match="round_poses 2 not 3"):
        sq.write_record(tmp_path, sq.make_record(["a", "b"], [0, 1], [0, 1, 2], 3, 0.1))
    with pytest.raises(ValueError, match="another pose order"):
        sq.write_record(tmp_path, sq.make_record(["a", "b"], [0, 1], [2, 1, 0], 2, 0.1))
    (tmp_path / sq.RECORD_FILE).write_text("{not json")
    with pytest.raises(ValueError, match="unreadable"):
        sq.read_record(tmp_path)
    (tmp_path / sq.RECORD_FILE).write_text(json.dumps({**record, "alpha": 3}))
    with pytest.raises(ValueError, match="malformed"):
        sq.read_record(tmp_path)
    assert sq.read_record(tmp_path / "nothing") is None
    with pytest.raises(ValueError, match="share no"):
        sq.make_record(["a", "b"], [], [0], 2)


def test_from_episodes_ignores_other_arms():
    record = sq.make_record(["a", "b"], [0], [0, 1], round_poses=1, alpha=0.6)  # 1.75 > 1/0.6: not futile
    eps = [{"arm": arm, "seed": 0, "pose_index": p, "score": {"success": ok}}
           for arm, p, ok in [("a", 0, True), ("b", 0, False), ("c", 0, True), ("a", 1, True),
                              ("b", 1, True)]]
    t = sq.test_from_episodes(eps, record)
    assert t["poses_used"] == 2 and t["status"] == "exhausted"
    assert [r["mean_difference"] for r in t["rounds"]] == [1.0, 0.5]
