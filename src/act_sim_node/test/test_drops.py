"""`contract.drops.DropLog`: counts per kind, log lines at 1, 10, 100, ..., details cut, and
several DropLogs of different severities sharing one logger (the issue where the sim, whose
DropLogs log errors and warnings through its node's one logger, ended with rclpy's
`ValueError: Logger severity cannot be changed between calls.`)."""
import logging

import pytest

from act_sim_node.contract.drops import SEVERITIES, DropLog


class RecordingLogger:
    """Logger-like: keeps (severity, line)."""

    def __init__(self):
        self.lines = []
        for severity in SEVERITIES:
            setattr(self, severity, lambda line, s=severity: self.lines.append((s, line)))


def test_counts_every_drop_and_logs_the_first_and_each_power_of_ten():
    logger = RecordingLogger()
    drops = DropLog(logger, "command rejected:", severity="error")
    for _ in range(1000):
        drops.drop("not awaited", "frame_id 'episode_7'")
    drops.drop("names")
    assert drops.counts == {"not awaited": 1000, "names": 1} and drops.total == 1001
    assert [line for _, line in logger.lines] == [
        f"command rejected: not awaited: frame_id 'episode_7' [not awaited: {n} so far; logged at 1, 10, 100, ...]"
        for n in (1, 10, 100, 1000)] + ["command rejected: names [names: 1 so far; logged at 1, 10, 100, ...]"]
    assert {severity for severity, _ in logger.lines} == {"error"}
    assert drops.summary() == "names=1, not awaited=1000"
    assert DropLog(logger, severity="info").summary() == "nothing"


def test_detail_is_cut_to_300_characters():
    logger = RecordingLogger()
    DropLog(logger, severity="warning").drop("foreign episode", "x" * 5000)
    (severity, line), = logger.lines
    assert severity == "warning"
    assert line == f"dropped foreign episode: {'x' * 300}... [foreign episode: 1 so far; logged at 1, 10, 100, ...]"


def test_a_severity_or_logger_it_cannot_use_is_refused_at_construction():
    logger = RecordingLogger()
    with pytest.raises(ValueError, match="severity 'warn'"):
        DropLog(logger, severity="warn")
    with pytest.raises(TypeError, match=r"error\(\) method"):
        DropLog(logger.error, severity="error")   # a logger method (the old API) is no logger


def test_drop_logs_of_every_severity_share_one_python_logger(caplog):
    logger = logging.getLogger("act_test_drops")
    with caplog.at_level(logging.DEBUG, logger="act_test_drops"):
        for severity in SEVERITIES:
            DropLog(logger, f"{severity}:", severity=severity).drop("kind")
    assert [(r.levelname, r.getMessage().split()[0]) for r in caplog.records] == [
        ("DEBUG", "debug:"), ("INFO", "info:"), ("WARNING", "warning:"), ("ERROR", "error:"),
        ("CRITICAL", "fatal:")]


def test_drop_logs_of_two_severities_share_one_rclpy_logger():
    """The sim's pair: one rclpy logger object (as `node.get_logger()` returns), errors for
    rejected commands and warnings for stale ones, in the issue's order (a warning first), then
    each again at its 10th drop, and a third DropLog at error logging through the same logger.
    rclpy raised ValueError at the first error while DropLog logged every severity from one line."""
    rclpy_logging = pytest.importorskip("rclpy.logging")
    logger = rclpy_logging.get_logger("act_test_drops")
    rejections = DropLog(logger, "command rejected:", severity="error")
    stale = DropLog(logger, "command ignored:", severity="warning")
    internal = DropLog(logger, "policy failed:", severity="error")
    for _ in range(10):
        stale.drop("stale", "episode 2 step 4 is before the awaited episode 5 step 0")
        rejections.drop("finished", "episode 5 already finished at step 4")
        internal.drop("internal", "ValueError: ...")
    assert stale.counts == {"stale": 10} and rejections.counts == {"finished": 10}
    assert internal.counts == {"internal": 10}


class RefusingLogger:
    """Logger-like whose every line raises, as rclpy's does at a call site's second severity."""

    def __getattr__(self, severity):
        def refuse(line):
            raise ValueError("Logger severity cannot be changed between calls.")
        return refuse


def test_a_logger_that_raises_costs_one_stderr_line_and_no_drop(capsys):
    drops = DropLog(RefusingLogger(), severity="error")
    for _ in range(100):
        drops.drop("finished", "step 400")
    assert drops.counts == {"finished": 100} and drops.log_failures == 3   # lines at 1, 10, 100
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "dropped finished: step 400" in err and "ValueError" in err


def test_guard_survives_a_callback_that_raises_and_a_logger_that_raises():
    from act_sim_node.contract.spin import guard

    drops = DropLog(RefusingLogger(), severity="warning")

    def callback(msg):
        raise RuntimeError(f"bad {msg}")

    guarded = guard(callback, drops, "callback error")
    assert [guarded(i) for i in range(12)] == [None] * 12
    assert drops.counts == {"callback error": 12}
