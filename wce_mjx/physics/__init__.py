"""The world's physics, one implementation per `EnvConfig.impl` behind one interface
(physics/interface.py: `Physics.rollout` -> `Rollout`).

    jax     MJX's JAX implementation (physics/mjx_jax.py), the default
    warp    MuJoCo Warp through MJX (physics/mjx_warp.py; the `warp` extra, docs/warp.md)
    native  C MuJoCo on each object's own MjModel (`mujoco.rollout`, one thread per CPU
            core) on the host behind a JAX host callback (physics/native.py; not
            differentiable)

Another implementation is one more module with a class built from a `scene.Scene` that has
`impl` and `rollout`, named in IMPLEMENTATIONS (and in config.IMPLS, which validates the
flag); the world (env.py) does not change. An implementation's module is imported only when a
world asks for it: `native` reaches into JAX internals and `warp` needs its extra, neither of
which a run of another implementation should depend on.
"""

from __future__ import annotations

import importlib

from wce_mjx.physics.interface import Physics, Rollout
from wce_mjx.scene import Scene

IMPLEMENTATIONS = {  # impl -> (module, class)
    "jax": ("wce_mjx.physics.mjx_jax", "MjxJax"),
    "warp": ("wce_mjx.physics.mjx_warp", "MjxWarp"),
    "native": ("wce_mjx.physics.native", "Native"),
}


def make(scene: Scene) -> Physics:
    """The implementation `scene.config.impl` names, built for the scene's objects."""
    impl = scene.config.impl
    if impl not in IMPLEMENTATIONS:
        raise ValueError(f"env.impl: must be one of {tuple(IMPLEMENTATIONS)}, got {impl!r}")
    module, name = IMPLEMENTATIONS[impl]
    return getattr(importlib.import_module(module), name)(scene)


__all__ = ["IMPLEMENTATIONS", "Physics", "Rollout", "make"]
