"""Scaling over the local devices (issue: several GPUs with jax.sharding).

For d = 1, 2, 4, 8 devices (those present): grasp episodes/s of one sharded MJX batch,
training iterations/s of 8 seeds (the seed axis split over d devices) and evaluation
episodes/s (DDPG-WCE: render, actor, search and grasp of 18 x episodes placements, the
episode axis split over d devices), each with the scaling efficiency rate_d / (d * rate_1).
Rows: what, devices, rate, unit, efficiency, compile_s.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

from wce_mjx import sharding
from wce_mjx.lab.bench.report import DEFAULT_OUT, record


def _median_time(fn, reps: int) -> float:
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t0)
    return sorted(ts)[len(ts) // 2]


def grasp_rate(devices: int, worlds: int, reps: int) -> tuple[float, float]:
    from wce_mjx import env as E

    env = E.GraspEnv()
    keys = jax.random.split(jax.random.PRNGKey(0), worlds)
    states = jax.vmap(env.reset)(keys, jnp.full((worlds,), 3, jnp.int32))
    actions = E.pose_to_action(E.grasp_to_world(jnp.zeros((worlds, 3)), states.pose))
    if devices > 1:
        states, actions = sharding.shard_batch((states, actions), sharding.make_mesh(devices))
    t0 = time.perf_counter()
    fn = jax.jit(jax.vmap(env.grasp)).lower(states, actions).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(fn(states, actions))
    return worlds / _median_time(lambda: fn(states, actions), reps), compile_s


def train_config(seeds: int, quick: bool) -> Any:
    """DDPG of the paper preset with `seeds` seeds (no SL); --quick: the small CPU config."""
    from wce_mjx.lab.bench.train import base_config

    return dataclasses.replace(base_config(quick), seeds=seeds, train_sl=False)


def train_rate(devices: int, seeds: int, quick: bool, reps: int) -> tuple[float, float]:
    from wce_mjx import train

    cfg = train_config(seeds, quick)
    from wce_mjx.lab.bench.train import time_phase

    _, _, phases = train.build(cfg)
    keys = train.seed_keys(cfg, "ddpg")
    if devices > 1:
        keys = sharding.shard_batch(keys, sharding.make_mesh(devices))
    _, compile_s, dt = time_phase(phases[0], keys, reps)
    return cfg.chunk / dt, compile_s


def eval_rate(devices: int, episodes: int, quick: bool) -> tuple[float, float]:
    from wce_mjx import evaluate
    from wce_mjx.config import CameraConfig, EnvConfig, EvalConfig, NetworkConfig
    from wce_mjx.env import GraspEnv
    from wce_mjx.networks import make_networks

    size = 32 if quick else 128
    env = GraspEnv(EnvConfig(camera=CameraConfig(image_size=size)))
    nets = make_networks(NetworkConfig(), (size, size, 4), 3, env=env.config)
    actor, critic = jax.vmap(nets.init)(jax.random.split(jax.random.PRNGKey(0), 1))
    params = {"actor": actor, "critic": critic}
    cfg = EvalConfig(episodes=episodes)
    t0 = time.perf_counter()
    evaluate.evaluate(env, nets, params, cfg, ("DDPG-WCE",), False, devices=devices)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    evaluate.evaluate(env, nets, params, cfg, ("DDPG-WCE",), False, devices=devices)
    dt = time.perf_counter() - t0
    return 18 * episodes / dt, first - dt


def run(quick: bool, out: Path = DEFAULT_OUT) -> list[dict[str, Any]]:
    counts = [d for d in (1, 2, 4, 8) if d <= jax.device_count()]
    worlds, seeds, episodes, reps = (64, 8, 2, 2) if quick else (16_384, 8, 100, 3)
    rows: list[dict[str, Any]] = []
    base: dict[str, float] = {}
    plan = [("grasp episodes", "episodes/s", lambda d: grasp_rate(d, worlds, reps)),
            (f"training, {seeds} seeds", "iterations/s",
             lambda d: train_rate(d, seeds, quick, reps)),
            ("evaluation (DDPG-WCE)", "episodes/s", lambda d: eval_rate(d, episodes, quick))]
    for what, unit, fn in plan:
        for d in counts:
            rate, compile_s = fn(d)
            base.setdefault(what, rate)
            rows.append({"what": what, "devices": d, "rate": rate, "unit": unit,
                         "efficiency": rate / (d * base[what]), "compile_s": compile_s})
            print(rows[-1], flush=True)
            record("scaling", rows, out)
    return rows
