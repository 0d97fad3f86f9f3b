"""Prioritized replay: FIFO, sampling frequencies p^alpha / sum, importance weights."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wce_mjx import replay as rb
from wce_mjx.replay import Transition


def _tr(n: int, start: int = 0) -> Transition:
    v = jnp.arange(start, start + n, dtype=jnp.float32)
    return Transition(obs=jnp.tile(v[:, None], (1, 2)), action=jnp.zeros((n, 3)), reward=v,
                      discount=jnp.zeros(n))


def test_fifo_and_max_priority():
    buf = rb.init(jax.tree_util.tree_map(lambda x: x[0], _tr(1)), capacity=8)
    buf = rb.add(buf, _tr(5))
    assert int(buf.size) == 5 and int(buf.insert) == 5
    buf = rb.update_priorities(buf, jnp.array([0, 1]), jnp.array([3.0, 0.5]), 0.0)
    assert float(buf.max_priority) == 3.0
    buf = rb.add(buf, _tr(5, start=100))  # wraps: slots 5, 6, 7, 0, 1
    assert int(buf.size) == 8 and int(buf.insert) == 2
    np.testing.assert_array_equal(np.asarray(buf.data.reward),
                                  [103, 104, 2, 3, 4, 100, 101, 102])
    # new entries enter at the current max priority
    np.testing.assert_allclose(np.asarray(buf.priority)[[0, 1, 5, 6, 7]], 3.0)


def test_sampling_frequencies_and_weights():
    cap, alpha, beta = 16, 0.7, 0.4
    buf = rb.init(jax.tree_util.tree_map(lambda x: x[0], _tr(1)), capacity=cap)
    buf = rb.add(buf, _tr(10))  # 10 of 16 slots filled
    pri = jnp.linspace(0.1, 2.0, 10)
    buf = rb.update_priorities(buf, jnp.arange(10), pri, 0.0)
    p = np.asarray(pri) ** alpha
    expected = p / p.sum()
    n = 200_000
    idx, batch, w = rb.sample(buf, jax.random.PRNGKey(0), n, alpha, beta)
    counts = np.bincount(np.asarray(idx), minlength=cap)
    assert counts[10:].sum() == 0  # never an empty slot
    freq = counts[:10] / n
    # binomial standard error per bin; 5 sigma
    se = np.sqrt(expected * (1 - expected) / n)
    assert np.all(np.abs(freq - expected) < 5 * se + 1e-9), (freq, expected)
    np.testing.assert_allclose(np.asarray(batch.reward), np.asarray(idx).astype(float))
    # w_i = (N P(i))^-beta / max_k (N P(k))^-beta
    wexp = (10 * expected) ** (-beta) / (10 * expected.min()) ** (-beta)
    np.testing.assert_allclose(np.asarray(w), wexp[np.asarray(idx)], rtol=1e-5)
    assert float(w.max()) <= 1.0 + 1e-6


def test_probabilities_sum_to_one_and_alpha_zero_is_uniform():
    buf = rb.init(jax.tree_util.tree_map(lambda x: x[0], _tr(1)), capacity=8)
    buf = rb.add(buf, _tr(4))
    buf = rb.update_priorities(buf, jnp.arange(4), jnp.array([1.0, 2.0, 3.0, 4.0]), 0.0)
    p = rb.probabilities(buf, 0.7)
    assert float(p.sum()) == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(np.asarray(rb.probabilities(buf, 0.0))[:4], 0.25, rtol=1e-6)


def test_add_too_many_rejected():
    buf = rb.init(jax.tree_util.tree_map(lambda x: x[0], _tr(1)), capacity=4)
    with pytest.raises(ValueError, match="capacity"):
        rb.add(buf, _tr(5))
