"""Cross-machine evidence: every kind of CPU's fixtures (tests/fixtures/cross_machine/<kind>/,
recorded by scripts/record_fixtures.py) audited on whatever machine runs the suite.

Bags recorded under the portable profile must re-run identically here - the physics bit for
bit, every ACT command bit for bit - and those recorded under native numerics within the
re-policy's rounding tolerance. A kind's first demonstrations must be the golden ones. Each
machine the project meets adds its kind, so every new machine checks all the earlier ones.
"""
import json
import shutil

import pytest

from act_eval_orchestrator.core.audit import audit_experiment
from act_policy_node.core import numerics
from nodeproc import ROOT

FIXTURES = ROOT / "tests/fixtures/cross_machine"
KINDS = sorted(p for p in FIXTURES.iterdir() if p.is_dir()) if FIXTURES.is_dir() else []


def test_at_least_one_kind_is_recorded():
    assert KINDS, "no fixtures: run scripts/record_fixtures.py"


@pytest.mark.skipif(numerics.missing_baseline() != [], reason="portable needs an x86-64-v3 CPU")
@pytest.mark.parametrize("kind", KINDS, ids=[k.name for k in KINDS])
def test_a_kinds_fixtures_audit_here(kind, tmp_path):
    record = json.loads((kind / "kind.json").read_text())
    golden = json.loads((ROOT / "tests/fixtures/golden_demos.json").read_text())
    assert record["first_demo_content_hash"] == {t: h for t, h in golden.items() if not t.startswith("_")}, (
        f"{kind.name} made other demonstrations than the golden ones")
    assert numerics.kernels()["profile"] == "portable"     # this process re-runs the policies portable
    for profile in ("portable", "native"):
        exp = tmp_path / profile
        shutil.copytree(kind / profile, exp)      # the audit only reads; a copy keeps the fixture safe
        report = audit_experiment(exp, repolicy=True, root=ROOT)
        assert report.problems == [], f"{kind.name}/{profile}: {report.problems}"
        s = report.summary
        assert s["bags"] == s["passed"] == s["repolicy_checked"] >= 2
        if profile == "portable":
            assert s["repolicy_identical"] == s["bags"], f"{kind.name}: portable bags not identical: {s}"
        else:
            assert s["repolicy_identical"] + s["repolicy_within_tolerance"] == s["bags"], s
