"""results.json / results.md gain per-cell intervals and the pose-paired comparison (issue 12),
keeping every existing key and line."""
import json

import pytest
from scipy import stats as scipy_stats

from act_eval_orchestrator.cli import main
from act_eval_orchestrator.core import stats
from act_eval_orchestrator.core.episode_stats import format_points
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


def test_report_arms_on_disjoint_poses_counts_everything_and_pairs_nothing(tmp_path):
    """Arm A ran poses 0-5, arm B poses 6-11 (under every seed): no (seed, pose) pair. Every
    episode is in its cell; the paired block says what it could not compute; the picture's
    outcome matrix has both pose sets."""
    folder = tmp_path / "ablation"
    for seed in (0, 1):
        for pose in range(6):
            write_episode(folder, "with_encoder", seed, pose, SUCCESS if pose % 2 else FAIL)
            write_episode(folder, "without_encoder", seed, pose + 6, SUCCESS)
    write_yaml(folder / "experiment.yaml", {"name": "ablation",
                                            "compare": ["with_encoder", "without_encoder"]})
    assert main(["report", str(folder)]) == 0
    cube = json.loads((folder / "results.json").read_text())["tasks"]["transfer_cube"]
    assert cube["provenance"]["n_episodes"] == 24
    assert cube["cell_intervals"]["without_encoder"]["1"]["success"]["n"] == 6
    p = cube["paired"]
    assert p["n_pairs"] == 0 and p["mean"] is None and p["pooled_mcnemar_p"] is None
    assert p["cluster_bootstrap"]["ci"] is None and p["gee"]["estimate"] is None
    md = (folder / "results.md").read_text()
    assert "seed 0: poses run by one arm only, not paired: A [0, 1, 2, 3, 4, 5], B [6, 7, 8, 9, 10, 11]" in md
    assert "cluster bootstrap needs >= 2 seeds with pairs (have 0)" in md
    assert "GEE: no paired episodes" in md
    assert ("t over seeds uses every episode of its cells: with poses run by one arm only it "
            "compares different poses") in md
    assert sorted(map(int, cube["pose_stages"]["without_encoder"]["0"])) == list(range(6, 12))
    assert (folder / "results.png").read_bytes()[:4] == b"\x89PNG"


def test_report_every_episode_succeeds(tmp_path):
    """All-success cells in both arms: intervals end at 100, no discordant pair anywhere, no
    McNemar p and no GEE (stated), the t and bootstrap intervals are the point 0."""
    every = {arm: {seed: [1] * 6 for seed in (0, 1, 2)} for arm in OUTCOMES}
    folder = make(tmp_path / "ablation", every)
    assert main(["report", str(folder)]) == 0
    cube = json.loads((folder / "results.json").read_text())["tasks"]["transfer_cube"]
    cell = cube["cell_intervals"]["with_encoder"]["1"]["success"]
    assert cell["rate"] == 1.0 and cell["wilson"][1] == 1.0 and cell["clopper_pearson"][1] == 1.0
    assert cell["wilson"][0] == pytest.approx(stats.wilson_interval(6, 6)[0])
    p = cube["paired"]
    assert all(t["mcnemar_p"] is None for t in p["per_seed"].values())
    assert p["intervals"][0]["ci"] == [0.0, 0.0] and p["intervals"][1]["ci"] == [0.0, 0.0]
    md = (folder / "results.md").read_text()
    for seed in (0, 1, 2):
        assert f"seed {seed}: no discordant pair; McNemar p not defined" in md
    assert "GEE: no discordant pair" in md
    assert set(cube["pose_stages"]["with_encoder"]["2"].values()) == {4}


def test_report_recomputes_the_sequential_block_and_survives_a_bad_record(tmp_path, capsys):
    from act_eval_orchestrator.core import sequential

    folder = make(tmp_path / "ablation", OUTCOMES)
    record = sequential.make_record(["with_encoder", "without_encoder"], [0, 1, 2], range(6),
                                    round_poses=3, alpha=0.5)   # 1/alpha = 2: not futile after round 1
    sequential.write_record(folder, record)
    assert main(["report", str(folder)]) == 0
    block = json.loads((folder / "results.json").read_text())["tasks"]["transfer_cube"]["sequential"]
    # D per pose: (0 + 1 + 0)/3, (1 + 0 + 0)/3, 0, (1 - 1 + 0)/3, 0, 0 -> two rounds, undecided
    assert block["status"] == "exhausted" and block["poses_used"] == 6 and not block["stopped_early"]
    assert block["rounds"][0]["mean_difference"] == pytest.approx(2 / 9)
    assert "Sequential evaluation (Transfer Cube): ran the whole suite" in (folder / "results.md").read_text()
    # a seed the record names but one arm lacks: no complete pose, the block says it waits
    del OUTCOMES_COPY["without_encoder"][2]
    other = make(tmp_path / "missing", OUTCOMES_COPY)
    sequential.write_record(other, record)
    assert main(["report", str(other)]) == 0
    block = json.loads((other / "results.json").read_text())["tasks"]["transfer_cube"]["sequential"]
    assert block["status"] == "continue" and block["poses_used"] == 0 and block["next_pose"] == 0
    assert "still running after 0 of 6 poses" in block["reason"]
    (other / sequential.RECORD_FILE).write_text("{broken")
    capsys.readouterr()
    assert main(["report", str(other), "--force"]) == 0
    assert "unreadable sequential record" in capsys.readouterr().err
    assert json.loads((other / "results.json").read_text())["tasks"]["transfer_cube"]["sequential"] is None


OUTCOMES_COPY = {arm: dict(by_seed) for arm, by_seed in OUTCOMES.items()}


def test_points_are_printed_signed_and_never_as_minus_zero():
    """A GEE estimate of -1e-17 (two arms with equal success) read "-0.0" in the report."""
    assert format_points(-1e-17) == "+0.0" and format_points(-0.0004) == "+0.0"
    assert format_points(0.0733) == "+7.3" and format_points(-0.06) == "-6.0"
    assert format_points(0.8333, signed=False) == "83.3" and format_points(None) == "-"
