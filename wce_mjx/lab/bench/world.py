"""Grasp episodes per second: the world's batch (jit(vmap(env.grasp)), i.e. batch_grasp) on
each implementation vs native MuJoCo's own `mujoco.rollout`.

Native: `mujoco.rollout.rollout` on all CPU threads, the same model (block 3, I3, the
representative block: MJX always simulates 6 cube geoms, so its cost does not depend on the
block), the same initial states and the same open-loop controls (lab.native.inputs).
Episodes: I3 at uniform random poses, gripped at its centre across the 5 cm side (the grasp
moved with the block), so every episode closes on and lifts the block. One more MJX row
("mixed") runs random predefined grasps of every object of the env's set (the paper's 18
blocks) through the same compiled executable (no recompile; its compile_s reads 0).

Timing: compile (lower + compile) is reported separately; throughput is the median of `reps`
(REPS) steady-state calls after a warm-up, each ended by block_until_ready.
`impls` picks the world's implementations (EnvConfig.impl; `--impls jax,warp,native` on the
bench command line): their rows are impl "mjx" (JAX), "mjx-warp" (MuJoCo Warp) and
"native-world" (C MuJoCo behind the world's host callback, physics/native.py), each against
the same native row ("mujoco.rollout": the rollout alone, no JAX).

Rows: impl, batch, episodes_per_s, steps_per_s, compile_s, block, plus success (fraction of
episodes scored 1), nstep, threads (native), reps and speedup (the row over the native row).

    python -m wce_mjx.lab.bench world --quick --impls jax,native
    python -m wce_mjx.lab.bench.world --impls jax,native --sizes 16,64,256 --reps 5 --out DIR
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout

from wce_mjx import cli
from wce_mjx import env as E
from wce_mjx.config import ConfigError, EnvConfig
from wce_mjx.lab import native as nat
from wce_mjx.lab.bench.report import DEFAULT_OUT, record

BLOCK = 3  # I3
REPS = 3
LABEL = {"jax": "mjx", "warp": "mjx-warp", "native": "native-world"}  # row impl per impl


def i3_batch(env: E.GraspEnv, n: int, seed: int = 0):
    """n placements of I3 (uniform over the workspace, any yaw) and its predefined grasp."""
    rng = np.random.default_rng(seed)
    h = env.config.workspace_half
    pose = np.stack([rng.uniform(-h, h, n), rng.uniform(-h, h, n),
                     rng.uniform(-np.pi, np.pi, n)], 1).astype(np.float32)
    states = E.State(block_id=jnp.full((n,), BLOCK, jnp.int32), pose=jnp.asarray(pose))
    g = E.grasp_to_world(jnp.zeros((n, 3)), jnp.asarray(pose))
    return states, E.pose_to_action(g)


def mixed_batch(env: E.GraspEnv, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    ids, gs = env.objects.all_grasps()
    k = rng.integers(0, len(ids), n)
    h = 0.8 * env.config.workspace_half
    pose = np.stack([rng.uniform(-h, h, n), rng.uniform(-h, h, n),
                     rng.uniform(-np.pi, np.pi, n)], 1).astype(np.float32)
    states = E.State(block_id=jnp.asarray(ids[k]), pose=jnp.asarray(pose))
    return states, E.pose_to_action(E.grasp_to_world(jnp.asarray(gs[k]), jnp.asarray(pose)))


def _time(fn, reps: int = REPS) -> float:
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def bench_mjx(env: E.GraspEnv, n: int, mixed: bool = False, compiled=None,
              reps: int = REPS) -> dict:
    """One row of the world's batch on env.config.impl; `compiled` (from an earlier row of the
    same batch size) skips the compile (compile_s is then reported as 0: the same executable
    serves every block mix)."""
    states, actions = (mixed_batch if mixed else i3_batch)(env, n)
    compile_s = 0.0
    if compiled is None:
        t = time.perf_counter()
        compiled = jax.jit(jax.vmap(env.grasp)).lower(states, actions).compile()
        compile_s = time.perf_counter() - t
    reward, _ = jax.block_until_ready(compiled(states, actions))  # warm-up
    dt = _time(lambda: jax.block_until_ready(compiled(states, actions)), reps)
    row = dict(impl=LABEL[env.config.impl], batch=n, episodes_per_s=n / dt,
               steps_per_s=n * env.n_steps / dt,
               compile_s=compile_s, block="mixed" if mixed else f"{BLOCK} I3",
               success=float(np.mean(np.asarray(reward))), nstep=env.n_steps, reps=reps)
    return row, compiled


def bench_native(env: E.GraspEnv, n: int, threads: int | None = None,
                 reps: int = REPS) -> dict:
    threads = threads or os.cpu_count() or 1
    states, actions = i3_batch(env, n)
    m = env.scene.model(BLOCK)
    d = mujoco.MjData(m)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    x0 = np.zeros((n, mujoco.mj_stateSize(m, spec)))
    ctrl = np.zeros((n, env.n_steps, m.nu))
    for i in range(n):
        st = E.State(block_id=states.block_id[i], pose=states.pose[i])
        qpos, c = nat.inputs(env, st, np.asarray(actions[i]))
        mujoco.mj_resetData(m, d)
        d.qpos[:] = qpos
        mujoco.mj_getState(m, d, x0[i], spec)
        ctrl[i] = c
    datas = [mujoco.MjData(m) for _ in range(threads)]

    def go():
        return rollout.rollout(m, datas, x0, ctrl, nstep=env.n_steps)

    t = time.perf_counter()
    state, _ = go()  # warm-up (also creates the thread pool)
    first = time.perf_counter() - t
    dt = _time(go, reps)
    # block COM z (qpos[2]) is state[..., 1 + 2]: FULLPHYSICS starts with time
    z = state[:, -1, 1 + 2]
    com_h = float(env.objects.tables.com_height[env.objects.index(BLOCK)])
    success = float(np.mean(z - com_h >= env.config.success_rise))
    return dict(impl="mujoco.rollout", batch=n, episodes_per_s=n / dt,
                steps_per_s=n * env.n_steps / dt, compile_s=0.0, block=f"{BLOCK} I3",
                success=success, nstep=env.n_steps, threads=threads, first_call_s=first,
                reps=reps)


def run(quick: bool, out: Path = DEFAULT_OUT, impls: tuple[str, ...] = ("jax",),
        sizes: tuple[int, ...] | None = None, native_n: int | None = None,
        reps: int = REPS) -> list[dict]:
    """Measure and record `world.json`. quick: small batches (CPU smoke test, ~1 minute);
    sizes / native_n: the world's batch sizes and the native row's (None: quick's or the
    full run's)."""
    envs = {k: E.GraspEnv(EnvConfig(impl=k)) for k in impls}  # a missing extra: before timing
    sizes = sizes or ((16, 64) if quick else (1024, 4096, 16384))
    native_n = native_n or (64 if quick else 4096)
    rows = [bench_native(envs[impls[0]], native_n, reps=reps)]
    native = rows[0]["episodes_per_s"]
    print(f"native rollout x{rows[0]['threads']} threads: {native:,.0f} episodes/s", flush=True)
    for env in envs.values():
        compiled = None
        for n in sizes:
            r, compiled = bench_mjx(env, n, reps=reps)
            r["speedup"] = r["episodes_per_s"] / native
            rows.append(r)
            print(f"{r['impl']} batch {n}: {r['episodes_per_s']:,.0f} episodes/s "
                  f"(compile {r['compile_s']:.1f} s, x{r['speedup']:.2f} native)", flush=True)
            record("world", rows, out)  # keep what is measured if the machine goes away
        r, _ = bench_mjx(env, sizes[-1], mixed=True, compiled=compiled, reps=reps)
        r["speedup"] = r["episodes_per_s"] / native
        rows.append(r)
        print(f"{r['impl']} mixed batch {sizes[-1]}: {r['episodes_per_s']:,.0f} episodes/s",
              flush=True)
        record("world", rows, out)
    return rows


def main(argv: list[str] | None = None) -> int:
    cmd = cli.Command(prog="python -m wce_mjx.lab.bench.world", description=__doc__,
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    p = cmd.parser
    p.add_argument("--impls", default="jax", help="EnvConfig.impl values, comma-separated")
    p.add_argument("--sizes", default="16,64", help="the world's batch sizes, comma-separated")
    p.add_argument("--native-n", type=int, default=64, help="episodes of the native row")
    p.add_argument("--reps", type=int, default=REPS, help="timed calls per row (median)")
    p.add_argument("--out", default=str(DEFAULT_OUT))

    def body(a: argparse.Namespace) -> int:
        impls = tuple(x for x in a.impls.split(",") if x)
        for k in impls:
            EnvConfig(impl=k).validate()  # a missing extra, before compiling
        sizes = tuple(int(x) for x in a.sizes.split(",") if x)
        if not sizes or min(sizes) < 1 or a.native_n < 1 or a.reps < 1:
            raise ConfigError("--sizes, --native-n, --reps: must be >= 1")
        run(False, Path(a.out), impls, sizes, a.native_n, a.reps)
        return 0

    return cmd.run(body, argv)


if __name__ == "__main__":
    sys.exit(main())
