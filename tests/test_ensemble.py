"""An ensemble critic (NetworkConfig.critic_ensemble, not in the paper): K members of one
critic on a leading parameter axis, their mean as Q, and the search that scores their lower
bound (SearchConfig.kappa) and keeps the actor's action unless beaten (anchor_kappa)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wce_mjx import ddpg, search, task
from wce_mjx.config import CameraConfig, EnvConfig, NetworkConfig, SearchConfig
from wce_mjx.networks import make_networks

ENV = EnvConfig(camera=CameraConfig(image_size=32, fovy_deg=24.0))
SMALL = NetworkConfig(channels=(8, 8, 8, 8), hidden=(16, 8), crop_px=8)


def _nets(k: int, critic: str = "glimpse"):
    cfg = dataclasses.replace(SMALL, critic=critic, critic_ensemble=k)
    return make_networks(cfg, task.obs_shape(ENV), task.ACTION_DIM, task.CRITIC_OUTPUT, ENV)


def _data(b: int = 5):
    k1, k2 = jax.random.split(jax.random.PRNGKey(3))
    obs = jax.random.randint(k1, (b, 32, 32, 4), 0, 255).astype(jnp.uint8)
    return obs, jax.random.uniform(k2, (b, 3), minval=-1, maxval=1)


@pytest.mark.parametrize("critic", ["glimpse", "paper"])
def test_members_are_stacked_critics_and_q_is_their_mean(critic):
    one, three = _nets(1, critic), _nets(3, critic)
    _, c1 = one.init(jax.random.PRNGKey(0))
    _, c3 = three.init(jax.random.PRNGKey(0))
    for x, y in zip(jax.tree_util.tree_leaves(c3), jax.tree_util.tree_leaves(c1), strict=True):
        assert x.shape == (3, *y.shape)
    first = jax.tree_util.tree_leaves(c3)[-1]
    assert not np.allclose(first[0], first[1])  # independent initialisations
    obs, a = _data()
    members = three.critic_members(c3, obs, a)
    assert members.shape == (3, 5)
    np.testing.assert_allclose(three.critic(c3, obs, a), members.mean(0), rtol=1e-6)
    for k in range(3):  # member k is a single critic with member k's parameters
        ck = jax.tree_util.tree_map(lambda x, k=k: x[k], c3)
        np.testing.assert_allclose(members[k], one.critic(ck, obs, a), rtol=1e-5, atol=1e-6)
    assert one.critic_members(c1, obs, a).shape == (1, 5)


@pytest.mark.parametrize("critic", ["glimpse", "paper"])
def test_search_scores_the_lower_bound(critic):
    """The factored ensemble search equals the naive one (whole critic per sample) on the
    same noise, at kappa 0 (the members' mean) and kappa 2; one critic's std is 0, so its
    kappa changes nothing."""
    nets = _nets(3, critic)
    _, c = nets.init(jax.random.PRNGKey(1))
    obs, start = _data()
    key = jax.random.PRNGKey(9)
    for kappa in (0.0, 2.0):
        cfg = SearchConfig(population=16, kappa=kappa)
        a, q = search.search_critic(nets, c, obs, start, key, cfg)
        a_ref, q_ref = search.search_critic_naive(nets, c, obs, start, key, cfg)
        np.testing.assert_allclose(a, a_ref, atol=1e-5)
        np.testing.assert_allclose(q, q_ref, atol=1e-5)
        bound = search.lower_bound(nets.critic_members(c, obs, a), kappa)
        np.testing.assert_allclose(q, bound, atol=1e-5)
    single = _nets(1, critic)
    _, c1 = single.init(jax.random.PRNGKey(1))
    plain = search.search_critic(single, c1, obs, start, key, SearchConfig(population=16))
    lcb = search.search_critic(single, c1, obs, start, key,
                               SearchConfig(population=16, kappa=2.0))
    np.testing.assert_array_equal(plain[0], lcb[0])


def test_anchor_keeps_the_actor_unless_the_search_is_confidently_better():
    nets = _nets(3)
    _, c = nets.init(jax.random.PRNGKey(2))
    obs, start = _data(8)
    key = jax.random.PRNGKey(4)
    free, _ = search.search_critic(nets, c, obs, start, key, SearchConfig(population=16))
    assert not np.allclose(free, start)
    for anchor in (0.5, 1e6):
        kept, _ = search.search_critic(nets, c, obs, start, key,
                                       SearchConfig(population=16, anchor_kappa=anchor))
        m_free = nets.critic_members(c, obs, free)
        m_start = nets.critic_members(c, obs, start)
        better = np.asarray(search.lower_bound(m_free, anchor)
                            > search.lower_bound(m_start, anchor))
        np.testing.assert_allclose(kept, np.where(better[:, None], free, start), atol=1e-6)
        if anchor == 1e6:  # the gate then ranks by the members' spread alone
            s_free, s_start = (np.asarray(jnp.std(m, axis=0)) for m in (m_free, m_start))
            np.testing.assert_array_equal(better, s_free < s_start)


def test_ddpg_trains_each_member_on_its_bootstrap_share():
    """One critic loss over an ensemble: the sum of the members' own masked losses; q and
    the TD error are the members' mean."""
    from wce_mjx.replay import Transition

    nets = _nets(3)
    _, c = nets.init(jax.random.PRNGKey(5))
    obs, a = _data(6)
    batch = Transition(obs=obs, action=a, reward=jnp.array([1, 0, 1, 0, 0, 1], jnp.float32),
                       discount=jnp.zeros(6))
    w = jnp.ones(6)
    mask = jnp.array([[1, 1, 0, 0, 1, 1], [0, 1, 1, 1, 0, 1], [1, 0, 1, 0, 1, 0]], jnp.float32)
    loss, (q, td) = ddpg.critic_loss(c, nets, batch, batch.reward, w, mask)
    single = _nets(1)
    want = 0.0
    for k in range(3):
        ck = jax.tree_util.tree_map(lambda x, k=k: x[k], c)
        lk, _ = ddpg.critic_loss(ck, single, batch, batch.reward, w * mask[k])
        want += float(lk)
    assert float(loss) == pytest.approx(want, rel=1e-5)
    np.testing.assert_allclose(q, nets.critic(c, obs, a), rtol=1e-5)
    g = jax.grad(lambda p: ddpg.critic_loss(p, nets, batch, batch.reward, w, mask)[0])(c)
    assert all(np.all(np.isfinite(x)) for x in jax.tree_util.tree_leaves(g))


def test_q_per_state_is_the_members_mean():
    nets = _nets(3, "paper")
    _, c = nets.init(jax.random.PRNGKey(6))
    obs, _ = _data(4)
    acts = jax.random.uniform(jax.random.PRNGKey(7), (4, 6, 3), minval=-1, maxval=1)
    q = nets.q_per_state(c, obs, acts)
    want = jnp.stack([nets.critic(c, jnp.broadcast_to(obs[i], (6, *obs.shape[1:])), acts[i])
                      for i in range(4)])
    np.testing.assert_allclose(q, want, rtol=1e-5, atol=1e-6)


def test_an_ensemble_run_trains_loads_and_gets_its_table_row(tmp_path):
    """A tiny run with 2 critic members: trained a chunk, reloaded from its checkpoint, and
    Table I's default rows are the paper's plus DDPG-WCE-LCB, whose search scores the
    members' lower bound."""
    from tests.conftest import tiny_cfg
    from wce_mjx import evaluate, params, train

    cfg = tiny_cfg(net=dataclasses.replace(tiny_cfg().net, critic_ensemble=2),
                   ddpg=dataclasses.replace(tiny_cfg().ddpg, critic_bootstrap=0.5),
                   train_sl=False, eval_every=0, checkpoint_every=16)
    run = tmp_path / "ens"
    train.train(cfg, run, max_chunks=1)
    loaded = params.load(run)
    assert jax.tree_util.tree_leaves(loaded["critic"])[0].shape[:2] == (1, 2)  # [S, K, ...]
    assert evaluate.table_approaches(loaded["nets"])[-1] == "DDPG-WCE-LCB"
    env, nets, p, _ = evaluate.load(str(run))
    from wce_mjx.config import EvalConfig

    r = evaluate.evaluate(env, nets, p, EvalConfig(episodes=1, lcb_kappa=1.0),
                          ("DDPG-WCE", "DDPG-WCE-LCB"), progress=False)
    assert r["DDPG-WCE-LCB"].shape == (1, 18) and set(np.unique(r["DDPG-WCE-LCB"])) <= {0, 1}


def test_progress_search_of_an_ensemble_is_chunked_on_a_cpu():
    """The progress evaluation's search of an ensemble goes in chunks that bound states x
    members on a CPU (an unchunked one ran out of 24 GB); one critic's is unchanged."""
    from wce_mjx import evaluator
    from wce_mjx.config import EvalConfig

    assert jax.default_backend() == "cpu"
    assert evaluator.progress_search_chunk(_nets(1)) == EvalConfig().search_chunk
    five = evaluator.progress_search_chunk(_nets(5))
    assert five * 5 <= evaluator.CPU_SEARCH_MEMBERS < (five + 1) * 5
