"""The supervised baseline (paper's SL): the actor's network regressed onto predefined grasps.

Each iteration draws `batch_size` training blocks at uniform random poses, renders them, and
moves every predefined grasp of the block (`blocks.Block.grasps`, plus its images under the
block's own planar symmetries) with the block's pose into action space. The loss of a sample
is the squared distance from the network's action to the *nearest* target grasp, where the
yaw difference is taken modulo the gripper's half turn (2 in action units). Taking the
minimum, not the mean, lets the network commit to one grasp instead of averaging several.
Targets outside the workspace are ignored where the block has another target inside it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import chex
import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax

from wce_mjx import blocks
from wce_mjx.config import SLConfig
from wce_mjx.ddpg import adam_l2, wrap_periodic
from wce_mjx.networks import Networks, Params


def _symmetries(cells: np.ndarray) -> list[np.ndarray]:
    """2x2 planar rotations/reflections (about the COM) that map the block onto itself."""
    centres = (cells + 0.5) * blocks.CUBE
    centres = centres - centres.mean(0)
    found = []
    for k in range(4):
        c, s = round(math.cos(k * math.pi / 2)), round(math.sin(k * math.pi / 2))
        rot = np.array([[c, -s], [s, c]], float)
        for refl in (np.eye(2), np.diag([1.0, -1.0])):
            m = rot @ refl
            moved = centres.copy()
            moved[:, :2] = centres[:, :2] @ m.T
            key = lambda p: sorted(map(tuple, np.round(p / blocks.CUBE * 2).astype(int)))  # noqa: E731
            if key(moved) == key(centres):
                found.append(m)
    return found


def grasp_table(objects: blocks.ObjectSet) -> tuple[np.ndarray, np.ndarray]:
    """Every object's target grasps in its frame, with symmetric images (a polycube's; a
    mesh's grasps are taken as given), deduplicated.

    -> (grasps float32 [N, G, 3] as (x m, y m, yaw rad), valid bool [N, G]), row i = the
    set's i-th object (`objects.index`).
    """
    per_block = []
    for b in objects.blocks:
        syms = _symmetries(np.asarray(b.cells, float)) if b.cells else [np.eye(2)]
        out: list[tuple[float, float, float]] = []
        for m in syms:
            for x, y, yaw in b.grasps:
                p = m @ np.array([x, y])
                d = m @ np.array([math.cos(yaw), math.sin(yaw)])  # closing-axis direction
                g = (float(p[0]), float(p[1]), blocks.wrap_yaw(math.atan2(d[1], d[0])))
                if not any(np.allclose(g[:2], o[:2], atol=1e-6)
                           and abs(blocks.wrap_yaw(g[2] - o[2])) < 1e-6 for o in out):
                    out.append(g)
        per_block.append(out)
    g_max = max([1] + [len(o) for o in per_block])
    table = np.zeros((len(per_block), g_max, 3), np.float32)
    valid = np.zeros((len(per_block), g_max), bool)
    for i, o in enumerate(per_block):
        table[i, :len(o)] = o
        valid[i, :len(o)] = True
    return table, valid


def world_targets(pose: jax.Array, grasps: jax.Array, workspace_half: float) -> jax.Array:
    """Block-frame grasps [G, 3] of a block at pose (x, y, yaw) -> actions [G, 3]."""
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    x = pose[0] + c * grasps[:, 0] - s * grasps[:, 1]
    y = pose[1] + s * grasps[:, 0] + c * grasps[:, 1]
    yaw = pose[2] + grasps[:, 2]
    a = jnp.stack([x / workspace_half, y / workspace_half, yaw / (jnp.pi / 2)], axis=-1)
    return wrap_periodic(a, (2,))


def nearest_grasp_loss(action: jax.Array, targets: jax.Array, valid: jax.Array) -> jax.Array:
    """min over valid targets [G, 3] of the squared distance to action [3], yaw mod 2."""
    chex.assert_shape(action, (3,))
    diff = wrap_periodic(action[None, :] - targets, (2,))
    inside = jnp.all(jnp.abs(targets[:, :2]) <= 1.0, axis=-1) & valid
    use = jnp.where(jnp.any(inside), inside, valid)
    d2 = jnp.sum(jnp.square(diff), axis=-1)
    return jnp.min(jnp.where(use, d2, jnp.inf))


@flax.struct.dataclass
class SLState:
    params: Params
    opt: optax.OptState
    key: jax.Array
    iteration: jax.Array  # int32 []


@dataclasses.dataclass(frozen=True)
class SLTrainer:
    """init(key) -> SLState; chunk(state, rounds) -> (state, metrics [rounds])."""

    cfg: SLConfig
    nets: Networks
    env: Any  # wce_mjx.env.GraspEnv
    block_ids: tuple[int, ...]
    tx: optax.GradientTransformation
    grasps: jax.Array  # [N, G, 3], row = env.row(block id)
    grasps_valid: jax.Array  # [N, G]

    def batch(self, key: chex.PRNGKey) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Rendered observations [B, S, S, 4], target actions [B, G, 3], valid [B, G]."""
        k_id, k_pose = jax.random.split(key)
        n = self.cfg.batch_size
        ids = jax.random.choice(k_id, jnp.asarray(self.block_ids, jnp.int32), (n,))
        states = jax.vmap(self.env.reset)(jax.random.split(k_pose, n), ids)
        obs = jax.vmap(self.env.observe)(states)
        half = self.env.config.workspace_half
        rows = jax.vmap(self.env.row)(ids)
        targets = jax.vmap(world_targets, (0, 0, None))(states.pose, self.grasps[rows], half)
        return obs, targets, self.grasps_valid[rows]

    def loss(self, params: Params, obs: jax.Array, targets: jax.Array,
             valid: jax.Array) -> jax.Array:
        actions = self.nets.actor(params, obs)
        return jnp.mean(jax.vmap(nearest_grasp_loss)(actions, targets, valid))

    def round(self, state: SLState, _: Any = None) -> tuple[SLState, dict[str, jax.Array]]:
        key, k_batch = jax.random.split(state.key)
        with jax.named_scope("sl_batch"):  # names the kernels in profiles (bench profile)
            obs, targets, valid = self.batch(k_batch)
        with jax.named_scope("sl_update"):
            loss, grad = jax.value_and_grad(self.loss)(state.params, obs, targets, valid)
            upd, opt = self.tx.update(grad, state.opt, state.params)
            params = optax.apply_updates(state.params, upd)
        return SLState(params=params, opt=opt, key=key, iteration=state.iteration + 1), {
            "sl_loss": loss}

    def chunk(self, state: SLState, rounds: int) -> tuple[SLState, dict[str, jax.Array]]:
        return jax.lax.scan(self.round, state, None, length=rounds)

    def init(self, key: chex.PRNGKey) -> SLState:
        k_net, key = jax.random.split(key)
        params, _ = self.nets.init(k_net)
        return SLState(params=params, opt=self.tx.init(params), key=key,
                       iteration=jnp.zeros((), jnp.int32))


def make_sl_trainer(cfg: SLConfig, nets: Networks, env: Any,
                    block_ids: tuple[int, ...] = ()) -> SLTrainer:
    """The SL trainer on `block_ids` (default: the env's training objects, which all need
    predefined grasps: ValueError otherwise); `cfg` is trusted to be valid
    (`SLConfig.validate`)."""
    block_ids = tuple(block_ids) or env.objects.train_ids
    missing = [env.objects.block(b).name for b in block_ids if not env.objects.block(b).grasps]
    if missing:
        raise ValueError(f"{env.objects.path.name}: SL trains on predefined grasps, and "
                         f"{', '.join(missing)} have none (add \"grasps\", or train_sl=false)")
    table, valid = grasp_table(env.objects)
    return SLTrainer(cfg=cfg, nets=nets, env=env, block_ids=tuple(block_ids),
                     tx=adam_l2(cfg.lr, cfg.l2), grasps=jnp.asarray(table),
                     grasps_valid=jnp.asarray(valid))
