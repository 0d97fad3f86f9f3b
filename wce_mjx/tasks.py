"""Tasks that DDPG (`wce_mjx.ddpg.Task`) trains on: grasping, and gymnax's Pendulum-v1.

A task owns `n` parallel worlds as a pytree `carry` and exposes pure, batched
`reset / observe / step`. Grasping episodes are one step long: `step` grasps, scores, and
puts a fresh random block (training blocks only) in every world.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import chex
import jax
import jax.numpy as jnp

from wce_mjx import blocks
from wce_mjx.replay import Transition


@dataclasses.dataclass(frozen=True)
class GraspTask:
    """One-step grasping on `block_ids` (default: the 7 training blocks), uniform per episode."""

    env: Any  # wce_mjx.env.GraspEnv
    block_ids: tuple[int, ...] = blocks.TRAIN_IDS
    action_dim: int = 3
    critic_output: str = "probability"
    periodic_dims: tuple[int, ...] = (2,)  # yaw: the gripper is symmetric under a half turn

    @property
    def obs_shape(self) -> tuple[int, ...]:
        s = self.env.config.camera.image_size
        return (s, s, 4)

    def reset(self, key: chex.PRNGKey, n: int) -> Any:
        k_id, k_pose = jax.random.split(key)
        ids = jax.random.choice(k_id, jnp.asarray(self.block_ids, jnp.int32), (n,))
        return jax.vmap(self.env.reset)(jax.random.split(k_pose, n), ids)

    def observe(self, carry: Any) -> jax.Array:
        return jax.vmap(self.env.observe)(carry)

    def step(self, carry: Any, obs: jax.Array, action: jax.Array,
             key: chex.PRNGKey) -> tuple[Any, Transition]:
        reward, _ = jax.vmap(self.env.grasp)(carry, action)
        n = action.shape[0]
        tr = Transition(obs=obs, action=action, reward=reward.astype(jnp.float32),
                        discount=jnp.zeros((n,), jnp.float32))
        return self.reset(key, n), tr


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
        import gymnax  # test extra: imported only where Pendulum is used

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
