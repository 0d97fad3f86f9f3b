"""What the world asks of a physics implementation: one open-loop episode of one world.

An implementation is built once per world from its `scene.Scene` (every object's compiled
MjModel) and simulates, per world, object row `row` from the initial state `qpos0` under the
control sequence `ctrl` (the targets of the scene's servos, one row per step). It must be a
pure JAX function of its traced arguments that the world may `jax.vmap` (any depth) and
`jax.jit`: MJX runs in the trace itself, C MuJoCo behind a host callback (physics/native.py).
The scene's layout (`scene.Layout` geom ids, the QPOS_* / CTRL_* slices) is the interface's
coordinate system whatever model the implementation simulates inside.
"""

from __future__ import annotations

from typing import Protocol

import flax.struct
import jax


@flax.struct.dataclass
class Rollout:
    """One world's simulated episode of N steps (nq, nv: scene.NQ, scene.NV)."""

    qpos: jax.Array  # f32[N, nq]: the state after each step
    qvel: jax.Array  # f32[nv]: the velocities after the last step
    # f32[N + 1, G, 3] and f32[N + 1, G, 3, 3] (columns = geom axes): world poses of the G
    # geoms asked for, at the start (index 0) and as step t left them (index t: MuJoCo's
    # forward pass of that step, i.e. of the state before its integration); None if G = 0
    geom_xpos: jax.Array | None
    geom_xmat: jax.Array | None
    # bool[]: the implementation dropped contacts or constraint rows this world needed, or
    # (native) MuJoCo warned and stopped it: its outcome cannot be trusted, the world scores
    # it 0; False where nothing is ever dropped
    dropped: jax.Array
    # the implementation's own diagnostics, added to the grasp's info (jax: none; warp:
    # overflow, nefc, nacon: docs/warp.md)
    stats: dict[str, jax.Array]


class Physics(Protocol):
    """A physics implementation (`wce_mjx.physics.make` picks one by EnvConfig.impl)."""

    impl: str  # the EnvConfig.impl that names it

    def rollout(self, row: jax.Array, qpos0: jax.Array, ctrl: jax.Array,
                geoms: tuple[int, ...] = ()) -> Rollout:
        """Simulate one world: object table row `row` int32[] (0..N_objects - 1, traced),
        qpos0 f32[nq], ctrl f32[N, nu]; `geoms` (static): scene geom ids whose poses to
        record."""
        ...
