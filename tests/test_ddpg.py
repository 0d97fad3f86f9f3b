"""DDPG core: schedules, exploration, losses, vmap over seeds, and Pendulum-v1 (gymnax)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wce_mjx import ddpg
from wce_mjx.config import ConfigError, DDPGConfig, NetworkConfig
from wce_mjx.networks import make_networks
from wce_mjx.replay import Transition

# the paper's critic: these tests are about DDPG, on a toy image task with no camera
TINY = NetworkConfig(channels=(4, 4), kernels=(3, 3), hidden=(16, 16), critic="paper")


@dataclasses.dataclass(frozen=True)
class SpotTask:
    """A one-step image task: reward 1 when the action's (x, y) is within 0.3 of a spot that
    the 8x8 image shows (a bright pixel), so the optimum depends on the observation."""

    obs_shape: tuple = (8, 8, 4)
    action_dim: int = 3
    critic_output: str = "probability"
    periodic_dims: tuple = (2,)

    def reset(self, key, n):
        return jax.random.randint(key, (n, 2), 0, 8)

    def observe(self, carry):
        img = jnp.zeros((carry.shape[0], 8, 8, 4), jnp.uint8)
        return img.at[jnp.arange(carry.shape[0]), carry[:, 0], carry[:, 1], :].set(255)

    def step(self, carry, obs, action, key):
        spot = carry.astype(jnp.float32) / 3.5 - 1.0
        r = (jnp.linalg.norm(action[:, :2] - spot, axis=-1) < 0.3).astype(jnp.float32)
        n = action.shape[0]
        return self.reset(key, n), Transition(obs=obs, action=action, reward=r,
                                              discount=jnp.zeros(n))


SMALL = DDPGConfig(iterations=64, batch_size=16, buffer_size=64, prefill=16, num_envs=4,
                   per_beta_iters=32, eps_iters=32, sigma_iters=32, actor_shift_m=0.0)


def _trainer(cfg=SMALL):
    task = SpotTask()
    nets = make_networks(TINY, task.obs_shape, 3, "probability")
    return ddpg.make_trainer(cfg, nets, task)


def test_schedules_at_paper_iterations():
    cfg = DDPGConfig()
    want = {0: (1.0, 0.5, 0.4), 10_000: (0.525, 0.2575, 0.7), 20_000: (0.05, 0.015, 1.0),
            50_000: (0.05, 0.015, 1.0)}
    for t, (eps, sigma, beta) in want.items():
        s = ddpg.schedules(cfg, jnp.asarray(t))
        assert float(s["eps"]) == pytest.approx(eps, abs=1e-6)
        assert float(s["sigma"]) == pytest.approx(sigma, abs=1e-6)
        assert float(s["beta"]) == pytest.approx(beta, abs=1e-6)


def test_exploration():
    key = jax.random.PRNGKey(0)
    a = jnp.tile(jnp.array([[0.95, -0.2, 0.99]]), (20_000, 1))
    out = ddpg.explore(key, a, jnp.asarray(1.0), jnp.asarray(0.5), (2,))
    assert bool(jnp.all(jnp.abs(out) <= 1.0))
    greedy = ddpg.explore(key, a, jnp.asarray(0.0), jnp.asarray(0.5), (2,))
    np.testing.assert_array_equal(np.asarray(greedy), np.asarray(a))
    # x near the edge: about half the Gaussian samples leave [-1, 1] and are redrawn uniformly,
    # so x's mean falls well below 0.95; yaw wraps instead of being redrawn
    assert float(out[:, 0].mean()) < 0.7
    mixed = ddpg.explore(key, a, jnp.asarray(0.3), jnp.asarray(0.5), (2,))
    frac_changed = float(jnp.mean(jnp.any(mixed != a, axis=-1)))
    assert frac_changed == pytest.approx(0.3, abs=0.02)
    # wrap: a small sigma keeps x, y but crosses yaw over +1 -> near -1
    tiny = ddpg.explore(key, a, jnp.asarray(1.0), jnp.asarray(0.02), (2,))
    assert float(jnp.mean(tiny[:, 2] < 0)) > 0.2


def test_update_lowers_critic_loss_on_fixed_batch():
    tr = _trainer(dataclasses.replace(SMALL, per_alpha=0.0))
    state = jax.jit(tr.init)(jax.random.PRNGKey(0))
    batch = jax.tree_util.tree_map(lambda x: x[:16], state.replay.data)
    y = tr.td_target(state.agent, batch)
    w = jnp.ones(16)
    loss0 = tr.critic_loss(state.agent.critic, batch, y, w)[0]
    agent, replay = state.agent, state.replay
    upd = jax.jit(tr.update)
    for i in range(20):
        agent, replay, _ = upd(agent, replay, jax.random.PRNGKey(i), jnp.asarray(i))
    loss1 = tr.critic_loss(agent.critic, batch, y, w)[0]
    assert float(loss1) < float(loss0)


def test_actor_loss_ascends_the_critic():
    tr = _trainer()
    state = jax.jit(tr.init)(jax.random.PRNGKey(1))
    obs = state.replay.data.obs[:16]
    agent = state.agent
    for _ in range(30):
        g = jax.grad(tr.actor_loss)(agent.actor, agent.critic, obs)
        upd, opt = tr.actor_tx.update(g, agent.actor_opt, agent.actor)
        import optax

        agent = agent.replace(actor=optax.apply_updates(agent.actor, upd), actor_opt=opt)
    q0 = tr.nets.critic(state.agent.critic, obs, tr.nets.actor(state.agent.actor, obs))
    q1 = tr.nets.critic(state.agent.critic, obs, tr.nets.actor(agent.actor, obs))
    assert float(q1.mean()) > float(q0.mean())


def test_actor_objective_probability_scales_the_logit_gradient_by_the_sigmoid_slope():
    """On one state, d(-Q)/d(actor) = sigmoid'(logit) * d(-logit)/d(actor): where the critic
    is sure of failure (Q ~ 0) the probability objective barely moves the actor."""
    pure = dataclasses.replace(SMALL, actor_preact_l2=0.0)  # the objectives alone
    logit_tr = _trainer(dataclasses.replace(pure, actor_objective="logit"))
    prob_tr = _trainer(dataclasses.replace(pure, actor_objective="probability"))
    state = jax.jit(logit_tr.init)(jax.random.PRNGKey(2))
    obs = state.replay.data.obs[:1]
    agent = state.agent
    g_logit = jax.grad(logit_tr.actor_loss)(agent.actor, agent.critic, obs)
    g_prob = jax.grad(prob_tr.actor_loss)(agent.actor, agent.critic, obs)
    a = logit_tr.nets.actor(agent.actor, obs)
    q = float(logit_tr.nets.critic(agent.critic, obs, a)[0])
    assert 0.0 < q < 1.0
    assert float(prob_tr.actor_loss(agent.actor, agent.critic, obs)) == pytest.approx(-q, rel=1e-5)
    for x, y in zip(jax.tree_util.tree_leaves(g_logit), jax.tree_util.tree_leaves(g_prob),
                    strict=True):
        np.testing.assert_allclose(np.asarray(y), q * (1 - q) * np.asarray(x), rtol=1e-4,
                                   atol=1e-9)


def test_actor_preact_l2_adds_the_preactivation_penalty_and_unsaturates_the_actor():
    """actor_preact_l2 adds c * mean |u|^2 (u before the tanh); from a saturated actor, whose
    tanh passes almost no critic gradient, its updates bring the actions back inside."""
    fast = dataclasses.replace(SMALL, actor_lr=1e-2, actor_preact_l2=0.0)
    plain, pen = _trainer(fast), _trainer(dataclasses.replace(fast, actor_preact_l2=0.01))
    state = jax.jit(plain.init)(jax.random.PRNGKey(3))
    obs = state.replay.data.obs[:16]
    agent = state.agent
    u = plain.nets.actor_preactivation(agent.actor, obs)
    np.testing.assert_allclose(np.asarray(plain.nets.actor(agent.actor, obs)),
                               np.tanh(np.asarray(u)), rtol=1e-6)
    big = _trainer(dataclasses.replace(fast, actor_preact_l2=1e4))  # float32: no cancellation
    extra = float(big.actor_loss(agent.actor, agent.critic, obs)
                  - plain.actor_loss(agent.actor, agent.critic, obs))
    assert extra == pytest.approx(1e4 * float(jnp.mean(jnp.sum(u ** 2, -1))), rel=1e-4)
    # saturate: push the output bias far out, so every action is at a corner
    head = agent.actor["head"]["params"]
    last = sorted(k for k in head if k.startswith("Dense"))[-1]
    sat = jax.tree_util.tree_map(lambda x: x, agent.actor)
    sat["head"]["params"][last]["bias"] = jnp.full_like(head[last]["bias"], 4.0)
    import optax

    def run(tr):
        def step(carry, _):
            p, opt = carry
            g = jax.grad(tr.actor_loss)(p, agent.critic, obs)
            upd, opt = tr.actor_tx.update(g, opt, p)
            return (optax.apply_updates(p, upd), opt), None

        (p, _), _ = jax.jit(lambda p: jax.lax.scan(step, (p, tr.actor_tx.init(p)), None,
                                                   length=100))(sat)
        return float(ddpg.saturated_share(tr.nets.actor(p, obs)))

    assert float(ddpg.saturated_share(plain.nets.actor(sat, obs))) == 1.0
    assert run(plain) == 1.0  # the critic's gradient alone cannot get out of the corner
    assert run(pen) == 0.0


def test_chunk_reports_the_actors_saturation():
    tr = _trainer()
    state = jax.jit(tr.init)(jax.random.PRNGKey(0))
    _, m = jax.jit(lambda s: tr.chunk(s, 2))(state)
    sat = np.asarray(m["actor_saturated"])
    assert sat.shape == (2,) and np.all((sat >= 0) & (sat <= 1))
    # an actor whose last layer is scaled up sits in the corners of the action box
    big = jax.tree_util.tree_map(lambda x: 1e4 * x, state.agent.actor)
    _, m = jax.jit(lambda s: tr.chunk(s, 1))(state.replace(agent=state.agent.replace(actor=big)))
    assert float(m["actor_saturated"][0]) == 1.0


def test_prefill_not_a_multiple_of_num_envs_fills_exactly():
    tr = _trainer(dataclasses.replace(SMALL, prefill=6))  # 1 round of 4, then 2 of 4
    state = jax.jit(tr.init)(jax.random.PRNGKey(0))
    assert int(state.replay.size) == 6 and int(state.replay.insert) == 6


def test_chunk_runs_and_counts_iterations():
    tr = _trainer()
    state = jax.jit(tr.init)(jax.random.PRNGKey(0))
    assert int(state.replay.size) == SMALL.prefill
    state, m = jax.jit(lambda s: tr.chunk(s, 4))(state)
    assert int(state.iteration) == 4 * SMALL.num_envs
    assert int(state.replay.size) == SMALL.prefill + 4 * SMALL.num_envs
    assert m["critic_loss"].shape == (4,)
    assert np.all(np.isfinite(np.asarray(m["critic_loss"])))


def test_positive_share_feeds_the_critic_more_successes():
    """positive_share 0.5: about half of each minibatch are stored successes (reward 1)."""
    shares = {}
    for share in (0.0, 0.5):
        tr = _trainer(dataclasses.replace(SMALL, positive_share=share))
        state = jax.jit(tr.init)(jax.random.PRNGKey(0))
        stored = float(jnp.mean(state.replay.data.reward[:SMALL.prefill]))
        assert 0 < stored < 0.5, stored  # the prefill holds a few successes
        state, m = jax.jit(lambda s, tr=tr: tr.chunk(s, 8))(state)
        assert np.all(np.isfinite(np.asarray(m["critic_loss"])))
        shares[share] = float(np.mean(np.asarray(m["batch_reward"])))
    assert shares[0.5] > 0.45 and shares[0.5] > shares[0.0] + 0.15, shares


@pytest.mark.parametrize("share", [0.0, 0.5])
def test_seed_vmap_equals_separate_runs(share):
    tr = _trainer(dataclasses.replace(SMALL, positive_share=share))
    keys = jnp.stack([jax.random.PRNGKey(s) for s in (3, 4, 5)])
    run = jax.jit(jax.vmap(lambda k: tr.chunk(tr.init(k), 3)[0]))
    many = run(keys)
    one = run(keys[1:2])
    for a, b in zip(jax.tree_util.tree_leaves(many.agent),
                    jax.tree_util.tree_leaves(one.agent), strict=True):
        np.testing.assert_allclose(np.asarray(a[1]), np.asarray(b[0]), rtol=1e-5, atol=1e-6)


def test_seed_groups_equal_vmap_over_all_seeds():
    """train.ddpg_chunk with update groups of 2 (simulation batched over all 4 seeds, updates
    lax.map over vmapped pairs) = the chunk vmapped over all seeds; same for over_seeds."""
    from wce_mjx.train import ddpg_chunk, over_seeds

    tr = _trainer()
    keys = jnp.stack([jax.random.PRNGKey(s) for s in (3, 4, 5, 6)])
    states = jax.jit(jax.vmap(tr.init))(keys)
    ref, m_ref = jax.jit(ddpg_chunk(tr, 3, 4, 0))(states)
    got, m_got = jax.jit(ddpg_chunk(tr, 3, 4, 2))(states)
    for a, b in zip(jax.tree_util.tree_leaves((ref, m_ref)), jax.tree_util.tree_leaves(
            (got, m_got)), strict=True):
        assert a.shape == b.shape
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    f = lambda x: jnp.sum(jnp.sin(x) * x)  # noqa: E731
    xs = jnp.arange(12.0).reshape(4, 3)
    np.testing.assert_allclose(np.asarray(jax.jit(over_seeds(f, 4, 2))(xs)),
                               np.asarray(jax.vmap(f)(xs)), rtol=1e-6)


def test_bad_settings_named_by_validate():
    SMALL.validate()
    with pytest.raises(ConfigError, match="batch_size"):
        dataclasses.replace(SMALL, batch_size=65).validate()
    with pytest.raises(ConfigError, match="prefill"):
        dataclasses.replace(SMALL, prefill=65).validate()
    with pytest.raises(ConfigError, match="actor_lr"):
        dataclasses.replace(SMALL, actor_lr=0.0).validate()
    with pytest.raises(ConfigError, match="num_envs"):
        dataclasses.replace(SMALL, num_envs=0).validate()
    with pytest.raises(ConfigError, match="actor_objective"):
        dataclasses.replace(SMALL, actor_objective="q").validate()
    with pytest.raises(ConfigError, match="actor_preact_l2"):
        dataclasses.replace(SMALL, actor_preact_l2=-1.0).validate()
    for share in (-0.1, 1.0):
        with pytest.raises(ConfigError, match="positive_share"):
            dataclasses.replace(SMALL, positive_share=share).validate()


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_pendulum_v1_gymnax(seed):
    """The DDPG core on a peer environment: gymnax Pendulum-v1, mean return > -250 over 32
    episodes, at two seeds. 12,000 iterations: at 6,000 most seeds had not yet learned (the
    learned policy returns about -130, an unlearned one -300 to -760)."""
    from tests.pendulum import train_and_evaluate

    ret = train_and_evaluate(seed, iterations=12_000)
    assert ret > -250.0, ret
