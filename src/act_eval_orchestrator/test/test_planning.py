"""Known-answer tests of core/planning.py and the `act-eval plan` command (issue 12)."""
import math

import pytest

from act_eval_orchestrator.cli import main
from act_eval_orchestrator.core import planning
from orchestrator_test_utils import write_episode, write_yaml


def test_power_matches_the_one_sample_t_table():
    # One-sample two-sided t test, d = 0.5, alpha 0.05: n = 34 reaches power 0.8078 (G*Power;
    # Cohen's tables: 34). Here: effect 0.5, tau^2 = 1, no pose noise, one seed = one unit.
    assert planning.power_t_over_seeds(0.5, 1.0, 0.0, 34, 50) == pytest.approx(0.8078, abs=2e-4)
    assert planning.seeds_needed(0.5, 1.0, 0.0, 50) == 34
    assert planning.power_t_over_seeds(0.0, 1.0, 0.3, 5, 50) == pytest.approx(0.05)
    assert planning.power_t_over_seeds(0.1, 1.0, 0.3, 1, 50) == 0.0
    # pose noise enters as sigma_w^2 / P: tau^2 = 0.5, sigma_w^2 = 25 at P = 50 is tau^2 = 1
    assert planning.power_t_over_seeds(0.5, 0.5, 25.0, 34, 50) == pytest.approx(0.8078, abs=2e-4)


def test_variance_components_hand_computed():
    comp = planning.variance_components({0: [1, 0, 0, 0], 1: [1, 1, 0, 0]})
    # within: (0.75 + 1.0) / (3 + 3); seed means 0.25, 0.5 -> variance 0.03125 < 0.0729 noise
    assert comp["within_var"] == pytest.approx(1.75 / 6)
    assert comp["seed_means_var"] == pytest.approx(0.03125)
    assert comp["between_seed_var"] == 0.0 and "tau^2 set to 0" in comp["note"]
    assert comp["mean"] == pytest.approx(0.375) and comp["n_seeds"] == 2
    spread = planning.variance_components({0: [0, 0, 0, 0], 1: [1, 1, 1, 1], 2: [0]})
    assert spread["within_var"] == 0.0 and spread["between_seed_var"] == pytest.approx(0.5)
    assert spread["n_seeds"] == 2   # a seed with one pair gives no within-seed variance
    one = planning.variance_components({0: [1, 0, -1]})
    assert one["between_seed_var"] is None and "one seed" in one["note"]
    with pytest.raises(ValueError):
        planning.variance_components({0: [1]})


def test_assumptions_and_seeds_fixed_pairs():
    comp = planning.components_from_assumptions(0.8, 0.1, 0.05)
    assert comp["within_var"] == pytest.approx(0.85 * 0.15 + 0.8 * 0.2)
    assert comp["between_seed_var"] == pytest.approx(0.02)
    corr = planning.components_from_assumptions(0.8, 0.1, 0.0, seed_corr=0.75, pose_corr=1.0)
    assert corr["within_var"] == pytest.approx(0.0, abs=1e-15)
    assert corr["between_seed_var"] == pytest.approx(0.005)
    z = 1.959963984540054 + 0.8416212335729143
    assert planning.pairs_needed_seeds_fixed(0.05, 0.2875) == math.ceil(z * z * 0.2875 / 0.0025)
    with pytest.raises(ValueError):
        planning.components_from_assumptions(0.98, 0.1, 0.05)
    rows = planning.plan_table(0.05, 0.02, 0.2875, poses=(50, 500))
    assert [r["poses"] for r in rows] == [50, 500]
    # tau = 14 points dominates: 10x the poses barely changes the seeds needed
    assert rows[0]["seeds"] >= rows[1]["seeds"] > 50
    assert rows[1]["episodes"] == 2 * 500 * rows[1]["seeds"]


def test_plan_cli_assumed_and_from_bags(tmp_path, capsys):
    assert main(["plan", "--baseline", "0.8", "--seed-sd", "0.03", "--effect", "0.1",
                 "--seed-corr", "0.5", "--pose-corr", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "| poses | seeds | episodes (both arms) | power with 3 seeds |" in out
    assert "noncentral t formula" in out
    folder = tmp_path / "ablation"
    outcomes = {"with_encoder": {0: [1, 1, 1, 0], 1: [1, 1, 0, 0], 2: [1, 1, 1, 1]},
                "without_encoder": {0: [1, 0, 1, 0], 1: [0, 1, 0, 0], 2: [1, 1, 1, 0]}}
    for arm, by_seed in outcomes.items():
        for seed, row in by_seed.items():
            for pose, ok in enumerate(row):
                write_episode(folder, arm, seed, pose, [0, 4] if ok else [0, 1])
    write_yaml(folder / "experiment.yaml", {"name": "ablation",
                                            "compare": ["with_encoder", "without_encoder"]})
    assert main(["plan", str(folder), "--effect", "0.05", "--poses", "50", "100"]) == 0
    out = capsys.readouterr().out
    assert "with_encoder minus without_encoder: 3 seeds" in out and "+25.0 points" in out
    assert "| 50 |" in out and "| 100 |" in out
    assert main(["plan", "--effect", "0.05"]) == 2
    assert "needs an experiment folder" in capsys.readouterr().err
    assert main(["plan", str(tmp_path / "nothing"), "--effect", "0.05"]) == 2
