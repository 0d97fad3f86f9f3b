"""The grasp world: one block on a table, a parallel-jaw gripper, one simulated grasp in MJX.

Scene (one MJCF, `make_xml`)
    Table: the plane z = 0 (half size 0.5 m). Block: a free body whose frame is the block's COM
    frame (blocks.py), with the block's mass and inertia given explicitly (from its trimesh
    mesh at the set's density, 1000 kg/m^3), and the set's slots: K box geoms (one per cube;
    the catalog's K = MAX_CUBES = 6) and P convex mesh geoms (a mesh object's convex parts; the
    catalog's P = 0). An object hides the slots it does not use as 2 mm boxes / cubes at its
    anchor (cube 0's centre, or part 0's centroid), inside it, where nothing can touch them.
    EnvConfig.objects names the set (blocks.load; "" = the paper's 18 blocks).
    Gripper: slide joints x, y, z and a hinge about z (position servos, kp 1e4 / kv 200 on
    x, y, z, kp 50 / kv 5 on yaw, z force limited to -30..100 N), a palm and two fingers on
    slide joints that close along the gripper's local y axis (position servos kp 1000, kv 20,
    force limit EnvConfig.grip_force = 15 N each, armature 0.01). Open, the inner finger faces
    are OPEN_HALF = 42.5 mm either side of the centre (8.5 cm opening). Fingers: 2.4 cm wide
    (gripper x), 1 cm thick, 11 cm long; with the fingertips 1 cm above the table the palm's
    underside is 12 cm up, clear of the 10 cm blocks. The gripper bodies are gravity
    compensated. Gripper geoms are in geom group GRIPPER_GROUP = 3 (the camera excludes it).
    Collision pairs (contype/conaffinity): the K + P block geoms vs the table and vs the 2
    fingers, nothing else (18 pairs for the catalog; box-mesh pairs run MJX's convex SAT).
    Contact: condim 3, pyramidal cone, impratio 1, friction 1, solref 0.01 1, solimp 0.9 0.95
    0.001; Newton solver, EnvConfig.solver_iterations / ls_iterations, implicitfast, eulerdamp
    off, dt = EnvConfig.dt. EnvConfig.max_contact_points > 0 adds MJX's `max_contact_points`
    custom numeric (the solver keeps only the deepest contacts of the 72 candidates; C MuJoCo
    ignores it).

Episode (`GraspEnv.grasp`), all simulated, nothing teleported
    The gripper starts open at the grasp (x, y, yaw) with its fingertips Z_CLEAR = 1 cm above the
    tallest block (10 cm); it descends to fingertips GRASP_TIP_Z = 1 cm above the table over
    80% of t_descend (then settles), closes its fingers on a target ramped over 60% of t_close,
    rises lift_height = 15 cm over t_lift and holds for t_hold. At the defaults that is
    62 + 62 + 75 + 25 = 224 steps of 4 ms (`phase_steps` rounds each phase to whole steps).
    A finger that lands on the block stays on top of it (its z servo pushes down with at most
    30 N) and the fingers close above the block, so such a grasp fails physically.

Success: reward 1 iff the block's COM z at the end of the hold is at least
    EnvConfig.success_rise (0.075 m) above its resting COM height, the final state is finite
    (no NaN/inf in qpos, qvel) and the action is finite; else 0.

One MJX model serves every object of the set: every model field that differs between the
objects' compiled MjModels (geom_pos, geom_size, geom_rbound, geom_aabb, body_mass,
body_inertia, body_iquat, body_subtreemass, body_invweight0, ...; found by comparison at
construction, see `GraspEnv.block_fields`) is stacked into an [N, ...] table, and so are the
convex meshes of the P part slots (MJX's `mesh_convex`, padded to one size per slot by
repeating vertices, faces and edges, which changes no support or separating-axis test); all
are gathered by block id inside `grasp` (`Model.tree_replace`), so `batch_grasp` (the
jitted vmap of `grasp`) runs a batch that mixes objects with one compile, and equals native
MuJoCo on each object's own MjModel (the same physics: outcomes agree,
tests/test_objects.py).
EnvConfig.impl = "warp" runs the same episodes on MuJoCo Warp instead of MJX's JAX
implementation (wce_mjx/mjwarp.py, docs/warp.md; tests/test_warp.py).

Traced-value behaviour (cannot raise): a block id is clipped into the set's id range (1..18
for the catalog) and an id in a gap of the range simulates the set's first object; an
action outside [-1, 1] is clipped; a non-finite action is simulated as action 0 and scores 0
with info["nan"] = True; a world whose simulation blows up scores 0 with info["nan"] = True
(lift and tilt then read 0). Worlds of a batch are independent.

qpos layout (nq = 13, nv = 12, nu = 6): qpos[0:3] block COM position (m), qpos[3:7] block
quaternion (w, x, y, z), qpos[7:11] gripper x, y, z (of the palm centre), yaw, qpos[11:13]
finger closing travel (0 = open, OPEN_HALF = touching the centre). ctrl = the targets of the
same gripper joints (x, y, z, yaw, left finger, right finger).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import functools
import io
import math
from pathlib import Path
from typing import Any

import chex
import flax.struct
import jax
import jax.numpy as jnp
import mujoco
import numpy as np

with contextlib.redirect_stdout(io.StringIO()):  # mujoco-mjx prints "Failed to import warp"
    from mujoco import mjx  # twice on import; the JAX implementation used here needs no warp

from wce_mjx import augment, blocks, mjwarp, render
from wce_mjx.blocks import wrap_yaw
from wce_mjx.config import ConfigError, EnvConfig
from wce_mjx.replay import Transition

DEFAULT_CONFIG = EnvConfig()

# ----------------------------------------------------------------------------- geometry
OPEN_HALF = 0.0425  # m, inner finger face to centre when open (8.5 cm opening)
FINGER_T_HALF = 0.005  # m, finger half thickness (along the closing direction)
FINGER_W_HALF = 0.012  # m, finger half width (gripper x)
FINGER_H_HALF = 0.055  # m, finger half length (z)
PALM_HALF = (0.02, 0.06, 0.01)  # m
TIP_BELOW_BASE = PALM_HALF[2] + 2 * FINGER_H_HALF  # fingertip below the palm centre: 0.12 m
GRASP_TIP_Z = 0.01  # m, fingertips above the table at grasp height
Z_CLEAR = 0.01  # m, fingertips above the tallest block at the start
MAX_BLOCK_HEIGHT = blocks.MAX_HEIGHT  # 0.10 m
Z_LOW = GRASP_TIP_Z + TIP_BELOW_BASE  # gripper (palm centre) z at grasp height
Z_HIGH = MAX_BLOCK_HEIGHT + Z_CLEAR + TIP_BELOW_BASE  # gripper z at the start
GRIPPER_GROUP = 3  # geom group of palm and fingers (excluded by the camera)
PALM_MASS, FINGER_MASS = 0.5, 0.05  # kg
XY_KP, XY_KV, YAW_KP, YAW_KV, FINGER_KP, FINGER_KV = 1e4, 200.0, 50.0, 5.0, 1000.0, 20.0
Z_FORCE = (-30.0, 100.0)  # N, z servo force range (down, up)
XY_FORCE = 100.0  # N
CLOSE_RAMP = 0.6  # fraction of t_close over which the finger target ramps closed
DESCEND_RAMP = 0.8  # fraction of t_descend over which the gripper moves down

# geom ids in the catalog's model (GraspEnv.cube_geoms etc. give any set's)
TABLE_GEOM = 0
CUBE_GEOMS = tuple(range(1, 1 + blocks.MAX_CUBES))
PALM_GEOM = 1 + blocks.MAX_CUBES
FINGER_GEOMS = (PALM_GEOM + 1, PALM_GEOM + 2)
GRIPPER_GEOMS = (PALM_GEOM, *FINGER_GEOMS)
NQ, NV, NU = 13, 12, 6
QPOS_BLOCK = slice(0, 7)
QPOS_GRIPPER = slice(7, 11)
QPOS_FINGERS = slice(11, 13)


# the scene's MJCF with str.format fields (`make_xml` fills them)
SCENE = (Path(__file__).parent / "scene.xml").read_text()


def _f(v) -> str:
    return " ".join(f"{float(x):.12g}" for x in np.atleast_1d(v))


def make_xml(block_id: int, config: EnvConfig = DEFAULT_CONFIG) -> str:
    """The MJCF of the scene with object `block_id` of the set `config.objects` (the catalog:
    1..18). See the module docstring."""
    objects = blocks.load(config.objects)
    b = objects.block(block_id)
    moments, iquat = blocks.principal(b.inertia)  # float64, as blocks.tables() (float32)
    cubes = []
    for k in range(objects.max_cubes):
        used = k < b.n_cubes
        half = [blocks.CUBE / 2] * 3 if used else [blocks.HIDDEN_HALF] * 3
        pos = b.cube_centres[k] if used else b.anchor()
        cubes.append(
            f'<geom name="cube{k}" type="box" size="{_f(half)}" '
            f'pos="{_f(pos)}" contype="2" conaffinity="5" material="block"/>')
    meshes = []
    for j, verts in enumerate(objects.slot_parts(b)):
        meshes.append(f'<mesh name="part{j}" vertex="{_f(np.ravel(verts))}"/>')
        cubes.append(f'<geom name="part{j}" type="mesh" mesh="part{j}" contype="2" '
                     f'conaffinity="5" material="block"/>')
    cubes_xml = "\n      ".join(cubes)
    meshes_xml = "".join("\n    " + m for m in meshes)
    fz = -(PALM_HALF[2] + FINGER_H_HALF)
    fy = OPEN_HALF + FINGER_T_HALF
    fsize = _f([FINGER_W_HALF, FINGER_T_HALF, FINGER_H_HALF])
    custom = ""
    if config.max_contact_points > 0:  # read by mjx.put_model (collision_driver), not by C
        custom = (f'\n  <custom><numeric name="max_contact_points" '
                  f'data="{config.max_contact_points}"/></custom>')
    return SCENE.format(
        block_id=block_id, name=b.name, dt=config.dt, solver_iterations=config.solver_iterations,
        ls_iterations=config.ls_iterations, meshes=meshes_xml, mass=b.mass, iquat=_f(iquat),
        moments=_f(moments), cubes=cubes_xml, palm_half=_f(PALM_HALF), palm_mass=PALM_MASS,
        gripper_group=GRIPPER_GROUP, fsize=fsize, fy=fy, fy_neg=-fy, fz=fz,
        finger_mass=FINGER_MASS, custom=custom, xy_kp=XY_KP, xy_kv=XY_KV, xy_force=XY_FORCE,
        z_force=_f(Z_FORCE), yaw_kp=YAW_KP, yaw_kv=YAW_KV, finger_kp=FINGER_KP,
        finger_kv=FINGER_KV, grip_force=config.grip_force)


@functools.lru_cache(maxsize=64)
def _mj_model_cached(block_id: int, config: EnvConfig) -> mujoco.MjModel:
    m = mujoco.MjModel.from_xml_string(make_xml(block_id, config))
    assert (m.nq, m.nv, m.nu) == (NQ, NV, NU), (m.nq, m.nv, m.nu)
    return m


def mj_model_for_block(block_id: int, config: EnvConfig = DEFAULT_CONFIG) -> mujoco.MjModel:
    """A fresh native MjModel of the scene with this object of the set `config.objects`
    (the catalog: 1..18). ValueError otherwise."""
    blocks.load(config.objects).block(block_id)
    return copy_model(_mj_model_cached(int(block_id), config))


def copy_model(m: mujoco.MjModel) -> mujoco.MjModel:
    """A deep copy of a native model (so callers cannot alter the cached ones)."""
    return copy.deepcopy(m)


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


# Fields of mjx.Model that we may gather per block (everything that can differ between the
# compiled models and is a jax array in mjx.Model). Checked at construction.
# geom_sameframe is static in mjx.Model but unused by its JAX implementation (mujoco-mjx 3.17);
# the mesh_* arrays are static too: MJX's collision reads the meshes only through
# `mesh_convex`, which is gathered per object instead (`_convex_tables`). dof_length is static
# in MuJoCo Warp's model (impl="warp") and read only by its sleeping islands, which are off.
_UNUSED_STATIC = ("geom_sameframe", "dof_length")


def _pad_edge(x: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """x padded to `shape` by repeating its last entries along every axis."""
    return np.pad(x, [(0, t - n) for n, t in zip(x.shape, shape, strict=True)], mode="edge")


def _convex_tables(models: list[mujoco.MjModel]) -> tuple[Any, ...]:
    """MJX's convex meshes of every model, per mesh slot: one ConvexMesh per slot whose leaves
    have a leading object axis, each object's padded to the slot's largest (repeated vertices,
    faces and edges leave every support and separating-axis test unchanged)."""
    per_model = [mjx.put_model(m, impl="jax")._impl.mesh_convex for m in models]
    out = []
    for j in range(models[0].nmesh):
        slot = [pm[j] for pm in per_model]
        leaves = [jax.tree_util.tree_leaves(c) for c in slot]
        stacked = []
        for k in range(len(leaves[0])):
            arrs = [np.asarray(lv[k]) for lv in leaves]
            shape = tuple(max(a.shape[d] for a in arrs) for d in range(arrs[0].ndim))
            stacked.append(jnp.asarray(np.stack([_pad_edge(a, shape) for a in arrs])))
        out.append(jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(slot[0]), stacked))
    return tuple(out)


class GraspEnv:
    """The grasp environment (pure functions over `State`; vmap them for a batch) of an
    EnvConfig trusted to be valid (`EnvConfig.validate`)."""

    def __init__(self, config: EnvConfig = DEFAULT_CONFIG):
        if not isinstance(config, EnvConfig):
            raise ConfigError(f"config: expected an EnvConfig, got {type(config).__name__}")
        self.config = config
        self.phases = phase_steps(config)
        self.n_steps = int(sum(self.phases))
        self._grip_step = self.phases[0] + self.phases[1] - 1  # last step of the close phase
        z, fing = control_profile(config)
        self._z_profile, self._finger_profile = z, fing
        self.objects = objs = blocks.load(config.objects)
        self.block_ids: tuple[int, ...] = objs.ids
        k, p = objs.max_cubes, objs.max_parts
        self.cube_geoms = tuple(range(1, 1 + k))
        self.part_geoms = tuple(range(1 + k, 1 + k + p))
        self.palm_geom = 1 + k + p
        self.finger_geoms = (self.palm_geom + 1, self.palm_geom + 2)
        self.gripper_geoms = (self.palm_geom, *self.finger_geoms)
        models = [_mj_model_cached(i, config) for i in objs.ids]
        self._mj_models = models
        self._warp = None  # impl="warp": the MuJoCo Warp model and its Data (wce_mjx.mjwarp)
        if config.impl == "warp":
            self._warp = mjwarp.WarpWorld(models, config, make_xml(objs.ids[0], config),
                                          [b.parts for b in objs.blocks])
            self.mx = self._warp.mx
        else:
            self.mx = mjx.put_model(models[0], impl="jax")
        self.block_fields = self._differing_fields(models)
        if self._warp is not None:  # the same fields as MuJoCo Warp holds them
            self._tables = self._warp.tables(self.block_fields)
            self._pooled: dict[str, Any] = {}
        else:
            self._tables = {name: jnp.asarray(np.stack([getattr(m, name) for m in models]))
                            for name in self.block_fields}
        self._convex = _convex_tables(models) if p else ()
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
        planes = [[render.hull_planes(v) for v in objs.slot_parts(b)] for b in objs.blocks]
        f = max([1] + [len(q) for row in planes for q in row])
        self._part_planes = jnp.asarray(  # [N, P, F, 4]: every part's planes, block frame
            np.array([[render.pad_planes(q, f) for q in row] for row in planes],
                     np.float32).reshape(len(objs.blocks), p, f, 4))
        self._part_valid = jnp.asarray(t.part_valid)
        self._d0 = mjx.make_data(self.mx, impl="jax") if self._warp is None else None

    # An env is a pure function of its config and the loaded object set (cached per file and
    # modification time, `blocks.load`): equal envs share the compiled `batch_*` programs.
    def __eq__(self, other: object) -> bool:
        return (type(other) is type(self) and other.config == self.config
                and other.objects is self.objects)

    def __hash__(self) -> int:
        return hash((type(self), self.config, id(self.objects)))

    # ------------------------------------------------------------------ model per block
    def _differing_fields(self, models: list[mujoco.MjModel]) -> tuple[str, ...]:
        m0 = models[0]
        out = []
        for name in dir(m0):
            if name.startswith("_"):
                continue
            v0 = getattr(m0, name)
            if not isinstance(v0, np.ndarray) or name.startswith("mesh_"):
                continue
            if all(np.array_equal(getattr(m, name), v0) for m in models[1:]):
                continue
            if not hasattr(self.mx, name) or name in _UNUSED_STATIC:
                continue  # not used by MJX (names, mesh BVH, light defaults, ...)
            if not isinstance(getattr(self.mx, name), jax.Array):
                raise RuntimeError(f"model field {name} differs between blocks but is static "
                                   "in mjx.Model: one model cannot serve all blocks")
            out.append(name)
        return tuple(out)

    def row(self, block_id: jax.Array) -> jax.Array:
        """Table row int32[] of a (traced) block id: clipped into the set's id range; an id in
        a gap of the range gives row 0."""
        bid = jnp.clip(jnp.asarray(block_id, jnp.int32), self._id_lo, self._id_hi)
        return self._rows[bid - self._id_lo]

    def model_for(self, block_index: jax.Array) -> mjx.Model:
        """The MJX model of table row `block_index` (0..N-1, traced ok): per-object fields and
        convex meshes gathered."""
        fields: dict[str, Any] = {k: v[block_index] for k, v in self._tables.items()}
        if self._convex and self._warp is None:
            fields["_impl.mesh_convex"] = tuple(
                jax.tree_util.tree_map(lambda x: x[block_index], c) for c in self._convex)
        return self.mx.tree_replace(fields)

    def mj_model_for_block(self, block_id: int) -> mujoco.MjModel:
        """A native MjModel of the scene with object `block_id` (the model MJX simulates)."""
        return copy_model(self._mj_models[self.objects.index(block_id)])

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
        if not self._convex:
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
        """Control sequence f32[N, 6] of a grasp at gripper pose (x, y, yaw) (world)."""
        n = self.n_steps
        g = jnp.asarray(gripper_pose, jnp.float32)
        ones = jnp.ones((n,), jnp.float32)
        fing = jnp.asarray(self._finger_profile)
        return jnp.stack([g[0] * ones, g[1] * ones, jnp.asarray(self._z_profile),
                          g[2] * ones, fing, fing], axis=-1)

    def initial_qpos(self, state: State, gripper_pose: jax.Array) -> jax.Array:
        """qpos f32[13] at the start of the episode (layout in the module docstring)."""
        i = self.row(state.block_id)
        p = state.pose
        g = jnp.asarray(gripper_pose, jnp.float32)
        return jnp.concatenate([
            jnp.stack([p[0], p[1], self._com_height[i]]), _quat_yaw(p[2]),
            jnp.stack([g[0], g[1], jnp.float32(Z_HIGH), g[2]]), jnp.zeros((2,), jnp.float32)])

    def _prepare(self, state: State, action: jax.Array, d0: Any = None):
        action = jnp.asarray(action, jnp.float32)
        if action.shape != (3,):
            raise ValueError(f"action: expected shape (3,) per world (vmap for a batch), "
                             f"got {action.shape}")
        chex.assert_shape(state.pose, (3,))
        chex.assert_shape(state.block_id, ())
        bad_action = ~jnp.all(jnp.isfinite(action))
        a = jnp.where(bad_action, 0.0, jnp.clip(action, -1.0, 1.0))
        g = action_to_pose(a, self.config)
        i = self.row(state.block_id)
        m = self.model_for(i)
        d = (self._d0 if d0 is None else d0).replace(qpos=self.initial_qpos(state, g))
        return m, d, self.controls(g), bad_action, i

    def _outcome(self, d, bad_action, i, gz, warp=None):
        com_h = self._com_height[i]
        finite = jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel))
        nan = ~finite | bad_action
        if warp is not None:  # impl="warp": contacts or constraint rows were dropped
            nan = nan | warp["overflow"]
        lift = jnp.where(nan, 0.0, d.qpos[2] - com_h)
        tilt = jnp.where(nan, 0.0, tilt_deg(d.qpos[3:7]))
        success = (lift >= self.config.success_rise) & ~nan
        info = dict(lift=lift, tilt=tilt, nan=nan, success=success,
                    block_pos=jnp.where(nan, 0.0, d.qpos[0:3]),
                    finger_gap=jnp.where(nan, 0.0, 2 * OPEN_HALF - d.qpos[11] - d.qpos[12]),
                    tip_z=jnp.where(nan, 0.0, gz[self._grip_step] - TIP_BELOW_BASE))
        if warp is not None:
            info.update(warp)
        return success.astype(jnp.float32), info

    def _on_warp(self, name: str, fn, *args):
        """fn(*args, d0) per world on MuJoCo Warp, d0's contact pool sized to the call's
        worlds (`mjwarp.pooled`; one per name)."""
        if name not in self._pooled:
            self._pooled[name] = mjwarp.pooled(fn, self._warp.data)
        return self._pooled[name](*args)

    def _scan_warp(self, m, d, ctrl, record):
        """(final d, record(d) of every step, the budget's use: overflow bool[] (any step
        overflowed), nefc int32[] (this world's most constraint rows in a step), nacon
        int32[] (the call's most contacts in a step, all its worlds together))."""
        def body(d, c):
            d = mjx.step(m, d.replace(ctrl=c))
            return d, (record(d), self._warp.overflow(d), d._impl.nefc, d._impl.nacon[0])

        d, (rec, over, nefc, nacon) = jax.lax.scan(body, d, ctrl)
        return d, rec, dict(overflow=jnp.any(over), nefc=jnp.max(nefc), nacon=jnp.max(nacon))

    def _grasp_warp(self, state, action, d0):
        m, d, ctrl, bad_action, i = self._prepare(state, action, d0)
        d, gz, budget = self._scan_warp(m, d, ctrl, lambda d: d.qpos[9])
        return self._outcome(d, bad_action, i, gz, budget)

    def grasp(self, state: State, action: jax.Array) -> tuple[jax.Array, dict[str, jax.Array]]:
        """Simulate one grasp (see the module docstring). action f32[3] in [-1, 1]^3.

        Returns reward f32[] (1 iff the block's COM ends >= success_rise above its resting
        height, finite state), info: lift f32[] (m, final COM z minus resting COM z), tilt f32[]
        (deg, block z axis vs world z), nan bool[], success bool[], block_pos f32[3] (m, final
        COM), finger_gap f32[] (m, final inner gap), tip_z f32[] (m, fingertip height above
        the table at the end of the close phase: ~GRASP_TIP_Z = 0.01 unless a finger landed on
        the block). Under impl="warp" info also has overflow bool[] (the world needed more
        constraint rows, or its call more contacts, than EnvConfig.warp_contacts gives; it
        then scores 0 with nan True), nefc int32[] (the world's most constraint rows in one
        step) and nacon int32[] (the call's most contacts in one step, all worlds together).
        """
        if self._warp is not None:
            return self._on_warp("grasp", self._grasp_warp, state, action)
        m, d, ctrl, bad_action, i = self._prepare(state, action)

        def body(d, c):
            d = mjx.step(m, d.replace(ctrl=c))
            return d, d.qpos[9]

        d, gz = jax.lax.scan(body, d, ctrl)
        return self._outcome(d, bad_action, i, gz)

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
        if self._warp is not None:
            return self._on_warp(f"frames{every}", functools.partial(self._frames, every=every),
                                 state, action)
        return self._frames(state, action, None, every=every)

    def _frames(self, state: State, action: jax.Array, warp_d0: Any, every: int):
        m, d, ctrl, bad_action, i = self._prepare(state, action, warp_d0)
        gripper = self.gripper_geoms if warp_d0 is None else self._warp.gripper_geoms
        geoms = jnp.array((*self.cube_geoms, *gripper))
        d0 = mjx.kinematics(m, d)
        budget = None

        def record(d):
            return d.geom_xpos[geoms], d.geom_xmat[geoms], d.qpos[9]

        def body(d, c):
            d = mjx.step(m, d.replace(ctrl=c))
            return d, record(d)

        if warp_d0 is None:
            d, (xpos, xmat, gz) = jax.lax.scan(body, d, ctrl)
        else:
            d, (xpos, xmat, gz), budget = self._scan_warp(m, d, ctrl, record)
        xpos = jnp.concatenate([d0.geom_xpos[geoms][None], xpos[every - 1::every]])
        xmat = jnp.concatenate([d0.geom_xmat[geoms][None], xmat[every - 1::every]])
        steps = np.concatenate([[0], np.arange(every, self.n_steps + 1, every)])
        reward, info = self._outcome(d, bad_action, i, gz, budget)
        half = jnp.concatenate([self._cube_half[i],
                                m.geom_size[jnp.array(gripper)]])
        valid = jnp.concatenate([self._cube_valid[i], jnp.ones((3,), bool)])
        k = len(self.cube_geoms)
        return dict(t=jnp.asarray(steps * self.config.dt, jnp.float32), box_pos=xpos,
                    box_mat=xmat.reshape(xmat.shape[:2] + (3, 3)), box_half=half,
                    box_valid=valid, is_gripper=jnp.arange(k + 3) >= k,
                    reward=reward, info=info)

    # ------------------------------------------------------------------ native MuJoCo
    def native_inputs(self, state: State, action) -> tuple[np.ndarray, np.ndarray]:
        """(qpos f64[13], ctrl f64[N, 6]) of the same episode, for native MuJoCo."""
        a = np.clip(np.asarray(action, np.float32), -1, 1)
        g = action_to_pose(a, self.config)
        return (np.asarray(self.initial_qpos(state, g), np.float64),
                np.asarray(self.controls(g), np.float64))

    def grasp_native(self, state: State, action) -> tuple[float, dict[str, float]]:
        """The same episode with C MuJoCo (mj_step) on this block's MjModel (for tests)."""
        row = int(self.row(int(state.block_id)))
        m = self._mj_models[row]
        d = mujoco.MjData(m)
        qpos, ctrl = self.native_inputs(state, action)
        d.qpos[:] = qpos
        for c in ctrl:
            d.ctrl[:] = c
            mujoco.mj_step(m, d)
        finite = bool(np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())
        com_h = float(self.objects.tables.com_height[row])
        lift = float(d.qpos[2] - com_h) if finite else 0.0
        tilt = float(tilt_deg(d.qpos[3:7], np))
        success = finite and lift >= self.config.success_rise
        return float(success), dict(lift=lift, tilt=tilt if finite else 0.0, nan=not finite,
                                    success=success, block_pos=d.qpos[0:3].copy())


__all__ = [
    "State", "GraspEnv", "action_to_pose", "pose_to_action", "grasp_to_world", "wrap_yaw",
    "make_xml", "mj_model_for_block", "phase_steps", "control_profile", "OPEN_HALF",
    "GRIPPER_GROUP", "QPOS_BLOCK", "QPOS_GRIPPER", "QPOS_FINGERS",
]


# ----------------------------------------------------------------------------- as a DDPG task

ACTION_DIM = 3  # (x, y, yaw) in [-1, 1]^3 (`action_to_pose`)
CRITIC_OUTPUT = "probability"  # Q is the predicted success probability of a grasp


def obs_shape(config: EnvConfig) -> tuple[int, int, int]:
    """Shape of one observation (`GraspEnv.observe`): (S, S, 4), RGB + depth, uint8."""
    s = config.camera.image_size
    return (s, s, 4)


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


@dataclasses.dataclass(frozen=True)
class GraspTask:
    """The grasp world as a DDPG task (`wce_mjx.ddpg.Task`): `n` worlds, one-step episodes
    (`step` grasps, scores, and puts a fresh random block of `block_ids`, default the set's
    training objects (the catalog's 7), uniform per episode, in every world)."""

    env: GraspEnv
    block_ids: tuple[int, ...] = ()  # () = env.objects.train_ids

    def __post_init__(self) -> None:
        if not self.block_ids:
            ids = self.env.objects.train_ids
            if not ids:
                raise ValueError(f"{self.env.objects.path.name}: the object set has no "
                                 "training objects (split \"train\") to train on")
            object.__setattr__(self, "block_ids", ids)
        for b in self.block_ids:
            self.env.objects.index(b)
    action_dim: int = ACTION_DIM
    critic_output: str = CRITIC_OUTPUT
    periodic_dims: tuple[int, ...] = (2,)  # yaw: the gripper is symmetric under a half turn

    @property
    def obs_shape(self) -> tuple[int, ...]:
        return obs_shape(self.env.config)

    def reset(self, key: chex.PRNGKey, n: int) -> Any:
        k_id, k_pose = jax.random.split(key)
        ids = jax.random.choice(k_id, jnp.asarray(self.block_ids, jnp.int32), (n,))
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
