"""The grasp world: one object on a table, a parallel-jaw gripper, one simulated grasp.

The scene (table, object, gripper, contact settings) is scene.xml, built per object by
scene.py; the physics runs on the implementation `EnvConfig.impl` names (physics/: "jax" =
MJX's JAX implementation, "warp" = MuJoCo Warp, "native" = C MuJoCo through a host
callback), chosen once when the world is built. One compiled program serves every object of
the set (`EnvConfig.objects`; "" = the paper's 18 blocks): the object is a traced table row,
whatever the implementation.

Episode (`GraspEnv.grasp`), all simulated, nothing teleported
    The gripper starts open at the grasp (x, y, yaw) with its fingertips Z_CLEAR = 1 cm above
    the tallest block (blocks.MAX_HEIGHT = 10 cm); it descends to fingertips GRASP_TIP_Z =
    1 cm above the table over DESCEND_RAMP = 80% of t_descend (then settles), closes its
    fingers on a target ramped over CLOSE_RAMP = 60% of t_close, rises lift_height over
    t_lift and holds for t_hold (`phase_steps` rounds each phase to whole steps of dt; 224
    steps at the defaults). A finger that lands on the block stays on top of it (its z servo
    pushes down with a limited force) and the fingers close above the block, so such a grasp
    fails physically.

Success: reward 1 iff the block's COM z at the end of the hold is at least
    EnvConfig.success_rise above its resting COM height, the final state is finite (no
    NaN/inf in qpos, qvel), the action is finite and the implementation dropped nothing
    (`Rollout.dropped`: MuJoCo Warp's contact budget); else 0.

Traced-value behaviour (cannot raise): a block id is clipped into the set's id range (1..18
for the catalog) and an id in a gap of the range simulates the set's first object; an
action outside [-1, 1] is clipped; a non-finite action is simulated as action 0 and scores 0
with info["nan"] = True; a world whose simulation blows up scores 0 with info["nan"] = True
(lift and tilt then read 0). Worlds of a batch are independent.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import chex
import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from wce_mjx import blocks, physics, render, scene
from wce_mjx.blocks import wrap_yaw
from wce_mjx.config import ConfigError, EnvConfig
from wce_mjx.scene import (
    CTRL_FINGERS,
    CTRL_GRIPPER,
    NQ,
    NU,
    OPEN_HALF,
    QPOS_BLOCK_POS,
    QPOS_BLOCK_QUAT,
    QPOS_BLOCK_Z,
    QPOS_FINGERS,
    QPOS_GRIPPER,
    QPOS_GRIPPER_Z,
    TIP_BELOW_PALM,
)

DEFAULT_CONFIG = EnvConfig()

# ----------------------------------------------------------------------------- the grasp plan
GRASP_TIP_Z = 0.01  # m, fingertips above the table at grasp height
Z_CLEAR = 0.01  # m, fingertips above the tallest block at the start
Z_LOW = GRASP_TIP_Z + TIP_BELOW_PALM  # gripper (palm centre) z at grasp height
Z_HIGH = blocks.MAX_HEIGHT + Z_CLEAR + TIP_BELOW_PALM  # gripper z at the start
CLOSE_RAMP = 0.6  # fraction of t_close over which the finger target ramps closed
DESCEND_RAMP = 0.8  # fraction of t_descend over which the gripper moves down


# ----------------------------------------------------------------------------- actions
def action_to_pose(a: jax.Array, cfg: EnvConfig = DEFAULT_CONFIG) -> jax.Array:
    """Gripper pose f32[..., 3] (x m, y m, yaw rad) from an action f32[..., 3] in [-1, 1]^3:
    x = a0 * workspace_half, y = a1 * workspace_half, yaw = a2 * pi / 2."""
    a = jnp.asarray(a, jnp.float32)
    if a.shape[-1:] != (3,):
        raise ValueError(f"action: last axis must have size 3, got shape {a.shape}")
    return a * jnp.array(cfg.action_scale(), jnp.float32)


def pose_to_action(pose: jax.Array, cfg: EnvConfig = DEFAULT_CONFIG) -> jax.Array:
    """Action f32[..., 3] from a gripper pose f32[..., 3] (x, y, yaw); the yaw is first wrapped
    into [-pi/2, pi/2) (so a2 in [-1, 1)); x, y are not clipped."""
    p = jnp.asarray(pose, jnp.float32)
    if p.shape[-1:] != (3,):
        raise ValueError(f"pose: last axis must have size 3, got shape {p.shape}")
    return jnp.stack([p[..., 0] / cfg.workspace_half, p[..., 1] / cfg.workspace_half,
                      wrap_yaw(p[..., 2]) / (math.pi / 2)], axis=-1)


def grasp_to_world(grasp: jax.Array, block_pose: jax.Array) -> jax.Array:
    """A grasp (x, y, yaw) in the block frame -> gripper pose in the world, f32[..., 3]."""
    g, p = jnp.asarray(grasp, jnp.float32), jnp.asarray(block_pose, jnp.float32)
    c, s = jnp.cos(p[..., 2]), jnp.sin(p[..., 2])
    x = p[..., 0] + c * g[..., 0] - s * g[..., 1]
    y = p[..., 1] + s * g[..., 0] + c * g[..., 1]
    return jnp.stack([x, y, wrap_yaw(p[..., 2] + g[..., 2])], axis=-1)


# ----------------------------------------------------------------------------- state
@flax.struct.dataclass
class State:
    """One world before the grasp."""

    block_id: jax.Array  # int32 [], an id of the object set (the catalog: 1..18)
    pose: jax.Array  # float32 [3], block (x m, y m, yaw rad) of its COM frame on the table


def phase_steps(cfg: EnvConfig) -> tuple[int, int, int, int]:
    """Steps of the descend, close, lift and hold phases."""
    return tuple(max(1, int(round(t / cfg.dt)))
                 for t in (cfg.t_descend, cfg.t_close, cfg.t_lift, cfg.t_hold))


def control_profile(cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """Gripper z target f32[N] (m) and finger target f32[N] (m of closing travel) per step."""
    nd, nc, nl, nh = phase_steps(cfg)
    i = np.arange(nd + nc + nl + nh, dtype=np.float64)
    f_desc = np.clip(i / max(1.0, DESCEND_RAMP * nd), 0, 1)
    f_lift = np.clip((i - nd - nc) / nl, 0, 1)
    z = Z_HIGH + (Z_LOW - Z_HIGH) * f_desc + cfg.lift_height * f_lift
    f_close = np.clip((i - nd) / max(1.0, CLOSE_RAMP * nc), 0, 1)
    return z.astype(np.float32), (OPEN_HALF * f_close).astype(np.float32)


def _quat_yaw(yaw):
    return jnp.stack([jnp.cos(yaw / 2), jnp.zeros_like(yaw), jnp.zeros_like(yaw),
                      jnp.sin(yaw / 2)], axis=-1)


def tilt_deg(quat: Any, xp: Any = jnp) -> Any:
    """Angle (deg) between the block's z axis and the world z axis, from its quaternion
    (w, x, y, z); xp = jnp (traced) or np (native MuJoCo's float64 state)."""
    q = quat / xp.linalg.norm(quat)
    czz = 1 - 2 * (q[1] ** 2 + q[2] ** 2)
    return xp.degrees(xp.arccos(xp.clip(czz, -1.0, 1.0)))


def _is_python_int(x: Any) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool)


class GraspEnv:
    """The grasp environment (pure functions over `State`; vmap them for a batch) of an
    EnvConfig trusted to be valid (`EnvConfig.validate`).

    scene: every object's compiled model (`scene.Scene`; `scene.model(block_id)` gives a copy
    for native MuJoCo); physics: the implementation of `config.impl` (`physics.Physics`)."""

    def __init__(self, config: EnvConfig = DEFAULT_CONFIG):
        if not isinstance(config, EnvConfig):
            raise ConfigError(f"config: expected an EnvConfig, got {type(config).__name__}")
        self.config = config
        self.phases = phase_steps(config)
        self.n_steps = int(sum(self.phases))
        self._grip_step = self.phases[0] + self.phases[1] - 1  # last step of the close phase
        z, fing = control_profile(config)
        self._z_profile, self._finger_profile = z, fing
        self.scene = scene.load(config)
        self.objects = objs = self.scene.objects
        self.block_ids: tuple[int, ...] = objs.ids
        self.physics = physics.make(self.scene)
        # block id -> table row (ids clipped into [min, max]; an id in a gap -> row 0)
        lo, hi = min(objs.ids), max(objs.ids)
        rows = np.zeros(hi - lo + 1, np.int32)
        for r, bid in enumerate(objs.ids):
            rows[bid - lo] = r
        self._id_lo, self._id_hi, self._rows = lo, hi, jnp.asarray(rows)
        t = objs.tables
        self._com_height = jnp.asarray(t.com_height)
        self._cube_pos = jnp.asarray(t.cube_pos)
        self._cube_half = jnp.asarray(t.cube_half)
        self._cube_valid = jnp.asarray(t.cube_valid)
        gripper = list(self.scene.layout.gripper)
        self._gripper_half = jnp.asarray(self.scene.models[0].geom_size[gripper], jnp.float32)
        planes = [[render.hull_planes(v) for v in objs.slot_parts(b)] for b in objs.blocks]
        f = max([1] + [len(q) for row in planes for q in row])
        self._part_planes = jnp.asarray(  # [N, P, F, 4]: every part's planes, block frame
            np.array([[render.pad_planes(q, f) for q in row] for row in planes],
                     np.float32).reshape(len(objs.blocks), objs.max_parts, f, 4))
        self._part_valid = jnp.asarray(t.part_valid)

    # An env is a pure function of its config and the loaded object set (cached per file and
    # modification time, `blocks.load`): equal envs share the compiled `batch_*` programs.
    def __eq__(self, other: object) -> bool:
        return (type(other) is type(self) and other.config == self.config
                and other.objects is self.objects)

    def __hash__(self) -> int:
        return hash((type(self), self.config, id(self.objects)))

    def row(self, block_id: jax.Array) -> jax.Array:
        """Table row int32[] of a (traced) block id: clipped into the set's id range; an id in
        a gap of the range gives row 0."""
        bid = jnp.clip(jnp.asarray(block_id, jnp.int32), self._id_lo, self._id_hi)
        return self._rows[bid - self._id_lo]

    # ------------------------------------------------------------------ reset / boxes
    def reset(self, key: jax.Array, block_id, pose: jax.Array | None = None) -> State:
        """A world with object `block_id` (an id of the set, the catalog: 1..18; a Python int
        not in the set raises ValueError, a traced id is clipped into the set's id range).
        pose: f32[3] block (x, y, yaw), or None for COM x, y uniform over the workspace and
        yaw uniform in [-pi, pi)."""
        if _is_python_int(block_id):
            self.objects.index(int(block_id))
        elif isinstance(block_id, float | bool | str) or block_id is None:
            raise ValueError(f"block_id must be an int, one of the set's ids, "
                             f"got {block_id!r}")
        bid = jnp.clip(jnp.asarray(block_id, jnp.int32), self._id_lo, self._id_hi)
        chex.assert_shape(bid, ())
        if pose is None:
            h = self.config.workspace_half
            kxy, kyaw = jax.random.split(key)
            xy = jax.random.uniform(kxy, (2,), jnp.float32, -h, h)
            yaw = jax.random.uniform(kyaw, (1,), jnp.float32, -math.pi, math.pi)
            pose = jnp.concatenate([xy, yaw])
        pose = jnp.asarray(pose, jnp.float32)
        if pose.shape != (3,):
            raise ValueError(f"pose: expected shape (3,), got {pose.shape}")
        return State(block_id=bid, pose=pose)

    def boxes(self, state: State) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
        """World boxes of the block at rest: pos f32[K, 3] (m), mat f32[K, 3, 3] (columns =
        box axes), half f32[K, 3] (m), valid bool[K] (K = the set's box slots, 6 for the
        catalog)."""
        i = self.row(state.block_id)
        pos, mat = render.place_boxes(self._cube_pos[i], state.pose, self._com_height[i])
        return pos, mat, self._cube_half[i], self._cube_valid[i]

    def parts(self, state: State) -> tuple[jax.Array, jax.Array] | tuple[None, None]:
        """World planes f32[P, F, 4] of the object's convex parts at rest and valid bool[P]
        (render.place_hulls), or (None, None) for a set without meshes (P = 0)."""
        if not self.objects.max_parts:
            return None, None
        i = self.row(state.block_id)
        planes = render.place_hulls(self._part_planes[i], state.pose, self._com_height[i])
        return planes, self._part_valid[i]

    def observe(self, state: State) -> jax.Array:
        """The camera's observation uint8[S, S, 4] (RGB + depth), S = config.camera.image_size."""
        pos, mat, half, valid = self.boxes(state)
        planes, pvalid = self.parts(state)
        out = render.render_boxes(pos, mat, half, valid, self.config.camera,
                                  hull_planes=planes, hull_valid=pvalid)
        obs = render.observation(out["rgb"], out["depth"], self.config.camera)
        s = self.config.camera.image_size
        chex.assert_shape(obs, (s, s, 4))
        return obs

    # ------------------------------------------------------------------ episode
    def controls(self, gripper_pose: jax.Array) -> jax.Array:
        """Control sequence f32[N, nu] of a grasp at gripper pose (x, y, yaw) (world): the
        servo targets in scene.CTRL_* order."""
        n = self.n_steps
        g = jnp.asarray(gripper_pose, jnp.float32)
        ones = jnp.ones((n,), jnp.float32)
        fing = jnp.asarray(self._finger_profile)
        ctrl = jnp.zeros((n, NU), jnp.float32)
        ctrl = ctrl.at[:, CTRL_GRIPPER].set(jnp.stack(
            [g[0] * ones, g[1] * ones, jnp.asarray(self._z_profile), g[2] * ones], axis=-1))
        return ctrl.at[:, CTRL_FINGERS].set(jnp.stack([fing, fing], axis=-1))

    def initial_qpos(self, state: State, gripper_pose: jax.Array) -> jax.Array:
        """qpos f32[nq] at the start of the episode (scene.QPOS_*): the block at rest at its
        pose, the gripper open at Z_HIGH above the grasp pose."""
        i = self.row(state.block_id)
        p = state.pose
        g = jnp.asarray(gripper_pose, jnp.float32)
        q = jnp.zeros((NQ,), jnp.float32)
        q = q.at[QPOS_BLOCK_POS].set(jnp.stack([p[0], p[1], self._com_height[i]]))
        q = q.at[QPOS_BLOCK_QUAT].set(_quat_yaw(p[2]))
        return q.at[QPOS_GRIPPER].set(jnp.stack([g[0], g[1], jnp.float32(Z_HIGH), g[2]]))

    def _episode(self, state: State, action: jax.Array):
        """(table row, qpos0, controls, bad_action) of one world's grasp."""
        action = jnp.asarray(action, jnp.float32)
        if action.shape != (3,):
            raise ValueError(f"action: expected shape (3,) per world (vmap for a batch), "
                             f"got {action.shape}")
        chex.assert_shape(state.pose, (3,))
        chex.assert_shape(state.block_id, ())
        bad_action = ~jnp.all(jnp.isfinite(action))
        a = jnp.where(bad_action, 0.0, jnp.clip(action, -1.0, 1.0))
        g = action_to_pose(a, self.config)
        return self.row(state.block_id), self.initial_qpos(state, g), self.controls(g), bad_action

    def _outcome(self, r: physics.Rollout, bad_action: jax.Array, i: jax.Array):
        q = r.qpos[-1]
        finite = jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(r.qvel))
        nan = ~finite | bad_action | r.dropped
        lift = jnp.where(nan, 0.0, q[QPOS_BLOCK_Z] - self._com_height[i])
        tilt = jnp.where(nan, 0.0, tilt_deg(q[QPOS_BLOCK_QUAT]))
        success = (lift >= self.config.success_rise) & ~nan
        fingers = q[QPOS_FINGERS]
        tip = r.qpos[self._grip_step, QPOS_GRIPPER_Z] - TIP_BELOW_PALM
        info = dict(lift=lift, tilt=tilt, nan=nan, success=success,
                    block_pos=jnp.where(nan, 0.0, q[QPOS_BLOCK_POS]),
                    finger_gap=jnp.where(nan, 0.0, 2 * OPEN_HALF - fingers[0] - fingers[1]),
                    tip_z=jnp.where(nan, 0.0, tip), **r.stats)
        return success.astype(jnp.float32), info

    def grasp(self, state: State, action: jax.Array) -> tuple[jax.Array, dict[str, jax.Array]]:
        """Simulate one grasp (see the module docstring). action f32[3] in [-1, 1]^3.

        Returns reward f32[] (1 iff the block's COM ends >= success_rise above its resting
        height, finite state), info: lift f32[] (m, final COM z minus resting COM z), tilt f32[]
        (deg, block z axis vs world z), nan bool[], success bool[], block_pos f32[3] (m, final
        COM), finger_gap f32[] (m, final inner gap), tip_z f32[] (m, fingertip height above
        the table at the end of the close phase: ~GRASP_TIP_Z = 0.01 unless a finger landed on
        the block), and the implementation's own `Rollout.stats` (impl="warp": overflow,
        nefc, nacon; physics/mjx_warp.py).
        """
        i, qpos0, ctrl, bad_action = self._episode(state, action)
        return self._outcome(self.physics.rollout(i, qpos0, ctrl), bad_action, i)

    def grasp_frames(self, state: State, action: jax.Array, every: int = 5) -> dict[str, Any]:
        """Simulate a grasp and record box poses every `every` steps (and the first state).

        Returns dict: t f32[F] (s), box_pos f32[F, K + 3, 3], box_mat f32[F, K + 3, 3, 3]
        (columns = box axes), box_half f32[K + 3, 3], box_valid bool[K + 3], is_gripper
        bool[K + 3] (boxes 0..K-1 are the block's cubes, then the palm and the two fingers),
        reward f32[], info (as `grasp`). F = 1 + N // every (frames after steps every,
        2 every, ...). A mesh object's convex parts are not among the boxes.
        """
        if not _is_python_int(every) or every < 1:
            raise ValueError(f"every: must be a Python int >= 1, got {every!r}")
        i, qpos0, ctrl, bad_action = self._episode(state, action)
        layout = self.scene.layout
        r = self.physics.rollout(i, qpos0, ctrl, geoms=(*layout.cubes, *layout.gripper))
        reward, info = self._outcome(r, bad_action, i)
        steps = np.concatenate([[0], np.arange(every, self.n_steps + 1, every)])
        k = len(layout.cubes)
        return dict(t=jnp.asarray(steps * self.config.dt, jnp.float32),
                    box_pos=r.geom_xpos[::every], box_mat=r.geom_xmat[::every],
                    box_half=jnp.concatenate([self._cube_half[i], self._gripper_half]),
                    box_valid=jnp.concatenate([self._cube_valid[i], jnp.ones((3,), bool)]),
                    is_gripper=jnp.arange(k + 3) >= k, reward=reward, info=info)


# ----------------------------------------------------------------------------- batched programs
# Jitted vmaps of the env's functions with the env a static argument: one trace and compile
# per (equal) env and batch shape for the whole process, whoever calls.


@functools.partial(jax.jit, static_argnums=0)
def batch_reset(env: GraspEnv, keys: jax.Array, block_ids: jax.Array) -> State:
    """`env.reset` over keys [B, 2] and block ids int32 [B]: states with leading [B]."""
    return jax.vmap(env.reset)(keys, block_ids)


@functools.partial(jax.jit, static_argnums=0)
def batch_observe(env: GraspEnv, states: State) -> jax.Array:
    """`env.observe` over states with leading [B]: uint8 [B, S, S, 4]."""
    return jax.vmap(env.observe)(states)


@functools.partial(jax.jit, static_argnums=0)
def batch_grasp(env: GraspEnv, states: State, actions: jax.Array
                ) -> tuple[jax.Array, dict[str, jax.Array]]:
    """`env.grasp` over states with leading [B] and actions f32 [B, 3]: (reward [B], info)."""
    return jax.vmap(env.grasp)(states, actions)


__all__ = [
    "State", "GraspEnv", "action_to_pose", "pose_to_action", "grasp_to_world", "wrap_yaw",
    "phase_steps", "control_profile", "tilt_deg", "batch_reset", "batch_observe",
    "batch_grasp", "GRASP_TIP_Z", "Z_CLEAR", "Z_LOW", "Z_HIGH",
]
