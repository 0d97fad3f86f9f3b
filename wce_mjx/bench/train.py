"""Training throughput: DDPG and SL iterations/s of the compiled chunk, per seed count and
compute dtype, and the extrapolated wall-clock of the paper's 50,000 iterations; then the DDPG
round split into simulation (collecting num_envs grasps: render + actor + MJX) and updates
(num_envs DDPG updates), each with XLA's FLOP count and the achieved TFLOP/s.

Each variant: build, init (prefill included), compile one chunk, then time `reps` chunks
(block_until_ready). Rows: phase, seeds, dtype, num_envs, chunk, iters_per_s, ms_per_iter,
ms_per_seed_iter, est_50k_s, init_s, compile_s, image; split rows: part, ms_per_round,
ms_per_iter, tflop_per_call, achieved_tflops.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import jax

from wce_mjx.bench.report import DEFAULT_OUT, record
from wce_mjx.config import CameraConfig, DDPGConfig, EnvConfig, NetworkConfig, SLConfig, TrainConfig


def time_phase(phase: Any, keys: jax.Array, reps: int) -> tuple[float, float, float]:
    """(init_s, first-chunk compile_s, median steady chunk s) of a training phase."""
    t0 = time.perf_counter()
    state = jax.block_until_ready(phase.init(keys))
    init_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    state, m = phase.chunk(state)
    jax.block_until_ready(m)
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        state, m = phase.chunk(state)
        jax.block_until_ready(m)
        times.append(time.perf_counter() - t0)
    return init_s, compile_s, sorted(times)[len(times) // 2]


def _variant(cfg: TrainConfig, reps: int) -> list[dict[str, Any]]:
    from wce_mjx import train

    rows = []
    _, _, phases = train.build(cfg)
    for phase in phases:
        init_s, compile_s, dt = time_phase(phase, train.seed_keys(cfg, phase.name), reps)
        its = cfg.chunk / dt
        rows.append({"phase": phase.name, "seeds": cfg.seeds, "dtype": cfg.net.compute_dtype,
                     "num_envs": cfg.ddpg.num_envs, "batch": cfg.ddpg.batch_size,
                     "chunk": cfg.chunk, "iters_per_s": its, "ms_per_iter": 1e3 / its,
                     "ms_per_seed_iter": 1e3 / its / cfg.seeds,
                     "est_50k_s": 50_000 / its, "init_s": init_s, "compile_s": compile_s,
                     "image": cfg.env.camera.image_size})
        print(rows[-1], flush=True)
    return rows


def _split(cfg: TrainConfig, reps: int) -> list[dict[str, Any]]:
    """Time the two halves of a DDPG round separately (same state, seeds vmapped)."""
    from wce_mjx import ddpg, train
    from wce_mjx.env import GraspEnv
    from wce_mjx.networks import make_networks
    from wce_mjx.tasks import GraspTask

    task = GraspTask(GraspEnv(cfg.env))
    nets = make_networks(cfg.net, task.obs_shape, 3)
    tr = ddpg.make_trainer(cfg.ddpg, nets, task)
    state = jax.jit(jax.vmap(tr.init))(train.seed_keys(cfg, "ddpg"))
    key = jax.random.PRNGKey(0)

    def collect(s):
        def policy(obs, k):
            return ddpg.explore(k, nets.actor(s.agent.actor, obs), 0.5, 0.1, (2,))
        return tr.collect(s, key, policy)[1].reward

    def update(s):
        return tr.update(s.agent, s.replay, key, s.iteration)[2]["critic_loss"]

    rows = []
    # XLA's cost analysis counts a loop body once: the simulation's FLOPs (a scan over the
    # episode's steps) are a lower bound; the update has no loop, its count is exact.
    for part, fn, per_round in (("simulation (collect num_envs grasps; FLOPs lower bound)",
                                 collect, 1), ("one DDPG update", update, cfg.ddpg.num_envs)):
        compiled = jax.jit(jax.vmap(fn)).lower(state).compile()
        cost = compiled.cost_analysis()
        cost = cost[0] if isinstance(cost, list) else cost
        flops = float(cost.get("flops", 0.0)) if cost else 0.0
        jax.block_until_ready(compiled(state))
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(state))
            times.append(time.perf_counter() - t0)
        dt = sorted(times)[len(times) // 2]
        rows.append({"part": part, "seeds": cfg.seeds, "dtype": cfg.net.compute_dtype,
                     "num_envs": cfg.ddpg.num_envs, "ms_per_round": 1e3 * dt * per_round,
                     "ms_per_iter": 1e3 * dt * per_round / cfg.ddpg.num_envs,
                     "tflop_per_call": flops / 1e12, "achieved_tflops": flops / dt / 1e12})
        print(rows[-1], flush=True)
    return rows


def run(quick: bool, out: Path = DEFAULT_OUT) -> list[dict[str, Any]]:
    """quick: 32x32 images, batch 32 (CPU smoke). Full: the paper preset with 1 and 5 seeds in
    float32 and 5 seeds in bfloat16 (SL timed once, with 5 seeds)."""
    if quick:
        base = TrainConfig(chunk=16, env=EnvConfig(camera=CameraConfig(image_size=32)),
                           ddpg=DDPGConfig(batch_size=32, buffer_size=128, prefill=32,
                                           num_envs=8),
                           sl=SLConfig(batch_size=32))
        plan, reps = [(1, "float32", True), (2, "float32", False)], 2
    else:
        base = TrainConfig(chunk=256)
        # most informative first: each variant is recorded as soon as it is measured
        plan, reps = [(5, "float32", True), (5, "bfloat16", False), (1, "float32", False)], 2
    rows: list[dict[str, Any]] = []
    for i, (seeds, dtype, sl) in enumerate(plan):
        cfg = dataclasses.replace(base, seeds=seeds, train_sl=sl,
                                  net=NetworkConfig(compute_dtype=dtype))
        if i == 0:
            rows += _split(cfg, reps)
            record("train", rows, out)
        rows += _variant(cfg, reps)
        record("train", rows, out)
    return rows
