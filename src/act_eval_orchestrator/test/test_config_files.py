"""Every config file in config/ loads, through the one shared loader, to the very objects the
hand-written loaders of commit b0c268f gave (repr of to_dict, so 10 vs 10.0 would show).

fixtures/config_objects_b0c268f.json was written by those loaders (the three load functions
of b0c268f applied to config/sim*.yaml, config/policy/*.yaml and config/experiments/*.yaml).
A config file added since is checked for a round trip only; a changed one fails here on
purpose: look at the difference, then update its entry.
"""
import json

import pytest

from act_eval_orchestrator.core.experiment import ExperimentConfig, load_experiment
from act_policy_node.core.config import config_from_dict, load_config
from act_sim_node.core.config import SimConfig, load_sim_config
from orchestrator_test_utils import REPO_ROOT

SNAPSHOT = json.loads((REPO_ROOT / "src/act_eval_orchestrator/test/fixtures/config_objects_b0c268f.json").read_text())
FILES = sorted([*REPO_ROOT.glob("config/sim*.yaml"), *REPO_ROOT.glob("config/policy/*.yaml"),
                *REPO_ROOT.glob("config/experiments/*.yaml")])


def _load(path):
    rel = str(path.relative_to(REPO_ROOT))
    if rel.startswith("config/policy/"):
        cfg = load_config(path)
        return cfg, config_from_dict(cfg.to_dict())
    if rel.startswith("config/experiments/"):
        cfg = load_experiment(path, root=REPO_ROOT, check_files=False)
        return cfg, ExperimentConfig.from_record(json.loads(json.dumps(cfg.to_dict())))
    cfg = load_sim_config(path)
    return cfg, SimConfig(**cfg.to_dict())


def test_every_config_file_is_covered():
    assert len(FILES) >= 9 and {str(p.relative_to(REPO_ROOT)) for p in FILES} >= set(SNAPSHOT)


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(REPO_ROOT)))
def test_config_file_loads_to_the_same_object(path):
    cfg, again = _load(path)
    assert again == cfg   # to_dict -> (JSON ->) the loader again: the same config
    rel = str(path.relative_to(REPO_ROOT))
    if rel in SNAPSHOT:
        assert repr(cfg.to_dict()) == SNAPSHOT[rel]
