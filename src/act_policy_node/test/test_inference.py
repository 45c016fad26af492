"""ActPolicy holds an ExecutionConfig; the old keyword form gives the very same commands."""
import numpy as np
import pytest
import torch

from act_policy_node.core.checkpoint import save_checkpoint
from act_policy_node.core.execution import ExecutionConfig
from act_policy_node.core.inference import ActPolicy
from act_policy_node.core.model import ACT
from act_policy_node.core.normalization import NormStats


@pytest.fixture
def stem(tmp_path, tiny_cfg):
    torch.manual_seed(0)
    norm = NormStats(np.zeros(14), np.ones(14), np.full(14, 0.1), np.full(14, 2.0))
    save_checkpoint(tmp_path / "ck", ACT(tiny_cfg), norm, {"seed": 0, "step": 0})
    return tmp_path / "ck"


def _commands(policy, n=11):
    rng = np.random.default_rng(0)
    policy.reset()
    return np.stack([policy.act(rng.normal(size=14), {"top": rng.integers(0, 255, (24, 32, 3), np.uint8)})
                     for _ in range(n)])


def test_execution_config_and_the_old_keywords_agree(stem):
    default = ActPolicy(stem)
    assert default.execution_config == ExecutionConfig() and default.execution == "chunked"
    cmds = _commands(default)
    assert default.queries == 2  # chunk 8: queried at steps 0 and 8
    for new, old in [
        (ExecutionConfig(), {"execution": "chunked"}),
        (ExecutionConfig("chunked", 3), {"execution": "chunked", "n_action_steps": 3}),
        (ExecutionConfig("temporal_ensemble", ensemble_k=0.2),
         {"execution": "temporal_ensemble", "n_action_steps": 0, "ensemble_k": 0.2}),
    ]:
        a, b = ActPolicy(stem, execution=new), ActPolicy(stem, **old)
        assert a.execution_config == b.execution_config == new
        np.testing.assert_array_equal(_commands(a), _commands(b))
    np.testing.assert_array_equal(_commands(ActPolicy(stem, ExecutionConfig())), cmds)


def test_settings_outside_the_config_are_refused(stem):
    with pytest.raises(ValueError, match="inside the ExecutionConfig"):
        ActPolicy(stem, ExecutionConfig(), n_action_steps=3)
    with pytest.raises(ValueError, match="n_action_steps"):
        ActPolicy(stem, ExecutionConfig("chunked", 9))  # beyond the chunk of 8
