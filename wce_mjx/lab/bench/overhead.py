"""Where a training iteration's time goes: pieces timed alone against the compiled chunk.

The `train` benchmark found the whole DDPG chunk slower than its two halves timed alone
(simulation + updates), and SL slower than one actor update. This times, on the paper preset:
  sl:   the compiled chunk (lax.scan over iterations) per iteration; one iteration jitted alone;
        the batch alone (256 fresh scenes rendered); the loss gradient + Adam alone;
  ddpg: one update jitted alone against num_envs updates in a lax.scan (no simulation);
  sim:  collecting num_envs grasps (render + actor + MJX episode) for num_envs 200 and 400
        and 1 and 5 seeds (is the episode latency-bound? `train` has num_envs 32).
Rows: part, ms (per call), ms_per_iter where it applies.
`python -m wce_mjx.lab.bench overhead [--quick]`; XLA_FLAGS may be set to compare compiler options.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import jax

from wce_mjx.config import TrainConfig
from wce_mjx.lab.bench.report import DEFAULT_OUT, record
from wce_mjx.lab.bench.train import base_config, collect_fn, pieces, synthetic_state, time_call


def _median(fn: Any, arg: Any, reps: int) -> float:
    """Median seconds of a compiled fn(arg), after one warm-up call."""
    return time_call(fn, arg, reps)[1]


def run(quick: bool, out: Path = DEFAULT_OUT) -> list[dict[str, Any]]:
    base = base_config(quick)
    sims, reps = (((8, 1), (8, 2), (16, 2)), 2) if quick else (((200, 1), (200, 5), (400, 5)), 5)
    flags = os.environ.get("XLA_FLAGS", "")
    rows: list[dict[str, Any]] = []

    def add(part: str, seconds: float, iters: int | None = None, **kw: Any) -> None:
        row = {"part": part, "ms": 1e3 * seconds, "xla_flags": flags, **kw}
        if iters:
            row["ms_per_iter"] = 1e3 * seconds / iters
        rows.append(row)
        print(row, flush=True)
        record("overhead", rows, out)

    for conv_grad in ("explicit", "xla"):
        _sl_and_updates(dataclasses.replace(base, net=dataclasses.replace(
            base.net, conv_grad=conv_grad)), reps, add)

    # --- simulation: is the episode latency-bound?
    for n, seeds in sims:
        add("simulation: collect num_envs grasps", _collect_s(base, n, seeds, reps), n,
            num_envs=n, seeds=seeds)
    return rows


def _sl_and_updates(base: TrainConfig, reps: int, add: Any) -> None:
    """SL chunk vs one iteration vs its pieces; one DDPG update alone vs num_envs in a scan."""
    from wce_mjx import sl
    from wce_mjx.env import GraspEnv
    from wce_mjx.networks import make_networks
    from wce_mjx.task import GraspTask

    cg = {"conv_grad": base.net.conv_grad}
    # --- SL: chunk vs one iteration vs its pieces
    env = GraspEnv(base.env)
    task = GraspTask(env)
    nets = make_networks(base.net, task.obs_shape, task.action_dim, task.critic_output,
                         base.env)
    slt = sl.make_sl_trainer(base.sl, nets, env)
    state = jax.jit(slt.init)(jax.random.PRNGKey(0))
    chunk = jax.jit(lambda s: slt.chunk(s, base.chunk)[0])
    add("sl chunk (lax.scan)", _median(chunk, state, reps), base.chunk, chunk=base.chunk, **cg)
    one = jax.jit(lambda s: slt.round(s)[0])
    add("sl one iteration, jitted alone", _median(one, state, reps), 1, **cg)
    batch = jax.jit(slt.batch)
    add("sl batch alone (render batch_size scenes)", _median(batch, state.key, reps), 1, **cg)
    obs, targets, valid = batch(state.key)

    def step(s):
        g = jax.grad(slt.loss)(s.params, obs, targets, valid)
        upd, _ = slt.tx.update(g, s.opt, s.params)
        return upd

    add("sl gradient + Adam alone (fixed batch)", _median(jax.jit(step), state, reps), 1, **cg)

    # --- DDPG updates: one jitted alone vs num_envs of them in a lax.scan (no simulation)
    cfg = dataclasses.replace(base, seeds=1)
    task, nets, tr = pieces(cfg)
    agent, replay = jax.jit(lambda k: synthetic_state(cfg, task, tr, k))(jax.random.PRNGKey(0))
    key, t0 = jax.random.PRNGKey(1), jax.numpy.int32(0)
    upd = jax.jit(lambda ar: tr.update(ar[0], ar[1], key, t0)[:2])
    add("ddpg one update, jitted alone", _median(upd, (agent, replay), reps), 1, **cg)
    n = cfg.ddpg.num_envs

    def scanned(ar):
        def body(c, i):
            return tr.update(c[0], c[1], jax.random.fold_in(key, i), t0)[:2], None
        return jax.lax.scan(body, ar, jax.numpy.arange(n))[0]

    add("ddpg num_envs updates in a lax.scan", _median(jax.jit(scanned), (agent, replay), reps),
        n, num_envs=n, **cg)


def _collect_s(base: TrainConfig, n: int, seeds: int, reps: int) -> float:
    """Median seconds to collect n grasps for each of `seeds` seeds (vmapped)."""
    cfg = dataclasses.replace(base, seeds=seeds, ddpg=dataclasses.replace(base.ddpg, num_envs=n))
    return _median(*collect_fn(cfg), reps)
