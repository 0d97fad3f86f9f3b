"""Training throughput: DDPG and SL iterations/s of the compiled chunk, per seed count and
compute dtype, and the extrapolated wall-clock of the paper's 50,000 iterations.

Each variant: build, init (prefill included), compile one chunk, then time `reps` chunks
(block_until_ready). Rows: phase, seeds, dtype, num_envs, chunk, iters_per_s, ms_per_iter,
ms_per_seed_iter, est_50k_s, init_s, compile_s, image.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import jax

from wce_mjx.bench.report import DEFAULT_OUT, record
from wce_mjx.config import CameraConfig, DDPGConfig, EnvConfig, NetworkConfig, SLConfig, TrainConfig


def _variant(cfg: TrainConfig, reps: int) -> list[dict[str, Any]]:
    from wce_mjx import train

    rows = []
    _, _, phases = train.build(cfg)
    for phase in phases:
        t0 = time.perf_counter()
        state = jax.block_until_ready(phase.init(train.seed_keys(cfg, phase.name)))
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
        dt = sorted(times)[len(times) // 2]
        its = cfg.chunk / dt
        rows.append({"phase": phase.name, "seeds": cfg.seeds, "dtype": cfg.net.compute_dtype,
                     "num_envs": cfg.ddpg.num_envs, "batch": cfg.ddpg.batch_size,
                     "chunk": cfg.chunk, "iters_per_s": its, "ms_per_iter": 1e3 / its,
                     "ms_per_seed_iter": 1e3 / its / cfg.seeds,
                     "est_50k_s": 50_000 / its, "init_s": init_s, "compile_s": compile_s,
                     "image": cfg.env.camera.image_size})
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
    for seeds, dtype, sl in plan:
        cfg = dataclasses.replace(base, seeds=seeds, train_sl=sl,
                                  net=NetworkConfig(compute_dtype=dtype))
        rows += _variant(cfg, reps)
        record("train", rows, out)
    return rows
