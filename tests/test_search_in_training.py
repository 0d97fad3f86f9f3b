"""Search inside training (search_in_training: off / explore / distill / both)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from wce_mjx import ddpg, search
from wce_mjx.config import ConfigError, SearchConfig
from wce_mjx.networks import make_networks

from .test_ddpg import SMALL, TINY, SpotTask

FAST_SEARCH = SearchConfig(population=16, elites=4)


def _trainer(**kw):
    task = SpotTask()
    cfg = dataclasses.replace(SMALL, **{"train_search": FAST_SEARCH, **kw})
    return ddpg.make_trainer(cfg, make_networks(TINY, task.obs_shape, 3), task)


def _run(tr, rounds=3):
    return jax.jit(lambda k: tr.chunk(tr.init(k), rounds))(jax.random.PRNGKey(0))


@pytest.mark.parametrize("mode", ["explore", "distill", "both"])
def test_each_mode_trains_end_to_end(mode):
    state, m = _run(_trainer(search_in_training=mode))
    assert int(state.iteration) == 3 * SMALL.num_envs
    assert np.all(np.isfinite(np.asarray(m["critic_loss"])))
    assert np.all(np.isfinite(np.asarray(m["actor_loss"])))
    assert ("distill_loss" in m) == (mode in ("distill", "both"))


def test_off_is_the_paper_trainer(monkeypatch):
    """'off' never traces the search and is the default trainer bit for bit (the same
    program); 'distill' at weight 0 trains the same networks (another program, so equal up to
    float32 rounding: XLA may order its sums differently); 'explore' changes the collected
    actions."""
    def boom(*a, **k):
        raise AssertionError("search traced with search_in_training=off")

    ref, _ = _run(_trainer())
    with monkeypatch.context() as mp:
        mp.setattr(search, "search_critic_unchecked", boom)
        off, _ = _run(_trainer(search_in_training="off"))
    zero, _ = _run(_trainer(search_in_training="distill", distill_weight=0.0))
    for a, b, c in zip(jax.tree_util.tree_leaves(ref.agent), jax.tree_util.tree_leaves(off.agent),
                       jax.tree_util.tree_leaves(zero.agent), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_allclose(np.asarray(a), np.asarray(c), rtol=1e-6, atol=1e-9)
    explore, _ = _run(_trainer(search_in_training="explore"))
    assert not np.array_equal(np.asarray(explore.replay.data.action),
                              np.asarray(ref.replay.data.action))


def test_distill_term_pulls_actor_to_target():
    tr = _trainer(search_in_training="distill", distill_weight=10.0)
    state = jax.jit(tr.init)(jax.random.PRNGKey(1))
    obs = state.replay.data.obs[:16]
    target = jnp.tile(jnp.array([[0.5, -0.5, 0.25]]), (16, 1))
    actor, opt = state.agent.actor, state.agent.actor_opt

    def dist(p):
        return float(tr.distill_loss(tr.nets.actor(p, obs), target))

    before = dist(actor)
    step = jax.jit(lambda p: jax.grad(tr.actor_loss)(p, state.agent.critic, obs, target))
    for _ in range(100):
        upd, opt = tr.actor_tx.update(step(actor), opt, actor)
        actor = optax.apply_updates(actor, upd)
    assert dist(actor) < 0.5 * before


def test_distill_loss_wraps_yaw():
    tr = _trainer()
    a = jnp.array([[0.0, 0.0, 0.99]])
    t = jnp.array([[0.0, 0.0, -0.99]])  # the same grasp, up to the half turn
    assert float(tr.distill_loss(a, t)) == pytest.approx(0.02**2, abs=1e-6)


@pytest.mark.parametrize("kw,field", [
    ({"search_in_training": "sometimes"}, "search_in_training"),
    ({"distill_weight": -1.0}, "distill_weight"),
    ({"train_search": SearchConfig(population=4, elites=9)}, "train_search.elites"),
    ({"train_search": SearchConfig(temperature=0.0)}, "train_search.temperature"),
])
def test_invalid_values_named_by_validate(kw, field):
    with pytest.raises(ConfigError, match=field):
        dataclasses.replace(SMALL, **{"train_search": FAST_SEARCH, **kw}).validate()
