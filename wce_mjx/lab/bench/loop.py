"""Where the CPU learning check's time goes: its pieces timed alone, at its own settings.

The learning check's default arm (`experiments/learning_check.py`: the `cpu` preset, glimpse
critic at 16 px) trains 100 rounds of (collect num_envs = 32 grasps, 32 DDPG updates), runs
a progress evaluation at 1,600 and 3,200 iterations (20 placements of each of the 18
blocks: the actor and DDPG-WCE, plus the critic's AUC on 1,000 uniform random grasps), then
Table I (DDPG, CE, DDPG-WCE at 20 placements per block). This times, per physics
implementation (`--impls`):
  collect     one collection round (reset, render, actor, exploration, the grasps)
  grasps      the grasps alone, at the round's batch (num_envs) and the evaluation's call
              (360 states, in calls of at most `evaluator.grasp_batch` worlds: 256 on a CPU)
  update      one DDPG update jitted alone, with the actor's shift and without it
  updates     the round's 32 updates in one lax.scan (as training runs them)
  search      DDPG-WCE's search over 360 states (Table I's per-approach batch)
Rows: part, impl, ms (median of `reps` calls after a warm-up call, which is `first_s`), and
an estimate of the learning check's seconds spent in each (`est_check_s`: calls per check x
ms). Timings on a shared machine: the median of the repeats, and say so.
`python -m wce_mjx.lab.bench loop [--quick] [--impls jax,native]`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

from wce_mjx.lab.bench.report import DEFAULT_OUT, record
from wce_mjx.lab.bench.train import pieces, synthetic_state, time_call

ROUNDS = 100  # the check's 3,200 iterations / num_envs 32
EVAL_STATES = 360  # 20 placements x 18 blocks: one progress evaluation's approach, Table I's
PROGRESS_CALLS = 2  # progress evaluations per check (each: actor + DDPG-WCE grasps, 1 search)
TABLE_APPROACHES = 3  # DDPG, CE, DDPG-WCE (two searches)


def check_config(impl: str) -> Any:
    """The learning check's default arm's TrainConfig on physics `impl`."""
    from wce_mjx import train

    cfg = train.PRESETS["cpu"]()
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, impl=impl),
                               net=dataclasses.replace(cfg.net, critic="glimpse", crop_px=16))


def run(quick: bool, out: Path = DEFAULT_OUT, impls: tuple[str, ...] = ("jax",)
        ) -> list[dict[str, Any]]:
    from wce_mjx import evaluator, search
    from wce_mjx.config import EvalConfig
    from wce_mjx.env import batch_grasp

    reps = 2 if quick else 5
    rows: list[dict[str, Any]] = []

    def add(part: str, impl: str, first_s: float, s: float, calls: float, **kw: Any) -> None:
        row = {"part": part, "impl": impl, "ms": 1e3 * s, "first_s": first_s,
               "calls_per_check": calls, "est_check_s": calls * s, **kw}
        rows.append(row)
        print({k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items()},
              flush=True)
        record("loop", rows, out)

    for impl in impls:
        cfg = check_config(impl)
        task, nets, tr = pieces(cfg)
        agent, replay = synthetic_state(cfg, task, tr, jax.random.PRNGKey(0))
        state0 = jax.jit(tr.init)(jax.random.PRNGKey(1)) if not quick else None
        if state0 is not None:
            # the whole new state: a part of it alone (the observations) would let XLA drop
            # the grasps' physics from the program
            collect = jax.jit(lambda s, tr=tr: tr.collect_round(s)[0])
            first, s = time_call(collect, state0, reps)
            add("collect", impl, first, s, ROUNDS, num_envs=cfg.ddpg.num_envs)
        env = task.env
        ep = evaluator.make_episodes(env, EvalConfig(episodes=20))
        # the evaluation grasps its 360 states in calls of evaluator.grasp_batch worlds (on a
        # CPU at most 256: a larger vmapped grasp can hang there), the last one padded
        n_eval = evaluator.grasp_batch(EVAL_STATES)
        per_eval = -(-EVAL_STATES // n_eval)
        for n in (cfg.ddpg.num_envs, n_eval):
            st = jax.tree_util.tree_map(lambda x, n=n: x[:n], ep.states)
            acts = jax.random.uniform(jax.random.PRNGKey(2), (n, 3), minval=-1, maxval=1)
            grasp = jax.jit(lambda a, st=st, env=env: batch_grasp(env, st, a)[0])
            first, s = time_call(grasp, acts, reps)
            calls = ROUNDS if n == cfg.ddpg.num_envs else (
                (PROGRESS_CALLS * 2 + TABLE_APPROACHES) * per_eval)
            add(f"grasps x{n}", impl, first, s, calls)
        if impl != impls[0]:
            continue  # the networks do not depend on the physics
        for shift in (cfg.ddpg.actor_shift_m, 0.0):
            tr_s = pieces(dataclasses.replace(cfg, ddpg=dataclasses.replace(
                cfg.ddpg, actor_shift_m=shift)))[2]
            upd = jax.jit(lambda ar, tr_s=tr_s: tr_s.update(ar[0], ar[1], jax.random.PRNGKey(3),
                                                            jnp.int32(0)))  # all of it
            first, s = time_call(upd, (agent, replay), reps)
            add("update", impl, first, s, ROUNDS * cfg.ddpg.num_envs, actor_shift_m=shift)

            def scan_updates(ar, tr_s=tr_s, n=cfg.ddpg.num_envs):
                def one(c, i):
                    a, rb, _ = tr_s.update(c[0], c[1], jax.random.PRNGKey(4), i)
                    return (a, rb), None
                return jax.lax.scan(one, ar, jnp.arange(n))[0]  # agent and replay

            first, s = time_call(jax.jit(scan_updates), (agent, replay), reps)
            add(f"updates x{cfg.ddpg.num_envs} (scan)", impl, first, s, ROUNDS,
                actor_shift_m=shift)
        mu = nets.actor(agent.actor, ep.obs[:EVAL_STATES])
        wce = jax.jit(lambda o, m, nets=nets, c=agent.critic: search.search_critic(
            nets, c, o, m, jax.random.PRNGKey(5))[0])
        first, s = time_call(lambda a, wce=wce: wce(*a), (ep.obs[:EVAL_STATES], mu), reps)
        add(f"search x{EVAL_STATES}", impl, first, s, PROGRESS_CALLS + 2)
    return rows
