"""Prioritized experience replay on device, as pure functions on a buffer pytree.

Schaul et al. (2016), proportional variant, with a FIFO ring of fixed capacity:
- a new transition enters at the current maximum priority;
- transition i is drawn with probability P(i) = p_i^alpha / sum_k p_k^alpha (with replacement),
  by an inverse-CDF categorical draw over a cumulative sum of the priorities (no sum tree: at
  1024 entries the cumulative sum is one small scan on device);
- its importance weight is w_i = (n * P(i))^-beta, divided by the largest weight any stored
  transition could get, max_k w_k = (n * min_k P(k))^-beta, so weights lie in (0, 1];
- after an update, p_i = |TD error_i| + eps.
Optionally (`positive_share` s > 0; not in the paper, 0 = the paper) the draw is from the
mixture (1 - s) P + s P_pos, P_pos being P restricted to the stored transitions with reward
> 0 (the successes of a sparse-reward task) and renormalised, so that about a share s of each
minibatch are successes. This rebalances the classes, and the importance weights keep the
rebalancing: they correct the draw towards the class-balanced distribution
T(i) = (1 - s) / n + s [reward_i > 0] / n_pos (uniform within each class), not towards the
uniform 1 / n, i.e. w_i = (T(i) / P_mix(i))^beta over its largest value. (Weights towards
1 / n would undo the rebalancing in expectation once beta reaches 1: the loss would again be
the buffer's ~1.5% successes, only with less variance.) With beta = 1 the expected weighted
loss is T's: a share s + (1 - s) n_pos / n of it on successes, the minibatches of
`python -m wce_mjx.lab.probe --success_share s`. With no success stored, the draw and weights
are P's.
Everything here is jit-able and vmaps over a leading seed axis.
"""

from __future__ import annotations

from typing import Any

import chex
import flax.struct
import jax
import jax.numpy as jnp


@flax.struct.dataclass
class Transition:
    """One step. Leading axes are batch axes. `next_obs` is None for one-step tasks."""

    obs: jax.Array  # [..., *obs_shape]
    action: jax.Array  # float32 [..., d]
    reward: jax.Array  # float32 [...]
    discount: jax.Array  # float32 [...]: gamma * (1 - terminal); 0 for one-step episodes
    next_obs: Any = None  # [..., *obs_shape] or None


@flax.struct.dataclass
class Replay:
    data: Transition  # every leaf has a leading [capacity] axis
    priority: jax.Array  # float32 [capacity], p_i (0 for empty slots)
    max_priority: jax.Array  # float32 []
    insert: jax.Array  # int32 [], next slot to write (FIFO ring)
    size: jax.Array  # int32 [], number of filled slots

    @property
    def capacity(self) -> int:
        return self.priority.shape[-1]


def init(example: Transition, capacity: int) -> Replay:
    """An empty buffer whose slots have the shapes and dtypes of one `example` transition."""
    if capacity < 1:
        raise ValueError(f"capacity must be >= 1, got {capacity}")
    data = jax.tree_util.tree_map(
        lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype), example)
    return Replay(data=data, priority=jnp.zeros((capacity,), jnp.float32),
                  max_priority=jnp.ones((), jnp.float32), insert=jnp.zeros((), jnp.int32),
                  size=jnp.zeros((), jnp.int32))


def add(replay: Replay, batch: Transition) -> Replay:
    """Append n transitions (leading axis n <= capacity) at the maximum priority, FIFO."""
    n = jax.tree_util.tree_leaves(batch)[0].shape[0]
    cap = replay.capacity
    if n > cap:
        raise ValueError(f"cannot add {n} transitions to a buffer of capacity {cap}")
    chex.assert_tree_shape_prefix(batch, (n,))
    idx = (replay.insert + jnp.arange(n)) % cap
    data = jax.tree_util.tree_map(lambda buf, x: buf.at[idx].set(x.astype(buf.dtype)),
                                  replay.data, batch)
    priority = replay.priority.at[idx].set(replay.max_priority)
    return replay.replace(data=data, priority=priority, insert=(replay.insert + n) % cap,
                          size=jnp.minimum(replay.size + n, cap))


def _logits(replay: Replay, alpha: float | jax.Array) -> jax.Array:
    """alpha * log p_i for filled slots, -inf for empty ones; float32 [capacity]."""
    filled = jnp.arange(replay.capacity) < replay.size
    return jnp.where(filled, alpha * jnp.log(jnp.maximum(replay.priority, 1e-30)), -jnp.inf)


def probabilities(replay: Replay, alpha: float | jax.Array,
                  positive_share: float = 0.0) -> jax.Array:
    """The distribution `sample` draws from, float32 [capacity] (0 for empty slots):
    P(i) = p_i^alpha / sum_k p_k^alpha over filled slots, or with positive_share s > 0 the
    mixture (1 - s) P + s P_pos (module docstring)."""
    logits = _logits(replay, alpha)
    probs = jax.nn.softmax(logits)
    if positive_share > 0:  # a static config value: no branch inside jit
        positive = (replay.data.reward > 0) & (logits > -jnp.inf)
        probs_pos = jax.nn.softmax(jnp.where(positive, logits, -jnp.inf))
        mixed = (1.0 - positive_share) * probs + positive_share * probs_pos
        probs = jnp.where(jnp.any(positive), mixed, probs)
    return probs


def target_probabilities(replay: Replay, positive_share: float) -> jax.Array:
    """T, float32 [capacity]: the distribution the importance weights correct towards (0 for
    empty slots): (1 - s) / n + s [reward > 0] / n_pos, or 1 / n with no success stored."""
    filled = jnp.arange(replay.capacity) < replay.size
    positive = (replay.data.reward > 0) & filled
    n = jnp.maximum(replay.size, 1).astype(jnp.float32)
    n_pos = jnp.sum(positive).astype(jnp.float32)
    balanced = (1.0 - positive_share) / n + positive_share * positive / jnp.maximum(n_pos, 1.0)
    return jnp.where(filled, jnp.where(n_pos > 0, balanced, 1.0 / n), 0.0)


def sample(replay: Replay, key: chex.PRNGKey, batch_size: int, alpha: float | jax.Array,
           beta: float | jax.Array,
           positive_share: float = 0.0) -> tuple[jax.Array, Transition, jax.Array]:
    """Draw batch_size transitions (with replacement) -> (indices int32[B], batch, weights[B])."""
    if not 0 <= positive_share < 1:
        raise ValueError(f"positive_share must be in [0, 1), got {positive_share}")
    filled = jnp.arange(replay.capacity) < replay.size
    probs = probabilities(replay, alpha, positive_share)
    # Inverse-CDF draw: O(capacity + B log capacity), unlike Gumbel-max's O(B * capacity).
    cdf = jnp.cumsum(probs)
    u = jax.random.uniform(key, (batch_size,), maxval=cdf[-1])
    idx = jnp.minimum(jnp.searchsorted(cdf, u, side="right"), replay.size - 1)
    n = replay.size.astype(jnp.float32)
    # the paper's: towards uniform 1 / n, over the largest weight (n * min P)^-beta
    p_min = jnp.min(jnp.where(filled, probs, jnp.inf))
    weights = (n * probs[idx]) ** (-beta) / (n * p_min) ** (-beta)
    if positive_share > 0:  # towards the class-balanced T (module docstring), if any success
        ratio = jnp.where(filled, target_probabilities(replay, positive_share)
                          / jnp.maximum(probs, 1e-30), 0.0)
        balanced = (ratio[idx] / jnp.max(ratio)) ** beta
        weights = jnp.where(jnp.any((replay.data.reward > 0) & filled), balanced, weights)
    batch = jax.tree_util.tree_map(lambda x: x[idx], replay.data)
    return idx.astype(jnp.int32), batch, weights.astype(jnp.float32)


def update_priorities(replay: Replay, idx: jax.Array, td_abs: jax.Array,
                      eps: float | jax.Array) -> Replay:
    """Set p_i = |TD error| + eps for the sampled indices and track the maximum priority."""
    chex.assert_equal_shape([idx, td_abs])
    new = jnp.abs(td_abs).astype(jnp.float32) + eps
    priority = replay.priority.at[idx].set(new)
    return replay.replace(priority=priority,
                          max_priority=jnp.maximum(replay.max_priority, jnp.max(new)))
