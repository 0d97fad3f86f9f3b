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

from wce_mjx.config import CameraConfig, DDPGConfig, EnvConfig, NetworkConfig, SLConfig, TrainConfig
from wce_mjx.lab.bench.report import DEFAULT_OUT, record


def time_chunks(chunk: Any, state: Any, reps: int) -> tuple[Any, float]:
    """Run a (state-donating) chunk `reps` times -> (the last state, median seconds)."""
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        state, m = chunk(state)
        jax.block_until_ready(m)
        times.append(time.perf_counter() - t0)
    return state, sorted(times)[len(times) // 2]


def time_phase(phase: Any, keys: jax.Array, reps: int) -> tuple[float, float, float]:
    """(init_s, first-chunk compile_s, median steady chunk s) of a training phase."""
    t0 = time.perf_counter()
    state = jax.block_until_ready(phase.init(keys))
    init_s = time.perf_counter() - t0
    state, compile_s = time_chunks(phase.chunk, state, 1)
    return init_s, compile_s, time_chunks(phase.chunk, state, reps)[1]


def _variant(cfg: TrainConfig, reps: int) -> list[dict[str, Any]]:
    from wce_mjx import train

    rows = []
    _, _, phases = train.build(cfg)
    for phase in phases:
        init_s, compile_s, dt = time_phase(phase, train.seed_keys(cfg, phase.name), reps)
        its = cfg.chunk / dt
        rows.append({"phase": phase.name, "seeds": cfg.seeds, "dtype": cfg.net.compute_dtype,
                     "seed_vmap": cfg.seed_vmap or cfg.seeds, "num_envs": cfg.ddpg.num_envs,
                     "batch": cfg.ddpg.batch_size,
                     "chunk": cfg.chunk, "iters_per_s": its, "ms_per_iter": 1e3 / its,
                     "ms_per_seed_iter": 1e3 / its / cfg.seeds,
                     "est_50k_s": 50_000 / its, "init_s": init_s, "compile_s": compile_s,
                     "image": cfg.env.camera.image_size})
        print(rows[-1], flush=True)
    return rows


def pieces(cfg: TrainConfig) -> tuple[Any, Any, Any]:
    """(task, networks, DDPG trainer) of a config, to time parts of a round alone."""
    from wce_mjx import ddpg
    from wce_mjx.env import GraspEnv
    from wce_mjx.networks import make_networks
    from wce_mjx.task import GraspTask

    task = GraspTask(GraspEnv(cfg.env))
    nets = make_networks(cfg.net, task.obs_shape, 3, env=cfg.env)
    return task, nets, ddpg.make_trainer(cfg.ddpg, nets, task)


def synthetic_state(cfg: TrainConfig, task: Any, tr: Any, key: jax.Array) -> Any:
    """One seed's TrainState with fresh networks and a full replay of random transitions
    (no simulation: updates can be timed without compiling the world)."""
    import jax.numpy as jnp

    from wce_mjx import ddpg
    from wce_mjx import replay as replay_lib

    k_net, k_obs, k_a, k_r, k_env = jax.random.split(key, 5)
    actor, critic = tr.nets.init(k_net)
    agent = ddpg.AgentState(actor=actor, critic=critic, target_actor=actor, target_critic=critic,
                            actor_opt=tr.actor_tx.init(actor), critic_opt=tr.critic_tx.init(critic))
    carry = jax.eval_shape(lambda k: task.reset(k, cfg.ddpg.num_envs), k_env)
    example = tr.example_transition(carry)
    n = cfg.ddpg.buffer_size
    obs = example.obs
    rand_obs = (jax.random.randint(k_obs, (n, *obs.shape), 0, 256).astype(obs.dtype)
                if jnp.issubdtype(obs.dtype, jnp.integer)
                else jax.random.uniform(k_obs, (n, *obs.shape), obs.dtype))
    batch = example.replace(
        obs=rand_obs, action=jax.random.uniform(k_a, (n, 3), minval=-1.0, maxval=1.0),
        reward=(jax.random.uniform(k_r, (n,)) < 0.3).astype(jnp.float32),
        discount=jnp.zeros((n,), jnp.float32))
    replay = replay_lib.add(replay_lib.init(example, n), batch)
    return agent, replay


def time_call(fn: Any, arg: Any, reps: int) -> tuple[float, float]:
    """(compile + first call s, median call s) of a compiled fn(arg)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(arg))
    first = time.perf_counter() - t0
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(arg))
        times.append(time.perf_counter() - t0)
    return first, sorted(times)[len(times) // 2]


def _flops(fn: Any, arg: Any) -> float:
    cost = fn.lower(arg).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    return float(cost.get("flops", 0.0)) if cost else 0.0


def _updates(cfg: TrainConfig, reps: int) -> dict[str, Any]:
    """One DDPG update for cfg.seeds seeds, batched as cfg.seed_vmap says (no simulation)."""
    from wce_mjx.train import over_seeds

    task, _, tr = pieces(cfg)
    keys = jax.random.split(jax.random.PRNGKey(0), cfg.seeds)
    agent, replay = jax.jit(jax.vmap(lambda k: synthetic_state(cfg, task, tr, k)))(keys)
    key = jax.random.PRNGKey(1)

    def update(ar):
        return tr.update(ar[0], ar[1], key, jax.numpy.int32(0))[2]["critic_loss"]

    fn = jax.jit(over_seeds(update, cfg.seeds, cfg.seed_vmap))
    first, dt = time_call(fn, (agent, replay), reps)
    flops = _flops(fn, (agent, replay))
    # XLA counts a lax.map body once: scale by the number of groups
    groups = 1 if cfg.seed_vmap in (0, cfg.seeds) else cfg.seeds // cfg.seed_vmap
    row = {"part": "one DDPG update", "seeds": cfg.seeds, "dtype": cfg.net.compute_dtype,
           "seed_vmap": cfg.seed_vmap or cfg.seeds, "ms_per_update": 1e3 * dt,
           "ms_per_seed_update": 1e3 * dt / cfg.seeds, "compile_s": first,
           "tflop_per_call": flops * groups / 1e12,
           "achieved_tflops": flops * groups / dt / 1e12}
    print(row, flush=True)
    return row


def collect_fn(cfg: TrainConfig) -> tuple[Any, Any]:
    """(jitted fn, seed-stacked state): fn(state) collects num_envs grasps per seed (render +
    actor + exploration + MJX episode), vmapped over cfg.seeds seeds."""
    from wce_mjx import ddpg

    task, nets, tr = pieces(cfg)
    keys = jax.random.split(jax.random.PRNGKey(0), cfg.seeds)
    agent, replay = jax.jit(jax.vmap(lambda k: synthetic_state(cfg, task, tr, k)))(keys)
    carry = jax.jit(jax.vmap(lambda k: task.reset(k, cfg.ddpg.num_envs)))(keys)
    state = ddpg.TrainState(agent=agent, replay=replay, carry=carry, key=keys,
                            iteration=jax.numpy.zeros((cfg.seeds,), jax.numpy.int32))
    key = jax.random.PRNGKey(0)

    def collect(s):
        def policy(obs, k):
            return ddpg.explore(k, nets.actor(s.agent.actor, obs), 0.5, 0.1, (2,)), {}
        return tr.collect(s, key, policy)[1].reward

    return jax.jit(jax.vmap(collect)), state


def _simulation(cfg: TrainConfig, reps: int) -> dict[str, Any]:
    """Collecting num_envs grasps per seed (render + actor + exploration + MJX episode)."""
    fn, state = collect_fn(cfg)
    first, dt = time_call(fn, state, reps)
    # XLA's cost analysis counts a loop body once: the episode's FLOPs are a lower bound
    flops = _flops(fn, state)
    row = {"part": "simulation (collect num_envs grasps per seed; FLOPs lower bound)",
           "seeds": cfg.seeds, "dtype": cfg.net.compute_dtype, "num_envs": cfg.ddpg.num_envs,
           "ms_per_round": 1e3 * dt, "ms_per_iter": 1e3 * dt / cfg.ddpg.num_envs,
           "compile_s": first, "tflop_per_call": flops / 1e12,
           "achieved_tflops": flops / dt / 1e12}
    print(row, flush=True)
    return row


def base_config(quick: bool) -> TrainConfig:
    """The benchmark's training config: the paper preset, or for --quick 32x32 images, batch
    32, chunk 16 (a CPU smoke test)."""
    if not quick:
        return TrainConfig()  # chunk 1000 = five rounds of num_envs=200
    return TrainConfig(chunk=16, checkpoint_every=16,
                       env=EnvConfig(camera=CameraConfig(image_size=32)),
                       ddpg=DDPGConfig(batch_size=32, buffer_size=128, prefill=32, num_envs=8),
                       sl=SLConfig(batch_size=32))


def run(quick: bool, out: Path = DEFAULT_OUT) -> list[dict[str, Any]]:
    """quick: 32x32 images, batch 32 (CPU smoke). Full: the paper preset.

    1. one DDPG update (no simulation) for 1 and 5 seeds, float32 and bfloat16, the 5 seeds
       vmapped together or run one after another (seed_vmap 1);
    2. simulation: collecting num_envs grasps for 1 and 5 seeds;
    3. whole compiled chunks (collect + updates, prefill and compile timed) for 5 and 1 seeds
       in the faster dtype and seed batching, and SL.
    Every row is recorded as soon as it is measured (a machine may be taken back mid-run).
    """
    base = base_config(quick)
    many, reps = (2, 2) if quick else (5, 3)
    rows: list[dict[str, Any]] = []

    def cfg_of(seeds: int, dtype: str, seed_vmap: int = 0, sl: bool = False) -> TrainConfig:
        return dataclasses.replace(base, seeds=seeds, seed_vmap=seed_vmap, train_sl=sl,
                                   net=NetworkConfig(compute_dtype=dtype))

    best: dict[str, tuple[float, int]] = {}
    for dtype in ("bfloat16", "float32"):
        for seeds, seed_vmap in ((1, 0), (many, 0), (many, 1)):
            rows.append(_updates(cfg_of(seeds, dtype, seed_vmap), reps))
            record("train", rows, out)
            if seeds == many:
                best[dtype] = min(best.get(dtype, (float("inf"), 0)),
                                  (rows[-1]["ms_per_update"], seed_vmap))
    dtype = min(best, key=lambda d: best[d][0])
    seed_vmap = best[dtype][1]
    for seeds in (many, 1):
        rows.append(_simulation(cfg_of(seeds, dtype), reps))
        record("train", rows, out)
    for seeds, sl in ((many, True), (1, False)):
        rows += _variant(cfg_of(seeds, dtype, seed_vmap if seeds == many else 0, sl), reps)
        record("train", rows, out)
    return rows
