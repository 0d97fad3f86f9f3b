"""Where an MJX grasp episode's device time goes: a `jax.profiler` trace of the compiled batch
`jit(vmap(env.grasp))`, its kernel time attributed to the stages of `mjx.step`.

The first thing to measure for "MJX at least 5x native MuJoCo" (BENCHMARKS.md): on a CPU the
box-box finger-cube collisions took 73% of a step, but a GPU may spend its time elsewhere
(the constraint solve, launch gaps). Stages (innermost jax.named_scope of each kernel's op
name, from the compiled module): collision, make_constraint, the rest of fwd_position
(kinematics, inertia), fwd_velocity, fwd_actuation, fwd_acceleration, solve (the Newton
solver), implicit (the integrator); "unattributed" is the rest (the episode's scan, our own
outcome code). On a CPU the events of while / conditional ops, which contain their bodies'
events, are left out (each op is counted once; the scopes' times still include the threads'
waits inside a fused op). MJX scopes
its forward stages itself but not collision and make_constraint inside fwd_position: this tool
wraps those two in scopes of their own while it traces (a scope only names ops; the compiled
physics is the same).

Under impl="warp" (`--impls jax,warp`) a step is one MuJoCo Warp call: its kernels are
MuJoCo Warp's own, outside the scopes, so its rows have the top kernels and no stage shares.

Rows, per impl and batch (I3 grasps as bench world's; the last batch again with the mixed blocks):
wall_ms (median of 3 calls), busy_ms, kernels, stage_ms and stage_share (of the attributed
kernel time), top kernels, and unattributed_top (the unattributed ones, each with the HLO op
and op_name looked up). `python -m wce_mjx.lab.bench step [--quick]` -> step.json.
"""

from __future__ import annotations

import contextlib
import statistics
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import jax

from wce_mjx import env as E
from wce_mjx.config import EnvConfig
from wce_mjx.lab.bench import profile, world
from wce_mjx.lab.bench.report import DEFAULT_OUT, record

STAGES = ("collision", "make_constraint", "fwd_position", "fwd_velocity", "fwd_actuation",
          "fwd_acceleration", "solve", "implicit")


@contextlib.contextmanager
def scoped_stages() -> Iterator[None]:
    """While active, MJX's collision and make_constraint run inside named scopes of their
    own (fwd_position looks them up on their modules at trace time)."""
    from mujoco.mjx._src import collision_driver, constraint, forward

    saved = collision_driver.collision, constraint.make_constraint
    collision_driver.collision = forward.named_scope(saved[0], "collision")
    constraint.make_constraint = forward.named_scope(saved[1], "make_constraint")
    try:
        yield
    finally:
        collision_driver.collision, constraint.make_constraint = saved


def profile_batch(env: E.GraspEnv, n: int, mixed: bool = False) -> dict[str, Any]:
    """Compile, time and trace one batch of n grasp episodes."""
    states, actions = (world.mixed_batch if mixed else world.i3_batch)(env, n)
    with scoped_stages():
        compiled = jax.jit(jax.vmap(env.grasp)).lower(states, actions).compile()
    ops = profile.op_names(compiled.as_text())
    jax.block_until_ready(compiled(states, actions))  # warm-up
    times = []
    for _ in range(3):
        t = time.perf_counter()
        jax.block_until_ready(compiled(states, actions))
        times.append(time.perf_counter() - t)
    with tempfile.TemporaryDirectory() as tmp:
        with jax.profiler.trace(tmp, create_perfetto_trace=True):
            jax.block_until_ready(compiled(states, actions))
        s = profile.summarise_trace(profile.load_trace(Path(tmp)), 1, ops, scopes=STAGES,
                                    skip_loops=True)
    staged = {k: v for k, v in s["by_scope"].items() if k in STAGES}
    total = sum(staged.values())
    return {"impl": env.config.impl, "batch": n,
            "blocks": "mixed" if mixed else f"{world.BLOCK} I3",
            "nstep": env.n_steps, "wall_ms": 1e3 * statistics.median(times),
            "episodes_per_s": n / statistics.median(times), "busy_ms": s["busy_ms_per_iter"],
            "busy_share": s["busy_share"], "kernels": s["kernels_per_iter"],
            "stage_ms": s["by_scope"],
            "stage_share": {k: v / total for k, v in staged.items()} if total else {},
            "kernel_source": s["kernel_source"], "top": s["top"][:15],
            "unattributed_top": s["unattributed_top"]}


def run(quick: bool, out: Path = DEFAULT_OUT, impls: tuple[str, ...] = ("jax",)
        ) -> list[dict[str, Any]]:
    envs = {k: E.GraspEnv(EnvConfig(impl=k)) for k in impls}  # a missing extra: before timing
    rows: list[dict[str, Any]] = []
    sizes = (32,) if quick else (1024, 16384)
    for (impl, env), (n, mixed) in ((e, c) for e in envs.items()
                                    for c in [*((n, False) for n in sizes), (sizes[-1], True)]):
        row = profile_batch(env, n, mixed)
        rows.append(row)
        share = ", ".join(f"{k} {100 * v:.0f}%" for k, v in
                          sorted(row["stage_share"].items(), key=lambda kv: -kv[1]))
        print(f"step profile ({impl}), batch {n} ({row['blocks']}): "
              f"{row['wall_ms']:.1f} ms per call, "
              f"{row['episodes_per_s']:,.0f} episodes/s; {share}", flush=True)
        record("step", rows, out)  # keep what is measured if the machine goes away
    return rows
