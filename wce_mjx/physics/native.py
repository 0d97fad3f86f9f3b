"""C MuJoCo inside the jitted world (`EnvConfig.impl = "native"`): each world's episode is
`mj_step` on its object's own compiled MjModel (`scene.Scene.models`), in float64, run on the
host through a JAX host callback.

One host call per batch: the callback batches as `jax.pure_callback`'s
`vmap_method="broadcast_all"` does, so a (nested) `jax.vmap` hands it every world at once
(leading axes = the mapped axes, outermost first), and `mujoco.rollout` simulates them on a
persistent pool of one thread per CPU core (built on the first call, one per Physics). Each
world starts from qpos0 (qvel, time, warmstart 0) under its control rows, exactly as
`lab.native.grasp`'s `mj_step` loop does (bit-identical states:
tests/test_physics_native.py); outputs are cast to float32.

Geom poses (`geoms`, for `GraspEnv.grasp_frames`) are `mj_kinematics` of the state each step
started from, on the host after the rollout (index 0 and 1: qpos0; index t: qpos after step
t - 1), as MJX's forward pass of step t computes them.

`Rollout.dropped` is True for a world MuJoCo warned about (a diverged state that it reset,
a full constraint arena): `mujoco.rollout` stops such a world at that step and repeats its
last state, so its final time falls short of N x dt; the world scores it 0 with
info["nan"] = True. (An `mj_step` loop would instead go on from the reset state.)

Why not `jax.pure_callback` itself: it `device_put`s its operands to the CPU before calling
back, and XLA's CPU client copies a buffer over 100 KiB on its thread pool, which, with
several CPU devices (`--xla_force_host_platform_device_count`), the devices waiting for the
callback's result already hold: the program deadlocks (2-core CPU, 2 and 4 devices, any
operand over 102,400 bytes, e.g. the controls of 20 worlds). `host_call` is
pure_callback's own lowering (JAX's `emit_python_callback` with pure_callback's sharding
rule) and batching rule (`ffi_batching_rule`, "broadcast_all") on a primitive of its own
whose callback gets the operands as numpy arrays, with no copy. It uses JAX internals
(jax._src, checked for jax 0.10.2) that a JAX upgrade may move: tests/test_physics_native.py
and tests/test_multidevice.py exercise every path.

Limits: not differentiable; the simulation runs on the host whatever the device (a
GPU-resident batch is copied to the host and back every call); under `jax.sharding`
auto-partitioning the callback runs once, on the first device, with the whole batch gathered
(XLA's maximal sharding for host callbacks: correct, no device parallelism; the pool's
threads are the parallelism). Host callbacks keep the program out of JAX's persistent
compilation cache. EnvConfig.max_contact_points (MJX's) does not apply: validation asks for
-1.
"""

from __future__ import annotations

import functools
import os
import threading
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax._src import callback as jax_callback
from jax._src import core, dispatch, ffi
from jax._src.interpreters import batching, mlir
from mujoco import rollout as mj_rollout

from wce_mjx.physics.interface import Rollout
from wce_mjx.scene import NQ, NU, NV, Scene

FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS

# ----------------------------------------------------------------------------- host call
_host_p = core.Primitive("wce_native_host_call")
_host_p.multiple_results = True
dispatch.prim_requires_devices_during_lowering.add(_host_p)
_host_p.def_impl(functools.partial(dispatch.apply_primitive, _host_p))
_host_p.def_abstract_eval(lambda *avals, callback, result_avals, vmap_method: result_avals)
batching.primitive_batchers[_host_p] = functools.partial(ffi.ffi_batching_rule, _host_p)


def _host_lowering(ctx, *args, callback, result_avals, vmap_method):
    del result_avals, vmap_method
    sharding = jax_callback._callback_op_sharding(ctx.module_context.axis_context, None,
                                                  ctx.avals_out)
    out, _, _ = jax_callback.emit_python_callback(
        ctx, callback, None, list(args), ctx.avals_in, ctx.avals_out, has_side_effect=False,
        returns_token=False, sharding=sharding)
    return out


mlir.register_lowering(_host_p, _host_lowering, cacheable=False)


def host_call(callback: Callable[..., tuple[np.ndarray, ...]],
              result_shapes: tuple[jax.ShapeDtypeStruct, ...], *args: jax.Array
              ) -> tuple[jax.Array, ...]:
    """`jax.pure_callback(callback, result_shapes, *args, vmap_method="broadcast_all")`
    whose callback gets numpy arrays that were never copied to a device (module docstring):
    under vmap every argument gets the mapped axes in front, broadcast where unmapped, and
    every result must have them too."""
    avals = tuple(core.ShapedArray(r.shape, r.dtype) for r in result_shapes)
    return tuple(_host_p.bind(*args, callback=callback, result_avals=avals,
                              vmap_method="broadcast_all"))


def cpu_threads() -> int:
    """CPU cores this process may run on (its affinity mask), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


class Native:
    """The set's objects in C MuJoCo, multithreaded, behind `host_call` (module docstring).
    threads: the pool's size (default: the CPU cores)."""

    impl = "native"

    def __init__(self, scene: Scene, threads: int | None = None):
        self.models = scene.models  # read only (shared with the scene)
        if len({m.signature for m in self.models}) != 1:
            raise RuntimeError("impl native: the objects' models differ in size signature; "
                               "one rollout cannot simulate them together")
        m = self.models[0]
        self.dt = float(m.opt.timestep)
        self.threads = threads or cpu_threads()
        d = mujoco.MjData(m)
        self._state0 = np.zeros(mujoco.mj_stateSize(m, FULL))
        mujoco.mj_getState(m, d, self._state0, FULL)  # time 0, the model's qpos0, qvel 0
        t = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME)
        q = t + mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_QPOS)
        self._time, self._qpos, self._qvel = 0, slice(t, q), slice(q, q + NV)
        self._lock = threading.Lock()  # the pool and its per-thread MjData serve one call
        self._pool: mj_rollout.Rollout | None = None
        self._datas: list[mujoco.MjData] = []
        self._kin = d  # scratch data for mj_kinematics (under the lock)

    def _ensure_pool(self) -> None:
        if self._pool is None:
            self._pool = mj_rollout.Rollout(nthread=self.threads)
            self._datas = [mujoco.MjData(self.models[0]) for _ in range(self.threads)]

    def simulate(self, rows: np.ndarray, qpos0: np.ndarray, ctrl: np.ndarray,
                 geoms: tuple[int, ...] = ()) -> tuple[np.ndarray, ...]:
        """Host side, B worlds: rows int[B], qpos0 [B, nq], ctrl [B, N, nu] (any float
        dtype; simulated in float64) -> qpos f32[B, N, nq], qvel f32[B, nv], dropped
        bool[B], and with geoms: xpos f32[B, N + 1, G, 3], xmat f32[B, N + 1, G, 3, 3]."""
        rows = np.asarray(rows, np.int64).reshape(-1)
        b, n = rows.size, int(np.shape(ctrl)[-2])
        x0 = np.tile(self._state0, (b, 1))
        x0[:, self._qpos] = np.asarray(qpos0, np.float64).reshape(b, NQ)
        c = np.ascontiguousarray(np.asarray(ctrl, np.float64).reshape(b, n, NU))
        state = np.empty((b, n, x0.shape[1]))
        models = [self.models[r] for r in rows]
        with self._lock:
            self._ensure_pool()
            if b:
                self._pool.rollout(models, self._datas, x0, c, state=state)
            dropped = state[:, -1, self._time] < (n - 0.5) * self.dt
            out = (state[:, :, self._qpos].astype(np.float32),
                   state[:, -1, self._qvel].astype(np.float32), dropped)
            if geoms:
                out += self._poses(models, x0[:, self._qpos], state[:, :, self._qpos], geoms)
        return out

    def _poses(self, models, qpos0, qpos, geoms):
        """World poses of `geoms` at the start of every step (and the first state)."""
        g = np.asarray(geoms)
        b, n = qpos.shape[:2]
        xpos = np.empty((b, n + 1, len(g), 3), np.float32)
        xmat = np.empty((b, n + 1, len(g), 3, 3), np.float32)
        d = self._kin
        for i, m in enumerate(models):
            starts = np.concatenate([qpos0[i][None], qpos0[i][None], qpos[i, :-1]])
            for t, q in enumerate(starts):
                d.qpos[:] = q
                mujoco.mj_kinematics(m, d)
                xpos[i, t] = d.geom_xpos[g]
                xmat[i, t] = d.geom_xmat[g].reshape(-1, 3, 3)
        return xpos, xmat

    def _callback(self, geoms: tuple[int, ...]):
        def host(row, qpos0, ctrl):
            lead = np.shape(row)  # the mapped axes (broadcast_all: every input has them)
            out = self.simulate(np.asarray(row), np.asarray(qpos0), np.asarray(ctrl), geoms)
            return tuple(x.reshape(lead + x.shape[1:]) for x in out)
        return host

    def rollout(self, row: jax.Array, qpos0: jax.Array, ctrl: jax.Array,
                geoms: tuple[int, ...] = ()) -> Rollout:
        """`Physics.rollout` (physics/interface.py)."""
        n = int(ctrl.shape[0])
        if ctrl.shape != (n, NU) or qpos0.shape != (NQ,) or jnp.shape(row) != ():
            raise ValueError(f"rollout: expected row [], qpos0 [{NQ}], ctrl [N, {NU}] per "
                             f"world, got {jnp.shape(row)}, {qpos0.shape}, {ctrl.shape}")
        f32 = jnp.float32
        shapes: list[Any] = [jax.ShapeDtypeStruct((n, NQ), f32), jax.ShapeDtypeStruct((NV,), f32),
                             jax.ShapeDtypeStruct((), jnp.bool_)]
        if geoms:
            shapes += [jax.ShapeDtypeStruct((n + 1, len(geoms), 3), f32),
                       jax.ShapeDtypeStruct((n + 1, len(geoms), 3, 3), f32)]
        out = host_call(self._callback(tuple(geoms)), tuple(shapes),
                        jnp.asarray(row, jnp.int32), jnp.asarray(qpos0, f32),
                        jnp.asarray(ctrl, f32))
        qpos, qvel, dropped = out[:3]
        xpos, xmat = out[3:] if geoms else (None, None)
        return Rollout(qpos=qpos, qvel=qvel, geom_xpos=xpos, geom_xmat=xmat, dropped=dropped,
                       stats={})
