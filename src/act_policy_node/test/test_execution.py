import numpy as np
import pytest

from act_policy_node.core.execution import ChunkQueue, TemporalEnsembler, make_executor


def original_buffer_ensemble(chunks: np.ndarray, k: float) -> np.ndarray:
    """Direct implementation of the original algorithm: a [T, T+chunk, dim] buffer, and at step
    t the populated predictions for t weighted exp(-k*i), i = 0 the oldest."""
    T, chunk, dim = chunks.shape
    buffer = np.zeros((T, T + chunk, dim))
    filled = np.zeros((T, T + chunk), dtype=bool)
    out = np.zeros((T, dim))
    for t in range(T):
        buffer[t, t:t + chunk] = chunks[t]
        filled[t, t:t + chunk] = True
        preds = buffer[:, t][filled[:, t]]          # ordered by issue time: oldest first
        w = np.exp(-k * np.arange(len(preds)))
        w = w / w.sum()
        out[t] = (w[:, None] * preds).sum(axis=0)
    return out


@pytest.mark.parametrize("k", [0.01, 0.0, 0.5, -0.05, 2.0])
@pytest.mark.parametrize("chunk", [1, 3, 10])
def test_online_ensemble_equals_the_original_buffer(k, chunk):
    rng = np.random.default_rng(int(100 * abs(k)) + chunk)
    T, dim = 37, 14
    chunks = rng.normal(size=(T, chunk, dim))
    ens = TemporalEnsembler(chunk, k)
    online = np.stack([ens.step(c) for c in chunks])
    np.testing.assert_allclose(online, original_buffer_ensemble(chunks, k), atol=1e-6, rtol=0)


def test_reset_starts_a_new_episode_exactly():
    rng = np.random.default_rng(0)
    chunk, dim = 5, 3
    first, second = rng.normal(size=(12, chunk, dim)), rng.normal(size=(9, chunk, dim))
    ens = TemporalEnsembler(chunk, 0.1)
    for c in first:
        ens.step(c)
    ens.reset()
    after_reset = np.stack([ens.step(c) for c in second])
    np.testing.assert_allclose(after_reset, original_buffer_ensemble(second, 0.1), atol=1e-6)
    # At an episode start the action is the first prediction itself.
    ens.reset()
    np.testing.assert_array_equal(ens.step(second[0]), second[0][0])


def test_chunk_queue_executes_open_loop_and_requeries():
    q = ChunkQueue(chunk_size=4, n_action_steps=3)
    chunks = [np.arange(8, dtype=float).reshape(4, 2) + 100 * i for i in range(3)]
    actions, used = [], 0
    for _t in range(7):
        if q.needs_chunk():
            actions.append(q.step(chunks[used]))
            used += 1
        else:
            actions.append(q.step())
    assert used == 3  # queried at t = 0, 3, 6
    np.testing.assert_array_equal(actions[3], chunks[1][0])
    np.testing.assert_array_equal(actions[2], chunks[0][2])
    q.reset()
    assert q.needs_chunk()
    with pytest.raises(ValueError, match="new chunk"):
        q.step()


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="n_action_steps"):
        ChunkQueue(10, 11)
    with pytest.raises(TypeError, match="ExecutionConfig"):
        make_executor("temporal_ensemble", 10)   # a bare mode string: the old form is gone
    with pytest.raises(ValueError, match="chunk must be"):
        TemporalEnsembler(4).step(np.zeros((3, 2)))


# ------------------------------------------------------------------------ ExecutionConfig
def test_execution_config_has_one_default_and_round_trips():
    from act_policy_node.core.execution import ExecutionConfig

    d = ExecutionConfig()
    assert (d.mode, d.n_action_steps, d.ensemble_k) == ("chunked", None, 0.01)
    assert d.to_ros_params() == {"execution": "chunked", "n_action_steps": 0, "ensemble_k": 0.01}
    assert d.to_record() == {"execution": "chunked", "n_action_steps": None, "ensemble_k": 0.01}
    for cfg in (d, ExecutionConfig("chunked", 3, 0.5), ExecutionConfig("temporal_ensemble", None, -0.05)):
        assert ExecutionConfig.from_ros_params(cfg.to_ros_params()) == cfg
        assert ExecutionConfig.from_record(cfg.to_record()) == cfg
    assert ExecutionConfig.from_ros_params({}) == d
    # Episode records written before ExecutionConfig: n_action_steps 0 or an int, k an int.
    assert ExecutionConfig.from_record({"execution": "chunked", "n_action_steps": 100,
                                        "ensemble_k": 0}) == ExecutionConfig("chunked", 100, 0.0)
    assert isinstance(ExecutionConfig(ensemble_k=1).ensemble_k, float)
    assert isinstance(ExecutionConfig(n_action_steps=np.int64(4)).n_action_steps, int)
    with pytest.raises(AttributeError):
        d.mode = "temporal_ensemble"  # frozen


@pytest.mark.parametrize("kwargs, field", [
    ({"mode": "ensemble"}, "execution"), ({"mode": None}, "execution"),
    ({"n_action_steps": 0}, "n_action_steps"), ({"n_action_steps": -2}, "n_action_steps"),
    ({"n_action_steps": 2.0}, "n_action_steps"), ({"n_action_steps": True}, "n_action_steps"),
    ({"mode": "temporal_ensemble", "n_action_steps": 5}, "n_action_steps"),
    ({"ensemble_k": float("nan")}, "ensemble_k"), ({"ensemble_k": float("inf")}, "ensemble_k"),
    ({"ensemble_k": "0.01"}, "ensemble_k"), ({"ensemble_k": True}, "ensemble_k"),
])
def test_execution_config_refuses_bad_fields_naming_them(kwargs, field):
    from act_policy_node.core.execution import ExecutionConfig

    with pytest.raises(ValueError, match=field) as err:
        ExecutionConfig(**kwargs)
    assert "\n" not in str(err.value)


def test_make_executor_takes_a_config():
    from act_policy_node.core.execution import ExecutionConfig

    q = make_executor(ExecutionConfig("chunked", 3), chunk_size=4)
    assert isinstance(q, ChunkQueue) and q.n_action_steps == 3
    assert make_executor(ExecutionConfig(), 6).n_action_steps == 6
    e = make_executor(ExecutionConfig("temporal_ensemble", ensemble_k=0.2), 4)
    assert isinstance(e, TemporalEnsembler) and e.k == 0.2
    with pytest.raises(ValueError, match="n_action_steps"):
        make_executor(ExecutionConfig("chunked", 5), chunk_size=4)
