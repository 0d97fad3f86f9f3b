"""MuJoCo Warp through MJX (`EnvConfig.impl = "warp"`): the world's physics on MuJoCo Warp,
and what it needs beyond MJX's JAX implementation (physics/mjx_jax.py, whose per-object
tables and step scan it shares). docs/warp.md has the measurements behind each point.

One model for every object. MuJoCo Warp lets a model field differ per world only where
`mujoco.mjx.warp.types._BATCH_DIM["Model"]` says so, and MJX passes a field per world only
if it is an array of `mjx.Model` (geom_dataid, which mesh a geom is, is batched in MuJoCo
Warp but a static numpy field of `mjx.Model`, one for all worlds). Every field that differs
between a set's polycube models is among them (geom_pos, geom_size, geom_aabb, geom_rbound,
body_mass, body_inertia, body_iquat, body_invweight0, body_subtreemass, dof_invweight0, ...)
except dof_M0, which MuJoCo Warp does not read; they are gathered by object row as under
impl="jax". Mesh vertices may not differ per world, so the model of a set with meshes
(`combined_model`) holds every mesh object's convex parts as geoms of the block body at
once, in place of the part slots; per object, the parts of the other objects are parked:
geom_margin PARK_MARGIN (-1 m; MuJoCo Warp adds the two geoms' margins and makes a contact
only where they are nearer than that, i.e. interpenetrate by more than 1 m), so they never
touch anything, and the block's mass and inertia are explicit, so they weigh nothing. The
box slots are the first object's, gathered per object as under impl="jax".

Contacts. A MuJoCo Warp Data holds one pool of `naconmax` contacts that every world of a
call shares, and `njmax` constraint rows per world; a contact or row past either is dropped
(the counters nacon and nefc still count it). `pooled` sizes the pool from the number of
worlds a call maps over (naconmax = worlds x EnvConfig.warp_contacts, nested vmaps
multiplied), so `jax.vmap(env.grasp)` needs no batch size up front, and `WarpWorld.overflow`
flags a step that needed more: the world then scores it 0 (`Rollout.dropped`).

`warp` itself is imported only when an impl="warp" world is built (`require`).
"""

from __future__ import annotations

import contextlib
import functools
import io
import warnings
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from wce_mjx.config import ConfigError, EnvConfig
from wce_mjx.physics.interface import Rollout
from wce_mjx.physics.mjx_jax import per_object_fields, scan
from wce_mjx.scene import Scene

MISSING = ("env.impl: 'warp' needs MuJoCo Warp: pip install 'wce_mjx[warp]' "
           "(warp-lang==1.18.0)")
ROWS_PER_CONTACT = 4  # constraint rows of a pyramidal condim-3 contact: 2 x (condim - 1)


def require() -> Any:
    """`mujoco.mjx` with MuJoCo Warp importable; ConfigError (one line) if it is not."""
    try:
        import warp  # noqa: F401
    except ImportError:
        raise ConfigError(MISSING) from None
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx
        from mujoco.mjx import warp as mjx_warp
    if not mjx_warp.WARP_INSTALLED:
        raise ConfigError(MISSING)
    return mjx


def graph_mode(name: str) -> Any:
    """EnvConfig.warp_graph -> `mjx.put_model`'s graph_mode (None: MJX's own choice);
    ConfigError where JAX's backend cannot run it (Warp's own graphs need CUDA)."""
    if jax.default_backend() != "cpu":
        warnings.warn("env.impl 'warp' on a GPU: this project's GPU measurement (docs/warp.md) "
                      "found its outcomes right at 16 worlds a call or fewer and wrong from 64 "
                      "on (no constraint rows: no block lifts) in graph mode 'warp', and 'none' "
                      "the same where measured; check its outcomes at your batch size",
                      stacklevel=2)
    if name == "auto":
        return None
    if name.startswith("warp") and jax.default_backend() == "cpu":
        raise ConfigError(f"env.warp_graph: {name!r} needs a GPU (Warp captures CUDA graphs); "
                          "on a CPU use 'auto', 'jax' or 'none'")
    from mujoco.mjx.warp import types as mjxw_types
    return getattr(mjxw_types.GraphMode, name.upper())


def _quiet(mx: Any) -> Any:
    """The model with MuJoCo Warp's iteration-limit prints off (at 4 Newton iterations every
    step reaches the limit by design); its buffer-overflow prints stay on."""
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType
    keep = int(mx.opt._impl.warn_overflow) & ~int(
        OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS)
    return mx.replace(opt=mx.opt.replace(_impl=mx.opt._impl.replace(warn_overflow=keep)))


def combined_model(spec: mujoco.MjSpec, parts: list[list[np.ndarray]]
                   ) -> tuple[mujoco.MjModel, np.ndarray]:
    """The first object's scene (`spec`, changed in place) with its part slots replaced by
    every object's own convex parts (`parts[r]`: vertices of object row r's parts; [] for a
    polycube) as mesh geoms of the block body, with the box slots' contact settings; and the
    owner row int32[G] of every geom (-1 for those no object owns: table, boxes, gripper)."""
    block, cube0 = spec.body("block"), spec.geom("cube0")
    for g in [g for g in block.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH]:
        mesh = g.meshname
        spec.delete(g)
        spec.delete(spec.mesh(mesh))
    names = []
    for r, row in enumerate(parts):
        for j, verts in enumerate(row):
            name = f"obj{r}_part{j}"
            spec.add_mesh(name=name, uservert=np.ravel(np.asarray(verts, np.float64)))
            block.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name,
                           contype=cube0.contype, conaffinity=cube0.conaffinity,
                           condim=cube0.condim, friction=cube0.friction, solref=cube0.solref,
                           solimp=cube0.solimp, material=cube0.material, group=cube0.group)
            names.append((r, name))
    m = spec.compile()
    owner = np.full(m.ngeom, -1, np.int32)
    for r, name in names:
        owner[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)] = r
    return m, owner


PARK_MARGIN = -1.0  # m, geom_margin of the parts of the objects not simulated in a world


def pooled(core: Callable[..., Any], make_data: Callable[[int], Any]) -> Callable[..., Any]:
    """A per-world function f(*args) from core(*args, d0), where d0 = make_data(W) is a
    MuJoCo Warp Data whose contact pool serves W worlds: W is 1 for an unmapped call and the
    product of the mapped axis sizes under (nested) `jax.vmap`, read by a custom vmap rule
    that folds the mapped axes into one before the call. (Each level of a nested vmap is
    traced, so the Data of its inner levels' worlds are built too, and cached, not run.)"""

    @functools.cache
    def batched(n: int) -> Callable[..., Any]:
        """args with a leading axis of n worlds -> outputs with that axis."""
        d0 = make_data(n)

        @jax.custom_batching.custom_vmap
        def f(*args):
            return jax.vmap(lambda *a: core(*a, d0))(*args)

        @f.def_vmap
        def rule(axis_size, in_batched, *args):
            args = jax.tree_util.tree_map(
                lambda x, b: x if b else jnp.broadcast_to(x, (axis_size, *x.shape)),
                args, tuple(in_batched))
            flat = jax.tree_util.tree_map(lambda x: x.reshape((axis_size * n, *x.shape[2:])),
                                          args)
            out = batched(axis_size * n)(*flat)
            out = jax.tree_util.tree_map(lambda x: x.reshape((axis_size, n, *x.shape[1:])),
                                         out)
            return out, jax.tree_util.tree_map(lambda _: True, out)

        return f

    def per_world(*args):
        out = batched(1)(*jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], args))
        return jax.tree_util.tree_map(lambda x: x[0], out)

    return per_world


class WarpWorld:
    """The MuJoCo Warp model of an object set and its Data per number of worlds.

    models: every object's own MjModel (table rows, in the set's order); spec0: the first
    object's scene; parts: every object's own convex parts (`Block.parts`; () for a
    polycube)."""

    def __init__(self, models: list[mujoco.MjModel], config: EnvConfig, spec0: mujoco.MjSpec,
                 parts: list[list[np.ndarray]]):
        self.mjx = mjx = require()
        self.config = config
        self.mj_model, self.owner = combined_model(spec0, [list(p) for p in parts])
        self._models = models
        self._check_combined(models)
        self.mx = _quiet(mjx.put_model(self.mj_model, impl="warp",
                                       graph_mode=graph_mode(config.warp_graph)))
        self._mw = [mjx.put_model(m, impl="warp") for m in models]
        m0 = models[0]
        ours = np.flatnonzero(self.owner < 0)
        theirs = np.flatnonzero(m0.geom_type != mujoco.mjtGeom.mjGEOM_MESH)
        self._geom_map = dict(zip(ours, theirs, strict=True))  # combined -> own geom id
        # own geom id -> combined geom id, for every geom but the part slots: the table and
        # box slots keep their ids, the gripper's come after all objects' parts
        self.geom_id = {int(own): int(c) for c, own in self._geom_map.items()}
        self.njmax = ROWS_PER_CONTACT * config.warp_contacts
        self._data: dict[int, Any] = {}

    def _check_combined(self, models: list[mujoco.MjModel]) -> None:
        """The combined model is the first object's but for the block's mesh geoms; each
        object's own parts compile to the same geoms as in its own model."""
        m0, mc = models[0], self.mj_model
        keep0 = m0.geom_type != mujoco.mjtGeom.mjGEOM_MESH
        contact = ("geom_contype", "geom_conaffinity", "geom_condim", "geom_friction",
                   "geom_solref", "geom_solimp", "geom_solmix", "geom_margin", "geom_gap",
                   "geom_priority", "geom_bodyid")
        for name in ("geom_type", "geom_pos", "geom_quat", "geom_size", *contact):
            if not np.array_equal(getattr(mc, name)[self.owner < 0], getattr(m0, name)[keep0]):
                raise RuntimeError(f"combined MuJoCo Warp model: {name} of its boxes, table "
                                   "or gripper differs from the first object's model")
        for g in np.flatnonzero(self.owner >= 0):
            for name in contact:
                if not np.array_equal(getattr(mc, name)[g], getattr(m0, name)[1]):
                    raise RuntimeError(f"combined MuJoCo Warp model: {name} of part geom {g} "
                                       "differs from the box slots'")
        layout = ("body_geomadr", "body_geomnum", "body_bvhadr", "body_bvhnum", "ngeom",
                  "nbuffer", "npolygonmax", "signature", "dof_length")  # sleep only, off
        for name in dir(m0):
            v = getattr(m0, name)
            if (name.startswith(("_", "geom_", "bvh_", "nbvh", "name", "nnames")) or "mesh" in name
                    or name in layout or not isinstance(v, np.ndarray | int)):
                continue
            w = getattr(mc, name)
            if np.shape(v) != np.shape(w) or not np.array_equal(v, w):
                raise RuntimeError(f"combined MuJoCo Warp model: {name} differs from the "
                                   "first object's model")
        for r, m in enumerate(models):
            own = np.flatnonzero(m.geom_type == mujoco.mjtGeom.mjGEOM_MESH)[
                :int(np.sum(self.owner == r))]
            for g, h in zip(np.flatnonzero(self.owner == r), own, strict=True):
                same = all(np.array_equal(getattr(mc, f)[g], getattr(m, f)[h])
                           for f in ("geom_pos", "geom_quat", "geom_size", "geom_rbound"))
                a, b = (x.mesh_vert[x.mesh_vertadr[x.geom_dataid[i]]:][
                    :x.mesh_vertnum[x.geom_dataid[i]]] for x, i in ((mc, g), (m, h)))
                if not (same and np.array_equal(a, b)):
                    raise RuntimeError(f"combined MuJoCo Warp model: part geom {g} of object "
                                       f"row {r} differs from geom {h} of its own model")

    def tables(self, fields: tuple[str, ...]) -> dict[str, jax.Array]:
        """[N, ...] tables of the per-object fields (`fields`, found on the objects' own
        models) as MuJoCo Warp holds them (its geom_aabb is [ngeom, 2, 3]): a geom field's
        box, table and gripper rows are the object's own, its part rows the combined
        model's; plus geom_margin (PARK_MARGIN on the other objects' parts) for a set with
        meshes."""
        out = {}
        geom = [name for name in fields if name.startswith("geom_")]
        parts = self.owner >= 0
        if parts.any() and "geom_margin" not in geom:
            geom.append("geom_margin")
        ours = np.array(sorted(self._geom_map))
        theirs = np.array([self._geom_map[g] for g in ours])
        for name in fields:
            if name not in geom:
                out[name] = np.stack([np.asarray(getattr(mw, name)) for mw in self._mw])
        for name in geom:
            rows = np.stack([np.asarray(getattr(self.mx, name))] * len(self._mw))
            for r, mw in enumerate(self._mw):
                rows[r, ours] = np.asarray(getattr(mw, name))[theirs]
            if name == "geom_margin":
                rows[:, parts] = np.where(
                    self.owner[parts][None] == np.arange(len(self._mw))[:, None],
                    rows[:, parts], PARK_MARGIN)
            out[name] = rows
        return {k: jnp.asarray(v) for k, v in out.items()}

    def data(self, worlds: int) -> Any:
        """A Data with the contact pool of `worlds` worlds (one per number of worlds)."""
        if worlds not in self._data:  # concrete arrays even when first asked for in a trace
            with jax.ensure_compile_time_eval():
                self._data[worlds] = self._make(worlds)
        return self._data[worlds]

    def _make(self, worlds: int) -> Any:
        return self.mjx.make_data(self.mj_model, impl="warp",
                                  naconmax=worlds * self.config.warp_contacts, njmax=self.njmax)

    def overflow(self, d: Any) -> jax.Array:
        """bool[]: this step needed more contacts (of the pool, all worlds together) or more
        constraint rows (of this world) than the Data holds."""
        return (d._impl.nacon[0] > d._impl.naconmax) | (d._impl.nefc > self.njmax)


class MjxWarp:
    """The set's objects on MuJoCo Warp (module docstring): `Physics` over a `WarpWorld`."""

    impl = "warp"

    def __init__(self, scene: Scene):
        models = list(scene.models)
        self._world = world = WarpWorld(models, scene.config, scene.spec(0),
                                        [b.parts for b in scene.objects.blocks])
        self.mx = world.mx
        self.block_fields = per_object_fields(models, self.mx)
        self._tables = world.tables(self.block_fields)  # the same fields as Warp holds them
        self._pooled: dict[tuple[int, ...], Callable[..., Any]] = {}

    @property
    def mj_model(self) -> mujoco.MjModel:
        """The one MjModel MuJoCo Warp simulates (`combined_model`)."""
        return self._world.mj_model

    def model(self, row: jax.Array) -> Any:
        """The MJX (Warp) model of object table row `row` (traced ok): per-object fields
        gathered; the parts of the other objects parked by their geom_margin."""
        return self.mx.tree_replace({k: v[row] for k, v in self._tables.items()})

    def rollout(self, row: jax.Array, qpos0: jax.Array, ctrl: jax.Array,
                geoms: tuple[int, ...] = ()) -> Rollout:
        """`Physics.rollout` (physics/interface.py); stats: overflow bool[] (a step needed
        more contacts or constraint rows than the Data holds; also `dropped`), nefc int32[]
        (this world's most constraint rows in a step), nacon int32[] (the call's most
        contacts in a step, all its worlds together). A part slot's geom has no pose here
        (the combined model has every object's parts instead): KeyError."""
        if geoms not in self._pooled:
            world = self._world
            ids = tuple(world.geom_id[g] for g in geoms)

            def core(row, qpos0, ctrl, d0):
                r, (over, nefc, nacon) = scan(
                    self.model(row), d0.replace(qpos=qpos0), ctrl, ids,
                    extra=lambda d: (world.overflow(d), d._impl.nefc, d._impl.nacon[0]))
                stats = dict(overflow=jnp.any(over), nefc=jnp.max(nefc), nacon=jnp.max(nacon))
                return r.replace(dropped=stats["overflow"], stats=stats)

            self._pooled[geoms] = pooled(core, world.data)
        return self._pooled[geoms](row, qpos0, ctrl)
