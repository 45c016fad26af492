"""results.json / results.md gain per-cell intervals and the pose-paired comparison (issue 12),
keeping every existing key and line."""
import json

import pytest
from scipy import stats as scipy_stats

from act_eval_orchestrator.cli import main
from act_eval_orchestrator.core import stats
from orchestrator_test_utils import write_episode, write_yaml

SUCCESS = [0, 1, 2, 3, 4]
FAIL = [0, 1, 2, 2, 1]  # stages 1 and 2 only
# per (arm, seed): pose -> success, 6 poses
OUTCOMES = {
    "with_encoder": {0: [1, 1, 1, 1, 1, 0], 1: [1, 1, 1, 0, 0, 0], 2: [1, 1, 1, 1, 1, 1]},
    "without_encoder": {0: [1, 0, 1, 0, 1, 0], 1: [0, 1, 1, 1, 0, 0], 2: [1, 1, 1, 1, 1, 1]},
}


def make(folder, outcomes, skip=()):
    for arm, by_seed in outcomes.items():
        for seed, row in by_seed.items():
            for pose, ok in enumerate(row):
                if (arm, seed, pose) not in skip:
                    write_episode(folder, arm, seed, pose, SUCCESS if ok else FAIL)
    write_yaml(folder / "experiment.yaml", {"name": "ablation",
                                            "compare": ["with_encoder", "without_encoder"]})
    return folder


def test_report_paired_rows_and_cell_intervals(tmp_path, capsys):
    folder = make(tmp_path / "ablation", OUTCOMES)
    assert main(["report", str(folder)]) == 0
    cube = json.loads((folder / "results.json").read_text())["tasks"]["transfer_cube"]
    # old keys untouched
    assert cube["difference"]["per_seed"] == pytest.approx({"0": 2 / 6, "1": 0.0, "2": 0.0})
    assert cube["arms"]["with_encoder"]["per_seed"]["0"]["success_rate"] == pytest.approx(5 / 6)
    cell = cube["cell_intervals"]["with_encoder"]["0"]
    assert cell["success"]["successes"] == 5 and cell["success"]["n"] == 6
    assert cell["success"]["wilson"] == pytest.approx(list(stats.wilson_interval(5, 6)))
    assert cell["success"]["clopper_pearson"] == pytest.approx(
        list(stats.clopper_pearson_interval(5, 6)))
    assert cell["stages"][1]["rate"] == 1.0 and cell["stages"][2]["successes"] == 5
    all_ok = cube["cell_intervals"]["with_encoder"]["2"]["success"]
    assert all_ok["wilson"][1] == 1.0 and all_ok["clopper_pearson"][1] == 1.0
    p = cube["paired"]
    assert p["compare"] == ["with_encoder", "without_encoder"] and p["primary"] == "t_over_seeds"
    s0 = p["per_seed"]["0"]
    assert (s0["both"], s0["a_only"], s0["b_only"], s0["neither"]) == (3, 2, 0, 1)
    assert s0["mcnemar_p"] == pytest.approx(scipy_stats.binomtest(2, 2).pvalue)   # 0.5
    s1 = p["per_seed"]["1"]
    assert (s1["a_only"], s1["b_only"]) == (1, 1) and s1["mcnemar_p"] == 1.0
    assert p["per_seed"]["2"]["mcnemar_p"] is None and p["n_pairs"] == 18
    assert p["pooled_mcnemar_p"] == pytest.approx(scipy_stats.binomtest(3, 4).pvalue)
    methods = [row["method"] for row in p["intervals"]]
    assert methods == ["t_over_seeds", "cluster_bootstrap", "gee_seeds_fixed"]
    assert p["intervals"][0]["ci"] == pytest.approx(cube["difference"]["ci"])
    assert p["intervals"][1]["ci"] is not None and p["intervals"][2]["ci"] is not None
    assert p["intervals"][2]["estimate"] == pytest.approx(3 / 18 - 1 / 18)
    assert any("seed 2: no discordant pair" in n for n in p["notes"])

    md = (folder / "results.md").read_text()
    assert "## Paired by pose: with_encoder minus without_encoder" in md
    assert "| Transfer Cube | 0 | 6 | 3 | 2 | 0 | 1 | +33.3 | 0.5 |" in md
    assert "| Transfer Cube | t over seeds (primary) |" in md
    assert "two-way cluster bootstrap (seeds, then poses), 10000 resamples, rng seed 12" in md
    assert "## Per cell 95% intervals" in md
    lo, hi = stats.wilson_interval(5, 6)
    assert f"| Transfer Cube | with_encoder | 0 | 5/6 | 83.3 | [{100 * lo:.1f}, {100 * hi:.1f}] |" in md
    # the existing sections are still there, in order
    order = [md.index(h) for h in ("## Paired difference", "## Paired by pose", "## Per seed",
                                   "## Per cell", "## Provenance")]
    assert order == sorted(order)
    out = capsys.readouterr().out
    assert "## Paired by pose" in out   # the CLI prints the paired rows


def test_report_unpaired_poses_and_missing_seed_are_stated(tmp_path):
    outcomes = {arm: dict(by_seed) for arm, by_seed in OUTCOMES.items()}
    del outcomes["without_encoder"][2]                       # seed 2 only with the encoder
    folder = make(tmp_path / "ablation", outcomes, skip={("without_encoder", 1, 5)})
    assert main(["report", str(folder)]) == 0
    cube = json.loads((folder / "results.json").read_text())["tasks"]["transfer_cube"]
    p = cube["paired"]
    assert p["seeds_only_a"] == [2] and sorted(p["per_seed"]) == ["0", "1"]
    assert p["per_seed"]["1"]["unpaired_a"] == [5] and p["n_pairs"] == 11
    # every episode is still in its cell's rate
    assert cube["cell_intervals"]["with_encoder"]["1"]["success"]["n"] == 6
    assert cube["cell_intervals"]["without_encoder"]["1"]["success"]["n"] == 5
    md = (folder / "results.md").read_text()
    assert "not computed or not paired: seeds in one arm only, not paired: seed 2 (A only)" in md
    assert "seed 1: poses run by one arm only, not paired: A [5]" in md


def test_report_identical_arms_has_no_test_and_no_crash(tmp_path):
    same = {"with_encoder": OUTCOMES["with_encoder"], "without_encoder": OUTCOMES["with_encoder"]}
    folder = make(tmp_path / "ablation", same)
    assert main(["report", str(folder)]) == 0
    p = json.loads((folder / "results.json").read_text())["tasks"]["transfer_cube"]["paired"]
    assert p["a_only"] == p["b_only"] == 0 and p["pooled_mcnemar_p"] is None
    assert p["intervals"][1]["ci"] == [0.0, 0.0] and p["intervals"][2]["ci"] is None
    assert any("GEE: no discordant pair" in n for n in p["notes"])
