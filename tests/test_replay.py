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


def _sparse(reward: list[float], cap: int) -> rb.Replay:
    n = len(reward)
    tr = Transition(obs=jnp.arange(n, dtype=jnp.float32)[:, None], action=jnp.zeros((n, 3)),
                    reward=jnp.asarray(reward, jnp.float32), discount=jnp.zeros(n))
    return rb.add(rb.init(jax.tree_util.tree_map(lambda x: x[0], tr), capacity=cap), tr)


def test_positive_share_draws_the_mixture_with_its_weights():
    cap, alpha, beta, s = 16, 0.7, 0.4, 0.5
    reward = [0, 1, 0, 0, 0, 0, 1, 0, 0, 0]  # 2 successes among 10 stored
    buf = _sparse(reward, cap)
    pri = jnp.linspace(0.1, 2.0, 10)
    buf = rb.update_priorities(buf, jnp.arange(10), pri, 0.0)
    p = np.asarray(pri) ** alpha
    pos = np.asarray(reward) > 0
    expected = (1 - s) * p / p.sum() + s * np.where(pos, p, 0) / p[pos].sum()
    np.testing.assert_allclose(np.asarray(rb.probabilities(buf, alpha, s))[:10],
                               expected, rtol=1e-5)
    n = 200_000
    idx, _, w = rb.sample(buf, jax.random.PRNGKey(1), n, alpha, beta, positive_share=s)
    counts = np.bincount(np.asarray(idx), minlength=cap)
    assert counts[10:].sum() == 0
    freq = counts[:10] / n
    se = np.sqrt(expected * (1 - expected) / n)
    assert np.all(np.abs(freq - expected) < 5 * se + 1e-9), (freq, expected)
    assert abs(freq[pos].sum() - (s + (1 - s) * p[pos].sum() / p.sum())) < 0.01
    # weights correct towards the class-balanced T = (1 - s) / n + s [success] / n_pos
    target = (1 - s) / 10 + s * pos / pos.sum()
    np.testing.assert_allclose(np.asarray(rb.target_probabilities(buf, s))[:10], target,
                               rtol=1e-6)
    wexp = (target / expected) ** beta / (target / expected).max() ** beta
    np.testing.assert_allclose(np.asarray(w), wexp[np.asarray(idx)], rtol=1e-5)


def test_positive_share_weights_keep_the_rebalancing_at_beta_1():
    """At beta = 1 the weighted minibatch puts s + (1 - s) n_pos / n of the loss on the
    successes (the probe's half-success minibatches), not the buffer's base rate n_pos / n:
    weights towards uniform would undo the oversampling in expectation."""
    cap, s = 64, 0.5
    reward = np.zeros(50)
    reward[[3, 17, 40]] = 1  # 3 successes among 50 stored: base rate 6%
    buf = rb.update_priorities(_sparse(reward.tolist(), cap), jnp.arange(50),
                               jnp.linspace(0.05, 1.5, 50), 0.0)
    idx, batch, w = rb.sample(buf, jax.random.PRNGKey(3), 400_000, 0.7, 1.0, positive_share=s)
    w = np.asarray(w)
    share = float((w * np.asarray(batch.reward)).sum() / w.sum())
    assert abs(share - (s + (1 - s) * 3 / 50)) < 0.01, share
    assert 0 < w.min() and w.max() <= 1.0 + 1e-6


def test_positive_share_without_successes_or_zero_is_plain_per():
    buf = _sparse([0.0] * 6, 8)
    buf = rb.update_priorities(buf, jnp.arange(6), jnp.linspace(0.2, 1.2, 6), 0.0)
    key = jax.random.PRNGKey(2)
    plain = rb.sample(buf, key, 64, 0.7, 0.5)
    for s in (0.0, 0.5):  # no success stored: the mixture is P itself
        got = rb.sample(buf, key, 64, 0.7, 0.5, positive_share=s)
        for a, b in zip(jax.tree_util.tree_leaves(plain), jax.tree_util.tree_leaves(got),
                        strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(ValueError, match="positive_share"):
        rb.sample(buf, key, 4, 0.7, 0.5, positive_share=1.0)
