"""gymnax's Pendulum-v1 as a DDPG task (`wce_mjx.ddpg.Task`): the DDPG core checked on a
peer environment nobody here wrote (tests/test_ddpg.py)."""

from __future__ import annotations

import dataclasses
from typing import Any

import chex
import jax
import jax.numpy as jnp

from wce_mjx.replay import Transition


@dataclasses.dataclass(frozen=True)
class PendulumTask:
    """gymnax Pendulum-v1 (a peer environment nobody here wrote); actions [-1, 1] -> torque +-2.

    Pendulum only ends by its time limit, so every transition bootstraps
    (discount = gamma) from the true next observation; worlds reset after the limit.
    """

    gamma: float = 0.99
    obs_shape: tuple[int, ...] = (3,)
    action_dim: int = 1
    critic_output: str = "value"
    periodic_dims: tuple[int, ...] = ()

    def _env(self):
        import gymnax  # a test extra

        return gymnax.make("Pendulum-v1")

    def reset(self, key: chex.PRNGKey, n: int) -> Any:
        env, params = self._env()
        obs, st = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, n), params)
        return (obs, st)

    def observe(self, carry: Any) -> jax.Array:
        return carry[0]

    def step(self, carry: Any, obs: jax.Array, action: jax.Array,
             key: chex.PRNGKey) -> tuple[Any, Transition]:
        env, params = self._env()
        _, st = carry
        n = action.shape[0]
        k_step, k_reset = jax.random.split(key)
        next_obs, next_st, reward, done, _ = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))(
            jax.random.split(k_step, n), st, 2.0 * action[:, 0], params)
        tr = Transition(obs=obs, action=action, reward=reward.astype(jnp.float32),
                        discount=jnp.full((n,), self.gamma, jnp.float32), next_obs=next_obs)
        reset_obs, reset_st = jax.vmap(env.reset, in_axes=(0, None))(
            jax.random.split(k_reset, n), params)
        pick = lambda a, b: jnp.where(done.reshape((n,) + (1,) * (a.ndim - 1)), a, b)  # noqa: E731
        carry = (pick(reset_obs, next_obs), jax.tree_util.tree_map(pick, reset_st, next_st))
        return carry, tr

    def evaluate(self, actor_fn, key: chex.PRNGKey, episodes: int = 16) -> jax.Array:
        """Mean undiscounted return of the greedy policy over `episodes` full episodes."""
        env, params = self._env()
        obs, st = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, episodes), params)

        def body(c, k):
            obs, st, ret = c
            a = actor_fn(obs)
            obs, st, r, _, _ = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))(
                jax.random.split(k, episodes), st, 2.0 * a[:, 0], params)
            return (obs, st, ret + r), None

        (_, _, ret), _ = jax.lax.scan(body, (obs, st, jnp.zeros(episodes)),
                                      jax.random.split(key, params.max_steps_in_episode))
        return jnp.mean(ret)


def train_and_evaluate(seed: int, iterations: int) -> float:
    """DDPG on Pendulum-v1 (the slow test's settings: an MLP actor and critic of 256 x 256)
    for `iterations` from PRNGKey(seed): the greedy policy's mean return over 32 episodes."""
    from wce_mjx import ddpg
    from wce_mjx.config import DDPGConfig, NetworkConfig
    from wce_mjx.networks import make_networks

    task = PendulumTask()
    cfg = DDPGConfig(iterations=iterations, batch_size=128, buffer_size=50_000, prefill=1000,
                     num_envs=8, per_beta_iters=5000, eps_start=1.0, eps_end=1.0,
                     eps_iters=5000, sigma_start=0.5, sigma_end=0.1, sigma_iters=5000, l2=0.0,
                     actor_shift_m=0.0)
    nets = make_networks(NetworkConfig(hidden=(256, 256), critic="paper"), task.obs_shape, 1,
                         "value")
    tr = ddpg.make_trainer(cfg, nets, task)
    state = jax.jit(tr.init)(jax.random.PRNGKey(seed))
    state, _ = jax.jit(lambda s: tr.chunk(s, cfg.iterations // cfg.num_envs))(state)
    ret = task.evaluate(lambda o: nets.actor(state.agent.actor, o), jax.random.PRNGKey(1), 32)
    return float(ret)
