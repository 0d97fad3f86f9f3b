"""MJX's JAX implementation (`EnvConfig.impl = "jax"`): one mjx.Model for every object.

Every model field that differs between the objects' compiled MjModels (geom_pos, geom_size,
geom_rbound, geom_aabb, body_mass, body_inertia, body_iquat, body_subtreemass,
body_invweight0, ...; found by comparison, `per_object_fields`) is stacked into an [N, ...]
table, and so are the convex meshes of the part slots (MJX's `mesh_convex`, padded to one
size per slot by repeating vertices, faces and edges, which changes no support or
separating-axis test); `model(row)` gathers them by object row (`Model.tree_replace`), so a
vmapped batch that mixes objects runs in one compiled program, and equals native MuJoCo on
each object's own MjModel (the same physics: outcomes agree, tests/test_objects.py).
The collision pairs are the scene's (box-mesh pairs run MJX's convex SAT).

`per_object_fields` and `scan` serve MuJoCo Warp through MJX too (physics/mjx_warp.py).
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

with contextlib.redirect_stdout(io.StringIO()):  # mujoco-mjx prints "Failed to import warp"
    from mujoco import mjx  # twice on import; the JAX implementation used here needs no warp

from wce_mjx.physics.interface import Rollout
from wce_mjx.scene import Scene

# Fields of the compiled models that may differ between objects yet are not gathered per
# object: geom_sameframe is static in mjx.Model but unused by its JAX implementation
# (mujoco-mjx 3.17); dof_length is static in MuJoCo Warp's model and read only by its
# sleeping islands, which are off. The mesh_* arrays are static too: MJX's collision reads
# the meshes only through `mesh_convex`, which is gathered per object instead.
UNUSED_STATIC = ("geom_sameframe", "dof_length")


def per_object_fields(models: list[mujoco.MjModel], mx: Any) -> tuple[str, ...]:
    """The fields of `mx` (an mjx.Model of models[0]) that differ between the objects' models;
    RuntimeError if one of them is static in `mx` (one model could not serve them all)."""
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
        if not hasattr(mx, name) or name in UNUSED_STATIC:
            continue  # not used by MJX (names, mesh BVH, light defaults, ...)
        if not isinstance(getattr(mx, name), jax.Array):
            raise RuntimeError(f"model field {name} differs between objects but is static "
                               "in mjx.Model: one model cannot serve all objects")
        out.append(name)
    return tuple(out)


def _pad_edge(x: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """x padded to `shape` by repeating its last entries along every axis."""
    return np.pad(x, [(0, t - n) for n, t in zip(x.shape, shape, strict=True)], mode="edge")


def convex_tables(models: list[mujoco.MjModel]) -> tuple[Any, ...]:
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


def scan(m: Any, d: Any, ctrl: jax.Array, geoms: tuple[int, ...] = (),
         extra: Callable[[Any], Any] | None = None) -> tuple[Rollout, Any]:
    """`mjx.step` of model m from data d under ctrl f32[N, nu]: the Rollout (geoms: ids in
    m, static; dropped False, no stats) and extra(d) of every step stacked (None if no
    extra)."""
    g = jnp.asarray(geoms, jnp.int32)

    def body(d, c):
        d = mjx.step(m, d.replace(ctrl=c))
        poses = (d.geom_xpos[g], d.geom_xmat[g]) if geoms else None
        return d, (d.qpos, poses, None if extra is None else extra(d))

    start = mjx.kinematics(m, d) if geoms else None
    d, (qpos, poses, rec) = jax.lax.scan(body, d, ctrl)
    xpos = xmat = None
    if geoms:
        xpos = jnp.concatenate([start.geom_xpos[g][None], poses[0]])
        xmat = jnp.concatenate([start.geom_xmat[g][None], poses[1]])
        xmat = xmat.reshape(xmat.shape[:2] + (3, 3))
    return Rollout(qpos=qpos, qvel=d.qvel, geom_xpos=xpos, geom_xmat=xmat,
                   dropped=jnp.bool_(False), stats={}), rec


class MjxJax:
    """The set's objects on MJX's JAX implementation (module docstring)."""

    impl = "jax"

    def __init__(self, scene: Scene):
        models = list(scene.models)
        self.mx = mjx.put_model(models[0], impl="jax")
        self.block_fields = per_object_fields(models, self.mx)
        self._tables = {name: jnp.asarray(np.stack([getattr(m, name) for m in models]))
                        for name in self.block_fields}
        self._convex = convex_tables(models) if scene.objects.max_parts else ()
        self._d0 = mjx.make_data(self.mx, impl="jax")

    def model(self, row: jax.Array) -> Any:
        """The mjx.Model of object table row `row` (traced ok): per-object fields and convex
        meshes gathered."""
        fields: dict[str, Any] = {k: v[row] for k, v in self._tables.items()}
        if self._convex:
            fields["_impl.mesh_convex"] = tuple(
                jax.tree_util.tree_map(lambda x: x[row], c) for c in self._convex)
        return self.mx.tree_replace(fields)

    def rollout(self, row: jax.Array, qpos0: jax.Array, ctrl: jax.Array,
                geoms: tuple[int, ...] = ()) -> Rollout:
        """`Physics.rollout` (physics/interface.py)."""
        return scan(self.model(row), self._d0.replace(qpos=qpos0), ctrl, geoms)[0]
