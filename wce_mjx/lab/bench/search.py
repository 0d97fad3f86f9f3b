"""Benchmark of the DDPG-WCE search over the critic (wce_mjx.search), for each critic.

Full run (one H100): 1,100 states (the test evaluation's size) at 128 x 128 x 4; quick (CPU
smoke test): 64 states at 32 x 32. Every critic of `CRITICS` (the paper's, glimpse crops of
40, 24 and 16 samples a side, feature-map critics) gets the first two variants; the paper's
critic all of them. Variants, all the paper's DDPG-WCE (R=3, N=64, M=6):

- critic forward: trunk + head at one action per state (the unit of `ratio_vs_forward`).
- network path, factored head: `search_critic` (trunk once per state, the head's feature
  product once per state, only d x H1 + the rest of the head per sample). Target: at most
  1.5x a critic forward.
- network path, head on broadcast h: `search_critic(factored=False)`.
- python loop over R: the factored path with one jitted call per iteration (plus one for
  the trunk + noise and one to finish).
- naive: the whole critic (trunk included) on every sample, `search_critic_naive`, in chunks
  of states (all 1,100 at once needs a 35 GB buffer). Target: the network path >= 30x faster.

Each timing: one call to compile (reported as compile_s = first call - steady call), one
warm-up, then the median of `reps` calls, each ended by block_until_ready.
"""

from __future__ import annotations

import dataclasses
import functools
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from wce_mjx import search as S
from wce_mjx.config import CameraConfig, EnvConfig, NetworkConfig, SearchConfig
from wce_mjx.lab.bench.report import DEFAULT_OUT, record
from wce_mjx.networks import Networks, Params, make_networks


def _time(fn: Callable[[], Any], reps: int) -> tuple[float, float, Any]:
    """(compile_s, median ms, output) of fn(); fn's outputs are blocked on."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    jax.block_until_ready(fn())  # warm-up
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t0)
    med = statistics.median(ts)
    return max(first - med, 0.0), med * 1e3, out


def python_loop_search(networks: Networks, config: SearchConfig
                       ) -> Callable[[Params, jax.Array, jax.Array, jax.Array],
                                     tuple[jax.Array, jax.Array]]:
    """The factored network path with a Python loop over the R iterations (one jit each)."""

    @jax.jit
    def start(params, obs, init_mean, key):
        pre, _ = S.head_split(networks, params)
        z = pre(networks.features(params, obs))
        keys = jax.random.split(key, init_mean.shape[0])
        eps = jax.vmap(lambda k: S.noise(k, config, networks.action_dim))(keys)  # [B, R, N, d]
        carry = jax.vmap(lambda m: S.initial(m, config))(init_mean)
        return z, carry, tuple(eps[:, r] for r in range(config.iterations))

    @jax.jit
    def step(params, z, carry, eps_r):
        _, post = S.head_split(networks, params)
        return jax.vmap(lambda zb, c, e: S.step(functools.partial(post, zb), config, c, e)[0]
                        )(z, carry, eps_r)

    @jax.jit
    def finish(params, z, carry):
        _, post = S.head_split(networks, params)
        return jax.vmap(lambda zb, c: S.finish(functools.partial(post, zb), config, c))(z, carry)

    def run(params, obs, init_mean, key):
        z, carry, eps = start(params, obs, init_mean, key)
        for e in eps:
            carry = step(params, z, carry, e)
        return finish(params, z, carry)

    return run


# (label, NetworkConfig changes) of each critic measured; the paper's first (the baseline)
CRITICS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("paper", {"critic": "paper"}),
    ("glimpse 40 px", {"critic": "glimpse", "crop_px": 40}),
    ("glimpse 40 px bf16", {"critic": "glimpse", "crop_px": 40, "compute_dtype": "bfloat16"}),
    ("glimpse 24 px", {"critic": "glimpse", "crop_px": 24}),
    ("glimpse 16 px", {"critic": "glimpse", "crop_px": 16}),
    ("fmap 1,2,1,1 / 7 px", {"critic": "fmap", "fmap_strides": (1, 2, 1, 1), "patch_px": 7}),
    ("fmap 2,2,1,1 / 7 px", {"critic": "fmap", "fmap_strides": (2, 2, 1, 1), "patch_px": 7}),
)


def run(quick: bool, out: Path = DEFAULT_OUT) -> list[dict[str, Any]]:
    """Measure the search variants for every critic; write `<out>/search.json`; return rows."""
    size, states = (32, 64) if quick else (128, 1100)
    reps, naive_reps = (5, 2) if quick else (10, 3)
    chunk = 16 if quick else 50
    config = S.PRESETS["DDPG-WCE"]
    env = EnvConfig(camera=CameraConfig(image_size=size))
    obs = jnp.asarray(np.random.default_rng(0).integers(0, 256, (states, size, size, 4)),
                      jnp.uint8)
    key = jax.random.key(1)
    rows: list[dict[str, Any]] = []
    for label, changes in CRITICS:
        nets = make_networks(dataclasses.replace(NetworkConfig(), **changes), (size, size, 4), 3,
                             env=env)
        part = _measure(label, nets, obs, key, config, reps, naive_reps, chunk)
        paper_wce_ms = (rows or part)[1]["ms"]
        for row in part:
            row["ratio_vs_paper_wce"] = row["ms"] / paper_wce_ms
        rows += part
        record("search", rows, out)  # after every critic: a run cut short keeps what it did
        for r in part:
            print(f"{label:22s} {r['variant']:58s} {r['ms']:10.3f} ms "
                  f"x{r['ratio_vs_forward']:7.2f} fwd  compile {r['compile_s']:.1f} s",
                  flush=True)
    return rows


def _measure(label: str, nets: Networks, obs: jax.Array, key: jax.Array, config: SearchConfig,
             reps: int, naive_reps: int, chunk: int) -> list[dict[str, Any]]:
    """Rows of one critic: its forward, the factored search (and, for the paper's critic, the
    alternatives to it), with ratios to the forward and to the factored search."""
    states, size = obs.shape[0], obs.shape[1]
    actor, critic = jax.jit(nets.init)(jax.random.key(0))
    init = jax.block_until_ready(jax.jit(nets.actor)(actor, obs))
    forward = jax.jit(nets.critic)
    variants: list[tuple[str, Callable[[], Any], int]] = [
        ("critic forward (trunk + head, 1 action)", lambda: forward(critic, obs, init), reps),
        ("DDPG-WCE network path, factored head",
         lambda: S.search_critic(nets, critic, obs, init, key, config), reps)]
    if label == "paper":  # the alternatives to the factored path, for the paper's critic
        loop = python_loop_search(nets, config)
        variants += [
            ("DDPG-WCE network path, head on broadcast h",
             lambda: S.search_critic(nets, critic, obs, init, key, config, factored=False),
             reps),
            ("DDPG-WCE python loop over R (jit per iteration)",
             lambda: loop(critic, obs, init, key), reps),
            (f"DDPG-WCE naive (whole critic per sample, chunks of {chunk})",
             lambda: S.search_critic_naive(nets, critic, obs, init, key, config, chunk=chunk),
             naive_reps)]
    part: list[dict[str, Any]] = []
    results: dict[str, Any] = {}
    for name, fn, n in variants:
        compile_s, ms, res = _time(fn, n)
        results[name] = res
        part.append(dict(critic=label, variant=name, states=states, image=size,
                         states_per_s=states / ms * 1e3, ms=ms, compile_s=compile_s, reps=n))
    fwd_ms, wce_ms = part[0]["ms"], part[1]["ms"]
    ref_q = results[part[1]["variant"]][1]
    for row in part:
        row["ratio_vs_forward"] = row["ms"] / fwd_ms
        row["ratio_vs_wce"] = row["ms"] / wce_ms
        res = results[row["variant"]]
        if isinstance(res, tuple):  # agreement with the factored path (same keys)
            row["max_abs_dq_vs_wce"] = float(jnp.max(jnp.abs(res[1] - ref_q)))
    return part
