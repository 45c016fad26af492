"""rliable on the per-seed rates: known answers for IQM, P(improvement) and the profile."""
import numpy as np
import pytest

from act_eval_orchestrator.core.rliable_export import rliable_summary, score_matrix

pytest.importorskip("rliable")


def test_rliable_summary_on_the_zoo_chunked_rates():
    # The zoo's chunked rates (docs/evaluation.md): with 94/74/82, without 88/64/76.
    arms = {"with": score_matrix({"cube": {0: 0.94, 1: 0.74, 2: 0.82}}),
            "without": score_matrix({"cube": {0: 0.88, 1: 0.64, 2: 0.76}})}
    assert arms["with"].shape == (3, 1)
    out = rliable_summary(arms, ["with", "without"], reps=500)
    # 3 runs: the 25% trimmed mean trims nothing, IQM = mean.
    assert out["arms"]["with"]["iqm"] == pytest.approx(2.5 / 3)
    assert out["arms"]["without"]["mean"] == pytest.approx(0.76)
    # P(X > Y) over the 9 run pairs: 0.94 beats 3, 0.74 beats 1, 0.82 beats 2 -> 6/9.
    assert out["probability_of_improvement"]["estimate"] == pytest.approx(6 / 9)
    lo, hi = out["probability_of_improvement"]["ci"]
    assert 0.0 <= lo <= 6 / 9 <= hi <= 1.0
    thresholds = np.array(out["thresholds"])
    profile = np.array(out["arms"]["with"]["profile"])
    assert profile[thresholds == 0.8][0] == pytest.approx(2 / 3)   # 0.94, 0.82 > 0.8
    assert out == rliable_summary(arms, ["with", "without"], reps=500)   # seeded
    with pytest.raises(ValueError):
        score_matrix({"cube": {0: 1.0}, "insertion": {1: 1.0}})
