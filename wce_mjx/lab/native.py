"""The world's grasp in C MuJoCo (`mj_step` on each object's own MjModel), for tests and
benches: the same initial state and open-loop controls as `GraspEnv.grasp`, in float64."""

from __future__ import annotations

import mujoco
import numpy as np

from wce_mjx import env as E
from wce_mjx.scene import QPOS_BLOCK_POS, QPOS_BLOCK_QUAT, QPOS_BLOCK_Z


def inputs(env: E.GraspEnv, state: E.State, action) -> tuple[np.ndarray, np.ndarray]:
    """(qpos f64[nq], ctrl f64[N, nu]) of the episode `env.grasp(state, action)` simulates."""
    a = np.clip(np.asarray(action, np.float32), -1, 1)
    g = E.action_to_pose(a, env.config)
    return (np.asarray(env.initial_qpos(state, g), np.float64),
            np.asarray(env.controls(g), np.float64))


def grasp(env: E.GraspEnv, state: E.State, action) -> tuple[float, dict]:
    """(reward, info: lift, tilt, nan, success, block_pos) of the same episode in C MuJoCo."""
    row = int(env.row(int(state.block_id)))
    m = env.scene.models[row]
    d = mujoco.MjData(m)
    qpos, ctrl = inputs(env, state, action)
    d.qpos[:] = qpos
    for c in ctrl:
        d.ctrl[:] = c
        mujoco.mj_step(m, d)
    finite = bool(np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())
    com_h = float(env.objects.tables.com_height[row])
    lift = float(d.qpos[QPOS_BLOCK_Z] - com_h) if finite else 0.0
    tilt = float(E.tilt_deg(d.qpos[QPOS_BLOCK_QUAT], np))
    success = finite and lift >= env.config.success_rise
    return float(success), dict(lift=lift, tilt=tilt if finite else 0.0, nan=not finite,
                                success=success, block_pos=d.qpos[QPOS_BLOCK_POS].copy())
