"""Spreading the batch axes (seeds of training, worlds/episodes of evaluation and search) over
the local devices, and over several hosts, with `jax.sharding` (no hand-made scheduler).

One 1-D mesh, axis name "batch", over the first `devices` devices. Arrays whose leading axis
is a batch axis are placed with `NamedSharding(mesh, P("batch"))`; XLA's SPMD partitioner then
runs every jitted function (which `vmap`s over that axis) on all devices with no
communication, since seeds and worlds are independent. Everything else is replicated.

Device count and results: every seed / world computes the same per-item program on any number
of devices, so results do not depend on the device count, up to the floating-point
differences XLA may introduce when a per-device batch is smaller (tests/test_multidevice.py
compares 1 and 4 CPU devices).

Several hosts: call `initialize_distributed()` (it wraps `jax.distributed.initialize`, which
reads the coordinator from the environment on managed clusters, or takes
`coordinator_address`, `num_processes`, `process_id`) in every process before anything else,
then run the same command in every process: `jax.devices()` is then the global device list
and the mesh spans all hosts (`python -m wce_mjx.train --distributed ...`).
"""

from __future__ import annotations

import math
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from wce_mjx.config import ConfigError

AXIS = "batch"


def initialize_distributed(**kwargs: Any) -> None:
    """Join a multi-host JAX job (`jax.distributed.initialize`); a no-op when already joined."""
    if jax.distributed.is_initialized():
        return
    jax.distributed.initialize(**kwargs)


def resolve_devices(requested: int | None, batch: int | None = None,
                    what: str = "seeds") -> int:
    """How many devices to use for a leading axis of size `batch` (None: a padded axis, such
    as evaluation episodes, which fits any count).

    requested None (default: all devices): the largest count <= jax.device_count() that
    divides `batch`. An explicit count must divide `batch` and not exceed the devices.
    """
    available = jax.device_count()
    if requested is not None and not 1 <= requested <= available:
        raise ConfigError(f"--devices: must be in 1..{available} (devices present), "
                          f"got {requested}")
    if batch is None:
        return requested or available
    if requested is None:
        return max(d for d in range(1, min(available, batch) + 1) if batch % d == 0)
    if batch % requested:
        raise ConfigError(f"--devices: {what} ({batch}) must be a multiple of devices "
                         f"({requested}); use --devices {math.gcd(batch, requested)}")
    return requested


def make_mesh(devices: int) -> Mesh:
    """A 1-D mesh over the first `devices` devices."""
    return Mesh(np.asarray(jax.devices()[:devices]), (AXIS,))


def batch_sharding(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, PartitionSpec(AXIS))


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, PartitionSpec())


def shard_batch(tree: Any, mesh: Mesh) -> Any:
    """Place every leaf of `tree` split along its leading (batch) axis over the mesh."""
    return jax.device_put(tree, batch_sharding(mesh))


def local_sharding() -> jax.sharding.SingleDeviceSharding:
    """This process's first device: where a state without a mesh lives (fresh or restored)."""
    return jax.sharding.SingleDeviceSharding(jax.local_devices()[0])


def commit_local(tree: Any) -> Any:
    """Place every leaf of `tree` on `local_sharding()`, committed, as a checkpoint restores
    it: jit's program for committed inputs carries sharding annotations, so a state placed
    this way compiles to the same program (and persistent-cache entry) as a resumed one."""
    return jax.device_put(tree, local_sharding())


def pad_to(n: int, devices: int) -> int:
    """The smallest multiple of `devices` that is >= n."""
    return -(-n // devices) * devices


def mesh_for(requested: int | None, batch: int | None = None, what: str = "seeds"
             ) -> Mesh | None:
    """The mesh to use, or None for a single device (no sharding annotations at all)."""
    n = resolve_devices(requested, batch, what)
    return make_mesh(n) if n > 1 else None


def add_device_args(parser: Any) -> None:
    """--devices and --distributed, shared by the train / evaluate / ablate command lines."""
    parser.add_argument("--devices", type=int, default=None,
                        help="devices to spread the batch axis over (default: all local "
                             "devices; for training, the most that divide --seeds)")
    parser.add_argument("--distributed", action="store_true",
                        help="join a multi-host job first (jax.distributed.initialize; the "
                             "coordinator comes from the cluster environment or "
                             "JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID)")


def setup(args: Any) -> None:
    """Act on --distributed (must run before any other JAX call)."""
    if getattr(args, "distributed", False):
        import os

        kw = {}
        if "JAX_COORDINATOR_ADDRESS" in os.environ:
            kw = dict(coordinator_address=os.environ["JAX_COORDINATOR_ADDRESS"],
                      num_processes=int(os.environ["JAX_NUM_PROCESSES"]),
                      process_id=int(os.environ["JAX_PROCESS_ID"]))
        initialize_distributed(**kw)


def to_host(x: jax.Array) -> np.ndarray:
    """A (possibly sharded, possibly multi-host) array as one numpy array on every host."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)
