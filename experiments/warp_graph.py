"""MuJoCo Warp's CUDA-graph modes (`--env.warp_graph`, EnvConfig.warp_graph) on the world's batch.

On a GPU, MJX's default graph mode for MuJoCo Warp is "warp" (Warp captures a CUDA graph of
each FFI call and replays it for matching buffer addresses); on a CPU it is "jax". This runs
the I3 grasp of `bench world` (jit(vmap(env.grasp)), the predefined grasp at random
placements) under each mode and records, per mode and batch size: episodes/s, compile and
first-call time, success (the predefined grasp lifts: impl jax and native MuJoCo give 1.0),
mean and least lift, the fraction of worlds flagged nan / overflow, the call's contacts in
the pool (nacon, all worlds) and a world's most constraint rows (nefc). Outcomes per batch
size, e.g. `--modes warp --sizes 16,24,32,48,64 --reps 1`.

    python experiments/warp_graph.py --modes jax,warp,none,warp_staged --sizes 1024,16384 \\
        --out experiments/results/warp-graph-gpu

Rows are written to <out>/warp-graph.json as they come (with card, date and commit).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import numpy as np

from wce_mjx import env as E
from wce_mjx.config import WARP_GRAPHS, ConfigError, EnvConfig
from wce_mjx.lab.bench.report import record
from wce_mjx.lab.bench.world import i3_batch
from wce_mjx.physics import mjx_warp


def row(mode: str, n: int, reps: int) -> dict:
    env = E.GraspEnv(EnvConfig(impl="warp", warp_graph=mode))
    states, actions = i3_batch(env, n)
    t = time.perf_counter()
    fn = jax.jit(jax.vmap(env.grasp)).lower(states, actions).compile()
    compile_s = time.perf_counter() - t
    t = time.perf_counter()
    reward, info = jax.block_until_ready(fn(states, actions))
    first_s = time.perf_counter() - t
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(fn(states, actions))
        ts.append(time.perf_counter() - t)
    dt = float(np.median(ts))
    return dict(graph=mode, batch=n, episodes_per_s=n / dt, s_per_call=dt,
                ms_per_step=1e3 * dt / env.n_steps, compile_s=compile_s, first_call_s=first_s,
                success=float(np.mean(np.asarray(reward))),
                lift_mm=float(1e3 * np.mean(np.asarray(info["lift"]))),
                lift_min_mm=float(1e3 * np.min(np.asarray(info["lift"]))),
                nacon_max=int(np.max(np.asarray(info["nacon"]))),
                nan=float(np.mean(np.asarray(info["nan"]))),
                overflow=float(np.mean(np.asarray(info["overflow"]))),
                nefc_max=int(np.max(np.asarray(info["nefc"]))), reps=reps)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--modes", default="jax,warp,none", help=f"comma-separated, of {WARP_GRAPHS}")
    p.add_argument("--sizes", default="1024,16384", help="worlds per call, comma-separated")
    p.add_argument("--reps", type=int, default=3, help="timed calls per row (median)")
    p.add_argument("--out", default="experiments/results/warp-graph")
    a = p.parse_args(argv)
    modes = [m for m in a.modes.split(",") if m]
    bad = [m for m in modes if m not in WARP_GRAPHS]
    sizes = [int(x) for x in a.sizes.split(",") if x]
    if bad or not modes:
        p.error(f"--modes: each must be one of {WARP_GRAPHS}, got {bad or a.modes!r}")
    if not sizes or min(sizes) < 1 or a.reps < 1:
        p.error("--sizes and --reps must be >= 1")
    try:  # MuJoCo Warp importable, every mode runnable here: before any compile
        EnvConfig(impl="warp").validate()
        for mode in modes:
            mjx_warp.graph_mode(mode)
    except ConfigError as e:
        p.error(str(e))
    rows = []
    for n in sizes:
        for mode in modes:
            r = row(mode, n, a.reps)
            rows.append(r)
            print(f"graph {mode:12s} batch {n:6d}: {r['episodes_per_s']:8,.0f} episodes/s "
                  f"({r['ms_per_step']:.2f} ms/step, compile {r['compile_s']:.1f} s, first "
                  f"{r['first_call_s']:.1f} s) success {r['success']:.3f} lift "
                  f"{r['lift_mm']:.1f} mm nan {r['nan']:.3f} overflow {r['overflow']:.3f} nacon "
                  f"{r['nacon_max']} nefc {r['nefc_max']}",
                  flush=True)
            record("warp-graph", rows, Path(a.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
