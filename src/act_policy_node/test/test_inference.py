"""ActPolicy holds an ExecutionConfig (the only form it takes) and shares ServedPolicy's reset / camera check."""
import numpy as np
import pytest
import torch

from act_policy_node.core.checkpoint import save_checkpoint
from act_policy_node.core.execution import ExecutionConfig
from act_policy_node.core.inference import ActPolicy
from act_policy_node.core.model import ACT
from act_policy_node.core.normalization import NormStats
from act_policy_node.core.served_policy import has_cxx_compiler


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


def test_execution_config_sets_the_commands(stem):
    default = ActPolicy(stem)
    assert default.execution_config == ExecutionConfig() and default.execution == "chunked"
    cmds = _commands(default)
    assert default.queries == 2  # chunk 8: queried at steps 0 and 8
    np.testing.assert_array_equal(_commands(ActPolicy(stem, ExecutionConfig())), cmds)
    every3 = ActPolicy(stem, execution=ExecutionConfig("chunked", 3))
    np.testing.assert_array_equal(_commands(every3)[:3], cmds[:3])   # the same first chunk
    assert every3.queries == 4  # queried at steps 0, 3, 6, 9
    ensemble = ActPolicy(stem, execution=ExecutionConfig("temporal_ensemble", ensemble_k=0.2))
    _commands(ensemble)
    assert ensemble.queries == 11 and ensemble.execution == "temporal_ensemble"


def test_settings_outside_the_config_are_refused(stem):
    with pytest.raises(TypeError, match="ExecutionConfig"):
        ActPolicy(stem, "chunked")   # the old keyword form is gone
    with pytest.raises(TypeError):
        ActPolicy(stem, ExecutionConfig(), n_action_steps=3)
    with pytest.raises(ValueError, match="n_action_steps"):
        ActPolicy(stem, ExecutionConfig("chunked", 9))  # beyond the chunk of 8


def test_reset_and_the_camera_check_are_shared(stem):
    policy = ActPolicy(stem)
    with pytest.raises(ValueError, match=r"lacks camera\(s\) \['top'\]"):
        policy.act(np.zeros(14), {"angle": np.zeros((24, 32, 3), np.uint8)})
    first = _commands(policy)
    policy.act(np.zeros(14), {"top": np.zeros((24, 32, 3), np.uint8)})
    np.testing.assert_array_equal(_commands(policy), first)   # _commands resets first
    assert len(policy.sha256) == 64


def test_image_period_is_checked_against_the_query_period_and_images_are_read_only_at_queries(stem):
    chunked, every4 = ActPolicy(stem), ActPolicy(stem, execution=ExecutionConfig("chunked", 4))
    ensemble = ActPolicy(stem, execution=ExecutionConfig("temporal_ensemble"))
    assert (chunked.query_period_steps, every4.query_period_steps, ensemble.query_period_steps) == (8, 4, 1)
    for period in (1, 2, 4, 8):
        chunked.check_image_period(period)
    every4.check_image_period(2)
    ensemble.check_image_period(1)
    for policy, period in ((chunked, 3), (chunked, 16), (every4, 8), (ensemble, 2)):
        with pytest.raises(ValueError, match=f"image_period_steps={period}: this policy queries every "
                                             f"{policy.query_period_steps} step"):
            policy.check_image_period(period)
    with pytest.raises(ValueError, match="image_period_steps must be an integer >= 1, got True"):
        chunked.check_image_period(True)
    # images only at the steps divisible by 8: the same commands as images at every step
    rng = np.random.default_rng(1)
    qpos = rng.normal(size=(17, 14))
    frames = rng.integers(0, 255, (17, 24, 32, 3), np.uint8)
    chunked.reset()
    dense = [chunked.act(qpos[t], {"top": frames[t]}) for t in range(17)]
    chunked.reset()
    sparse = [chunked.act(qpos[t], {"top": frames[t]} if t % 8 == 0 else {}) for t in range(17)]
    np.testing.assert_array_equal(np.stack(sparse), np.stack(dense))
    every4.reset()
    with pytest.raises(ValueError, match=r"lacks camera\(s\) \['top'\]"):
        [every4.act(qpos[t], {"top": frames[t]} if t % 8 == 0 else {}) for t in range(17)]


@pytest.mark.skipif(not has_cxx_compiler(),
                    reason="torch_compile needs a C++ compiler on PATH (the machines here have g++)")
def test_torch_compile_inductor_frozen_is_close_to_eager_and_repeatable(stem):
    """compile_model("inductor_frozen") compiles before the first query; its commands are
    within float32 rounding of eager ones and the same run after run (what lets the audit
    re-run an arm with its mode; that another process compiles to the same commands is
    tests/test_determinism.py's compiled case)."""
    eager = ActPolicy(stem, ExecutionConfig("temporal_ensemble"))
    assert eager.torch_compile == "eager"
    policy = ActPolicy(stem, ExecutionConfig("temporal_ensemble"))
    policy.compile_model("inductor_frozen")
    assert policy.torch_compile == "inductor_frozen" and policy.queries == 0   # warm-up not counted
    from torch._dynamo.utils import counters

    frames_compiled = counters["frames"]["ok"]
    compiled = _commands(policy)
    # the warm-up compiled what the queries run (same shapes, layout, grad mode, module): the
    # first real query compiles nothing again (it did once, when the model was changed after)
    assert counters["frames"]["ok"] == frames_compiled
    np.testing.assert_allclose(compiled, _commands(eager), rtol=0, atol=1e-5)
    np.testing.assert_array_equal(_commands(policy), compiled)
    assert torch._inductor.config.freezing   # process-wide, see compile_model


def test_torch_compile_refuses_unknown_modes_and_other_devices(stem):
    policy = ActPolicy(stem)
    with pytest.raises(ValueError,
                       match=r"torch_compile must be one of \('eager', 'inductor_frozen'\), got 'max-autotune'"):
        policy.compile_model("max-autotune")
    policy.device = "cuda"   # as a policy loaded on a GPU would be (none here)
    with pytest.raises(ValueError, match="torch_compile inductor_frozen is for device cpu, not cuda"):
        policy.compile_model("inductor_frozen")
    assert policy.torch_compile == "eager"
