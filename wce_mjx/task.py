"""The grasp world as a DDPG task (`wce_mjx.ddpg.Task`): one-step episodes of `n` worlds."""

from __future__ import annotations

import dataclasses
from typing import Any

import chex
import jax
import jax.numpy as jnp

from wce_mjx import augment
from wce_mjx.config import EnvConfig
from wce_mjx.env import GraspEnv
from wce_mjx.replay import Transition

ACTION_DIM = 3  # (x, y, yaw) in [-1, 1]^3 (`env.action_to_pose`)
CRITIC_OUTPUT = "probability"  # Q is the predicted success probability of a grasp


def obs_shape(config: EnvConfig) -> tuple[int, int, int]:
    """Shape of one observation (`GraspEnv.observe`): (S, S, 4), RGB + depth, uint8."""
    s = config.camera.image_size
    return (s, s, 4)


@dataclasses.dataclass(frozen=True)
class GraspTask:
    """`n` grasp worlds, one-step episodes: `step` grasps, scores, and puts a fresh random
    block of `block_ids` (default the set's training objects, the catalog's 7) in every world,
    drawn per episode in proportion to `block_weights` (default the objects' own `weight`s
    for the default ids, else uniform)."""

    env: GraspEnv
    block_ids: tuple[int, ...] = ()  # () = env.objects.train_ids
    block_weights: tuple[float, ...] = ()  # () = the objects' weights / uniform (above)

    def __post_init__(self) -> None:
        if not self.block_ids:
            ids = self.env.objects.train_ids
            if not ids:
                raise ValueError(f"{self.env.objects.path.name}: the object set has no "
                                 "training objects (split \"train\") to train on")
            object.__setattr__(self, "block_ids", ids)
            if not self.block_weights:
                object.__setattr__(self, "block_weights", self.env.objects.train_weights)
        for b in self.block_ids:
            self.env.objects.index(b)
        w = self.block_weights
        if w and (len(w) != len(self.block_ids) or not all(x > 0 for x in w)):
            raise ValueError(f"block_weights: {len(self.block_ids)} numbers > 0 (one per "
                             f"block id), got {w!r}")
    action_dim: int = ACTION_DIM
    critic_output: str = CRITIC_OUTPUT
    periodic_dims: tuple[int, ...] = (2,)  # yaw: the gripper is symmetric under a half turn

    @property
    def obs_shape(self) -> tuple[int, ...]:
        return obs_shape(self.env.config)

    def reset(self, key: chex.PRNGKey, n: int) -> Any:
        k_id, k_pose = jax.random.split(key)
        w = self.block_weights
        p = None if not w or len(set(w)) == 1 else jnp.asarray(w, jnp.float32) / sum(w)
        ids = jax.random.choice(k_id, jnp.asarray(self.block_ids, jnp.int32), (n,), p=p)
        return jax.vmap(self.env.reset)(jax.random.split(k_pose, n), ids)

    def observe(self, carry: Any) -> jax.Array:
        return jax.vmap(self.env.observe)(carry)

    def augment(self, key: chex.PRNGKey, obs: jax.Array, action: jax.Array, max_m: float,
                keep_action: bool = True) -> tuple[jax.Array, jax.Array]:
        """(obs, action) moved together by up to max_m metres per axis, in whole pixels
        (`wce_mjx.augment`; a shift under half a pixel leaves them as they are)."""
        max_px = augment.shift_pixels(max_m, self.env.config.camera)
        if max_px == 0:
            return obs, action
        return augment.augment(key, obs, action, max_px, self.env.config, keep_action)

    def step(self, carry: Any, obs: jax.Array, action: jax.Array,
             key: chex.PRNGKey) -> tuple[Any, Transition]:
        reward, _ = jax.vmap(self.env.grasp)(carry, action)
        n = action.shape[0]
        tr = Transition(obs=obs, action=action, reward=reward.astype(jnp.float32),
                        discount=jnp.zeros((n,), jnp.float32))
        return self.reset(key, n), tr
