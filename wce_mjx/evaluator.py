"""The evaluator: what every approach does on a fixed set of block placements.

`make_episodes` draws the placements (one key for the whole set: every approach, seed and run
evaluated with the same EvalConfig sees the same ones), `Evaluator` turns an approach (SL, DDPG,
or a search over the critic) into actions [S, E, 3] for every seed and grasps with them.
`progress_evaluator` is the callback training calls every `eval_every` iterations
(`wce_mjx.train.train(progress_fn=...)`); `uniform_grasps` draws grasps nobody steered the
critic towards (scored with `stats.roc_auc`). Table I is `wce_mjx.evaluate`, its statistics
`wce_mjx.stats`.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from wce_mjx import search, sharding, stats
from wce_mjx.config import ConfigError, EvalConfig, SearchConfig, TrainConfig
from wce_mjx.env import GraspEnv, batch_grasp, batch_observe, batch_reset
from wce_mjx.networks import Networks
from wce_mjx.task import GraspTask

SEARCH_SWITCHES = tuple(search.PRESETS)  # search approaches (and ablation variants)
LCB = "DDPG-WCE-LCB"  # not in the paper: DDPG-WCE scoring an ensemble's lower bound
WIDE = "DDPG-WCE-wide"  # not in the paper: DDPG-WCE searching further from the actor
# WIDE's search: 5 iterations of 256 samples from an initial variance of 0.25 (the paper's
# 3 x 64 from 0.09), 6.7x the critic evaluations; chosen on assets/validation.json at the
# CPU learning check (experiments/results/search-budget-cpu/)
WIDE_SEARCH = {"iterations": 5, "population": 256, "init_var": 0.25}
SEARCHES = (*SEARCH_SWITCHES, LCB, WIDE)


def search_config(base: SearchConfig, name: str, cfg: EvalConfig | None = None
                  ) -> SearchConfig:
    """The search settings of `base` (R, N, M, sigma^2, T) with the switches of preset `name`
    (the paper's searches: no lower bound, no anchor); for LCB DDPG-WCE's switches with
    `cfg`'s lcb_kappa and lcb_anchor; for WIDE DDPG-WCE's with WIDE_SEARCH's R, N, sigma^2."""
    p = search.PRESETS["DDPG-WCE" if name in (LCB, WIDE) else name]
    kappa, anchor = (0.0, 0.0) if name != LCB else (
        (cfg or EvalConfig()).lcb_kappa, (cfg or EvalConfig()).lcb_anchor)
    out = dataclasses.replace(base, actor_init=p.actor_init, weighted=p.weighted,
                              record_best=p.record_best, kappa=kappa, anchor_kappa=anchor)
    return dataclasses.replace(out, **WIDE_SEARCH) if name == WIDE else out


# ----------------------------------------------------------------------------- episodes


@dataclasses.dataclass(frozen=True)
class Episodes:
    """The evaluation set: `episodes` placements of each object (the catalog: 18 blocks)."""

    block_ids: np.ndarray  # int32 [E] (E = objects * episodes), block-major
    states: Any  # env.State with leading [E]
    obs: jax.Array  # uint8 [E, S, S, 4]


def make_episodes(env: Any, cfg: EvalConfig, block_ids: tuple[int, ...] | None = None
                  ) -> Episodes:
    """`cfg.episodes` placements of each of `block_ids` (default: every object of the env's
    set, in the set's order). Episode i's placement comes from key i of one split of
    cfg.placement_seed, and JAX's split is prefix-stable, so a set that begins with the
    catalog (assets/novel.json includes it) places the catalog's blocks exactly as the
    catalog alone does (the searches' noise is drawn per batch, so a search may still
    differ on a few of those episodes)."""
    ids = np.repeat(np.asarray(env.block_ids if block_ids is None else block_ids, np.int32),
                    cfg.episodes)
    keys = jax.random.split(jax.random.PRNGKey(cfg.placement_seed), len(ids))
    states = batch_reset(env, keys, jnp.asarray(ids))
    obs = batch_observe(env, states)
    return Episodes(block_ids=ids, states=states, obs=obs)


def seed_params(tree: Any, s: int) -> Any:
    """Seed s of a parameter pytree whose leaves have a leading seed axis."""
    return jax.tree_util.tree_map(lambda x: x[s], tree)


class ChunkStore:
    """The finished chunks of an evaluation, saved the moment each finishes (one .npz,
    replaced atomically: a kill never leaves half a file), so that a stopped evaluation
    continues where it was: `chunked` skips every chunk the store holds. Keys are
    '<scope>/<lo>:<hi>' (the items a chunk covers), so a store never mixes chunkings.
    `before_chunk(where)` runs before every chunk the store does not hold (e.g. a time limit
    that raises); `path` None keeps the chunks in memory only."""

    def __init__(self, path: Path | None, before_chunk: Callable[[str], None] | None = None):
        self.path, self.before_chunk = path, before_chunk
        self.arrays: dict[str, np.ndarray] = {}
        if path is not None and path.exists():
            with np.load(path, allow_pickle=False) as f:
                self.arrays = {k: f[k] for k in f.files}

    def scope(self, name: str) -> Scope:
        return Scope(self, name)

    def put(self, key: str, value: np.ndarray) -> None:
        self.arrays[key] = value
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_suffix(".tmp.npz")
            np.savez(tmp, **self.arrays)
            tmp.replace(self.path)


@dataclasses.dataclass(frozen=True)
class Scope:
    """The chunks of one computation (e.g. one approach's actions for one seed) in a store."""

    store: ChunkStore
    name: str

    def get(self, lo: int, hi: int) -> np.ndarray | None:
        return self.store.arrays.get(f"{self.name}/{lo}:{hi}")

    def put(self, lo: int, hi: int, value: Any) -> None:
        self.store.put(f"{self.name}/{lo}:{hi}", np.asarray(value))

    def before(self, lo: int, hi: int, n: int) -> None:
        if self.store.before_chunk is not None:
            self.store.before_chunk(f"{self.name}, items {lo}-{hi} of {n}")


def chunked(fn: Callable, n: int, chunk: int, *args: Any, mesh: Any = None,
            store: Scope | None = None) -> Any:
    """fn over the leading axis of args in chunks of `chunk` items.

    Every chunk is padded to the same size (so one compiled shape serves all) and, with a
    device mesh, to a multiple of the device count, then split over the devices along that
    axis (`wce_mjx.sharding`); the padding is dropped from the outputs. With a `store` (fn
    then returns one array), chunks held there are not computed again, and each new one is
    put there as it finishes.
    """
    size = min(chunk, n)
    if mesh is not None:
        size = sharding.pad_to(size, mesh.size)
    outs = []
    for lo in range(0, n, chunk):
        hi = min(lo + chunk, n)
        if store is not None and (held := store.get(lo, hi)) is not None:
            outs.append(jnp.asarray(held))
            continue
        if store is not None:
            store.before(lo, hi, n)
        pad = size - (hi - lo)

        def take(x, lo=lo, hi=hi, pad=pad):
            x = x[lo:hi]
            return jnp.concatenate([x, jnp.repeat(x[-1:], pad, 0)]) if pad else x

        part = [jax.tree_util.tree_map(take, a) for a in args]
        if mesh is not None:
            part = sharding.shard_batch(part, mesh)
        out = jax.tree_util.tree_map(lambda x, m=hi - lo: x[:m], fn(*part))
        if store is not None:
            store.put(lo, hi, out)
        outs.append(out)
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *outs)


CPU_GRASP_BATCH = 256


def grasp_batch(n: int) -> int:
    """How many worlds one compiled grasp call may simulate: n, or on a CPU backend at most
    CPU_GRASP_BATCH. On 2 CPU cores (jax 0.10.2) a vmapped grasp of 360 or 1,000 worlds hung
    (every thread waiting, load 0) where 256 and 300 ran; outcomes do not depend on the
    batch, so a CPU simply grasps in smaller pieces."""
    return n if jax.default_backend() != "cpu" else min(n, CPU_GRASP_BATCH)


def uniform_grasps(task: Any, key: jax.Array, n: int, batch: int) -> dict[str, np.ndarray]:
    """n uniform random grasps of the task's blocks at random placements: obs uint8
    [n, S, S, 4], action [n, 3], reward [n] (host arrays), simulated `batch` at a time
    (at most `grasp_batch` allows)."""
    batch = grasp_batch(batch)
    parts = [jax.device_get(_uniform_grasps(task, batch, k))
             for k in jax.random.split(key, -(-n // batch))]
    cat = lambda f: np.concatenate([getattr(p, f) for p in parts])[:n]  # noqa: E731
    return {"obs": cat("obs"), "action": cat("action"), "reward": cat("reward")}


@functools.partial(jax.jit, static_argnums=(0, 1))
def _uniform_grasps(task: Any, batch: int, key: jax.Array) -> Any:
    k_reset, k_act, k_step = jax.random.split(key, 3)
    carry = task.reset(k_reset, batch)
    obs = task.observe(carry)
    a = jax.random.uniform(k_act, (batch, task.action_dim), minval=-1.0, maxval=1.0)
    return task.step(carry, obs, a, k_step)[1]


@functools.partial(jax.jit, static_argnums=0)
def seed_actor(nets: Networks, params: Any, obs: jax.Array) -> jax.Array:
    """Actions [S, B, 3] of seed-stacked actor params (leading [S]) on obs [B, ...]."""
    return jax.vmap(nets.actor, in_axes=(0, None))(params, obs)


@functools.partial(jax.jit, static_argnums=0)
def seed_critic(nets: Networks, params: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
    """Q [S, B] of seed-stacked critic params (leading [S]) on obs [B, ...], action [B, 3]."""
    return jax.vmap(nets.critic, in_axes=(0, None, None))(params, obs, action)


def seed_digest(tree: Any, s: int) -> str:
    """A short digest of seed s's parameters (leading seed axis): the key under which a
    store keeps what that seed computed, so changed parameters never reuse it."""
    h = hashlib.sha1()
    for leaf in jax.tree_util.tree_leaves(tree):
        h.update(np.ascontiguousarray(np.asarray(leaf[s])).tobytes())
    return h.hexdigest()[:12]


class Evaluator:
    """Actions of each approach and the grasp outcomes, for every seed of a run (or of
    several runs of one experiment: `params.load_runs`'s params, whose 'seeds' and
    'sl_seeds' name them)."""

    def __init__(self, env: Any, nets: Any, params: dict[str, Any], cfg: EvalConfig,
                 mesh: Any = None):
        self.env, self.nets, self.params, self.cfg, self.mesh = env, nets, params, cfg, mesh

    def _scope(self, store: ChunkStore | None, what: str, tree: Any, s: int | None
               ) -> Scope | None:
        """The store's scope of `what` for seed index s (None: every seed at once) of the
        seed-stacked parameters `tree`."""
        if store is None:
            return None
        n = jax.tree_util.tree_leaves(tree)[0].shape[0]
        seeds = range(n) if s is None else (s,)
        return store.scope(f"{what}/" + "+".join(seed_digest(tree, i) for i in seeds))

    def _policy(self, params: Any, episodes: Episodes, scope: Scope | None) -> jax.Array:
        """Actions [S, E, 3] of seed-stacked actor-architecture params."""
        n = len(episodes.block_ids)
        per_chunk = lambda o: jnp.swapaxes(  # noqa: E731  [E', S, 3]
            seed_actor(self.nets, params, o), 0, 1)
        return jnp.swapaxes(chunked(per_chunk, n, self.cfg.search_chunk, episodes.obs,
                                    mesh=self.mesh, store=scope), 0, 1)

    def actions(self, approach: str, episodes: Episodes, store: ChunkStore | None = None
                ) -> jax.Array:
        """Actions [S, E, 3] of `approach` on the evaluation set; with a `store`, every
        chunk (of the policy, and of each seed's search) is kept there and not recomputed."""
        cfg, n = self.cfg, len(episodes.block_ids)
        if approach == "SL":
            if "sl" not in self.params:
                raise ConfigError("approach SL: the run has no SL checkpoint (train_sl=false)")
            sl = self.params["sl"]
            return self._policy(sl, episodes, self._scope(store, "actions/SL", sl, None))
        actor_p = self.params["actor"]
        actor = self._policy(actor_p, episodes,
                             self._scope(store, "actions/DDPG", actor_p, None))
        if approach == "DDPG":
            return actor
        scfg = search_config(cfg.search, approach, cfg)
        key = jax.random.PRNGKey(cfg.search_seed)
        out = []
        for s in range(actor.shape[0]):
            critic = seed_params(self.params["critic"], s)
            scope = None if store is None else store.scope(  # the search starts at the actor
                f"actions/{approach}/{seed_digest(actor_p, s)}+"
                f"{seed_digest(self.params['critic'], s)}")
            a = chunked(lambda o, m, critic=critic: search.search_critic(
                self.nets, critic, o, m, key, scfg)[0], n, cfg.search_chunk, episodes.obs,
                actor[s], mesh=self.mesh, store=scope)
            out.append(a)
        return jnp.stack(out)

    def outcomes(self, actions: jax.Array, episodes: Episodes, store: ChunkStore | None = None,
                 name: str = "") -> np.ndarray:
        """Rewards [S, E] (float 0/1) of grasping with actions [S, E, 3], seed by seed; with
        a `store`, every grasp chunk is kept there under `name` and the actions' digest."""
        out = []
        for s in range(actions.shape[0]):
            a = actions[s]
            scope = None
            if store is not None:
                digest = hashlib.sha1(np.ascontiguousarray(np.asarray(a)).tobytes())
                scope = store.scope(f"rewards/{name}/{digest.hexdigest()[:12]}")
            reward = chunked(lambda st, ac: batch_grasp(self.env, st, ac)[0],
                             len(episodes.block_ids), grasp_batch(self.cfg.grasp_chunk),
                             episodes.states, a, mesh=self.mesh, store=scope)
            out.append(np.asarray(reward))
        return np.stack(out)


# ----------------------------------------------------------------------------- during training


PROGRESS_PLACEMENT_SEED = 31_337  # held-out placements for progress evaluation
PROGRESS_AUC_SEED = 31_338  # uniform random grasps at other held-out placements


CPU_SEARCH_MEMBERS = 2560  # states x critic members per progress search call on a CPU


def progress_search_chunk(nets: Networks) -> int:
    """States per search call of the progress evaluation: EvalConfig's default, but on a CPU
    an ensemble's at most CPU_SEARCH_MEMBERS // members (on 24 GB, ens5 searched 520 states
    in one call, and ran out of memory at 1,160, the 58 objects of assets/polycubes.json at
    20 episodes). The search noise is drawn per call, so this changes a state's noise only
    where a search is now split: an ensemble's, of more states than that, on a CPU."""
    chunk = EvalConfig().search_chunk
    if jax.default_backend() == "cpu" and nets.ensemble > 1:
        chunk = max(1, min(chunk, CPU_SEARCH_MEMBERS // nets.ensemble))
    return chunk


def progress_evaluator(cfg: TrainConfig, env: GraspEnv, nets: Networks
                       ) -> Callable[[Any], dict[str, np.ndarray]]:
    """state -> per-seed [S] rates on held-out placements (a placement seed that neither
    training nor `wce_mjx.evaluate` uses): 'actor_success' and 'wce_success' (DDPG-WCE) on the
    training blocks, 'test_actor_success' and 'test_wce_success' on the test blocks (a set's
    novel objects are left out: nothing is tuned on them), and with
    eval_auc_grasps > 0 'critic_auc', the critic's ROC AUC on that many uniform random grasps
    of the training blocks (does it rank grasps it was not steered towards?). The grasps
    are simulated in cfg.eval_physics ('' = env's own physics)."""
    if cfg.eval_physics and cfg.eval_physics != env.config.impl:
        env = GraspEnv(env.config.with_impl(cfg.eval_physics))
    ecfg = EvalConfig(episodes=cfg.eval_episodes, placement_seed=PROGRESS_PLACEMENT_SEED,
                      search_chunk=progress_search_chunk(nets))
    ev = Evaluator(env, nets, {}, ecfg)  # compiled once, new parameters each call
    cache: dict[str, Any] = {}

    def progress(state: Any) -> dict[str, np.ndarray]:
        if "episodes" not in cache:  # rendered on first use, not when the run is built
            cache["episodes"] = make_episodes(  # the train and test objects (catalog: all)
                env, ecfg, tuple(b.id for b in env.objects.blocks if b.split != "novel"))
            if cfg.eval_auc_grasps:
                cache["grasps"] = uniform_grasps(
                    GraspTask(env), jax.random.PRNGKey(PROGRESS_AUC_SEED), cfg.eval_auc_grasps,
                    min(cfg.eval_auc_grasps, 1024))
        episodes = cache["episodes"]
        test = stats.split_mask(episodes.block_ids, "test", env.objects)
        ev.params = {"actor": state.agent.actor, "critic": state.agent.critic}
        out = {}
        for name, a in (("actor", "DDPG"), ("wce", "DDPG-WCE")):
            r = ev.outcomes(ev.actions(a, episodes), episodes)  # [S, E]
            out[f"{name}_success"] = r[:, ~test].mean(axis=1)
            out[f"test_{name}_success"] = r[:, test].mean(axis=1)
        if cfg.eval_auc_grasps:
            g = cache["grasps"]
            q = chunked(lambda o, a: seed_critic(nets, state.agent.critic, o, a).T,
                                 len(g["reward"]), 256, g["obs"], g["action"])  # [n, S]
            out["critic_auc"] = np.array([stats.roc_auc(qs, g["reward"])
                                          for qs in np.asarray(q).T])
        return out

    return progress
