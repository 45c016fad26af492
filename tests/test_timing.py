"""contract.timing: off unless ACT_TIMING_DIR is set; when on, a file per process that reads back."""
from act_sim_node.contract.timing import TIMING_DIR_ENV, Timing, read_timing


def test_off_without_the_variable_keeps_and_writes_nothing(monkeypatch, tmp_path):
    monkeypatch.delenv(TIMING_DIR_ENV, raising=False)
    timing = Timing("sim")
    timing.add("sim physics", (1, 2), 5)
    timing.mark("sim publishes joint_states", (1, 2))
    timing.value("reset s", 0.1)
    assert not timing.enabled and timing.write() is None
    assert not timing.durations and not timing.marks and not timing.values
    assert list(tmp_path.iterdir()) == []


def test_on_sums_durations_keeps_first_marks_and_reads_back(monkeypatch, tmp_path):
    monkeypatch.setenv(TIMING_DIR_ENV, str(tmp_path / "t"))
    timing = Timing("policy")
    timing.add("policy read messages", (1, 0), 10)
    timing.add("policy read messages", (1, 0), 5)
    timing.add("policy read messages", None, 99)          # no key: skipped
    timing.mark("policy publishes command", (1, 0), 7)
    timing.mark("policy publishes command", (1, 0), 8)    # the first mark stays
    timing.value("connect s", 1.5)
    data = read_timing(timing.write())
    assert data["role"] == "policy"
    assert data["durations_ns"] == {"policy read messages": {(1, 0): 15}}
    assert data["marks_ns"] == {"policy publishes command": {(1, 0): 7}}
    assert data["values"] == {"connect s": [1.5]}
