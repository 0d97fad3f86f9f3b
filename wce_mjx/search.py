"""Algorithm 1 of the paper: CE / WCE search of the critic over actions, batched over states.

One function implements the whole family; three switches of `SearchConfig` turn the paper's
enhancements on or off (section III-B, Figs. 4, 5):

- `actor_init`: the initial mean is the actor's action (`init_mean`), else 0 (whatever
  `init_mean` is).
- `weighted`: elite weights w_i = exp(Q_i / T) (Eq. 1, computed as a softmax of Q / T, which
  is exact and cannot overflow), else equal weights 1 / M.
- `record_best`: return the best action seen over all iterations, else the last mean.

`PRESETS` names the paper's variants: plain CE is all three off, DDPG-CE is `actor_init` only,
DDPG-WCE is all on, and each "w/o ..." ablation turns one off.

Beyond the paper (both 0 in every preset): over an ensemble critic (`critic_ensemble` K > 1)
each sample is scored by `lower_bound`, mean - `kappa` * std of the members' Q, and with
`anchor_kappa` > 0 the start (the actor's action) is kept unless the searched action's
mean - anchor_kappa * std beats the start's (`search_critic`; the naive reference path
scores the lower bound too, without the anchor). Approach DDPG-WCE-LCB of the evaluation.

Per iteration (R of them, R static): sample N actions a_i = clip(mu + sigma * eps_i, -1, 1),
A = {mu} + {a_1..a_N} (mu first), evaluate Q on all N + 1, update the best seen, take the top M
of A as elites and set mu, sigma^2 to their (weighted) mean and diagonal variance (Eq. 1, the
biased form: divided by the sum of weights), sigma^2 floored at `var_floor`.

Design choices (state them where results are reported):
- Actions live in [-1, 1]^d: samples outside are clipped to the box (so several samples can
  coincide on a face; ties in Q are broken towards the lower index, mu first). The initial
  mean is clipped too. Means of clipped elites stay inside the box (convex combinations).
- Variance: per action dimension (diagonal), floored at `SearchConfig.var_floor` (default
  1e-6, i.e. sigma >= 1e-3) after every update, so a search whose elites coincide keeps
  sampling a small neighbourhood instead of collapsing to one point.
- `record_best=False` returns the last mean, which is never evaluated by the loop; its Q is
  computed with ONE extra critic(-head) evaluation, so the returned q is always the critic's
  honest value of the returned action.
- The noise of all R iterations, eps ~ N(0, 1) of shape [R, N, d], is drawn up front
  (`noise`); the iterations run in one `lax.scan`. A batch of B states uses
  `jax.random.split(key, B)`, one key per state.
- Traced-value behaviour (cannot be checked in Python): NaN Q values are treated as -inf
  (they are never the best and never an elite before a finite value); if all M elites are
  -inf the weights fall back to equal. Q must not be +inf.

Entry points:
- `search(q_fn, init_mean[d], key, config)`: one state, any batched q_fn [K, d] -> [K].
- `search_batch(q_fn, ctx, init_mean[B, d], key, config)`: B states, q_fn(ctx_b, a[K, d]).
- `search_critic(networks, critic_params, obs[B, ...], init_mean[B, d], key, config)`: the
  critic's conv trunk once per state, only the head for the (N + 1) R samples; jitted (one
  XLA executable per batch shape and config).
- `search_critic_naive(...)`: the whole critic (trunk included) on every sample, in chunks of
  states; the reference and the benchmark's baseline.
- `search_trace(...)`: every intermediate of one search (figures, tests).

`search` and `search_batch` are pure traceable functions: call them under `jax.jit`.
All validation (config values, shapes) happens in Python before any tracing.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp

from wce_mjx.config import SearchConfig
from wce_mjx.networks import Networks, Params

QFn = Callable[[jax.Array], jax.Array]  # a[K, d] -> q[K]

PRESETS: dict[str, SearchConfig] = {
    "CE": SearchConfig(actor_init=False, weighted=False, record_best=False),
    "DDPG-CE": SearchConfig(actor_init=True, weighted=False, record_best=False),
    "DDPG-WCE": SearchConfig(),
    "w/o actor_init": SearchConfig(actor_init=False),
    "w/o weighted_statistic": SearchConfig(weighted=False),
    "w/o record_best": SearchConfig(record_best=False),
}
DEFAULT = PRESETS["DDPG-WCE"]  # the paper's search (R=3, N=64, M=6, sigma^2=0.09, T=0.2)


def preset(name: str, **changes: Any) -> SearchConfig:
    """`PRESETS[name]` with some fields replaced (e.g. iterations=5); validated."""
    if name not in PRESETS:
        raise ValueError(f"name: unknown search preset {name!r}; known: {sorted(PRESETS)}")
    cfg = dataclasses.replace(PRESETS[name], **changes)
    cfg.validate()
    return cfg


# ----------------------------------------------------------------------------- validation


def _check_config(config: SearchConfig) -> None:
    if not isinstance(config, SearchConfig):
        raise ValueError(f"config: must be a SearchConfig, got {type(config).__name__}")
    config.validate()


def _check_key(key: Any, name: str = "key") -> None:
    shape, dtype = jnp.shape(key), getattr(key, "dtype", None)
    if dtype is not None and jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key):
        if shape != ():
            raise ValueError(f"{name}: must be one PRNG key (shape ()), got shape {shape}")
    elif shape != (2,) or dtype != jnp.uint32:
        raise ValueError(f"{name}: must be a PRNG key (jax.random.key or a uint32[2] PRNGKey), "
                         f"got shape {shape} dtype {dtype}")


def _check_q_fn_out(out: Any, k: int, name: str = "q_fn") -> None:
    shape = getattr(out, "shape", None)
    if shape != (k,) or not jnp.issubdtype(out.dtype, jnp.floating):
        raise ValueError(f"{name}: must map actions [K, d] to float Q values [K]; for K = {k} "
                         f"it returned {getattr(out, 'dtype', type(out))}{shape}")


def _action_dim(init_mean: Any, ndim: int, name: str = "init_mean") -> int:
    shape = jnp.shape(init_mean)
    if len(shape) != ndim or shape[-1] < 1 or (ndim == 2 and shape[0] < 1):
        want = "[d]" if ndim == 1 else "[B, d]"
        raise ValueError(f"{name}: must have shape {want} with d >= 1, got {shape}")
    return int(shape[-1])


# ----------------------------------------------------------------------------- the algorithm


class Carry(NamedTuple):
    """The state of one state's search between iterations."""

    mean: jax.Array  # f32[d]
    var: jax.Array  # f32[d]
    best_action: jax.Array  # f32[d]
    best_q: jax.Array  # f32[]


def noise(key: chex.PRNGKey, config: SearchConfig, action_dim: int) -> jax.Array:
    """The standard-normal noise of one search: f32[R, N, d] (all iterations up front)."""
    return jax.random.normal(key, (config.iterations, config.population, action_dim),
                             jnp.float32)


def elite_weights(q_elite: jax.Array, config: SearchConfig) -> jax.Array:
    """Weights of the M elites, f32[M], summing to 1.

    weighted: w_i = exp(Q_i / T) / sum_j exp(Q_j / T) = softmax(Q / T) (max subtracted, so
    no overflow for any Q / T); else 1 / M. -inf entries get weight 0; all -inf -> 1 / M.
    """
    m = q_elite.shape[-1]
    if not config.weighted:
        return jnp.full(q_elite.shape, 1.0 / m, jnp.float32)
    z = q_elite.astype(jnp.float32) / jnp.float32(config.temperature)
    z = jnp.where(jnp.isfinite(jnp.max(z, axis=-1, keepdims=True)), z, 0.0)
    return jax.nn.softmax(z, axis=-1)


def initial(init_mean: jax.Array, config: SearchConfig) -> Carry:
    """The search before its first iteration (Algorithm 1, line 1) for one state: the mean
    (init_mean f32[d] clipped to the box, or 0 without actor_init), sigma^2 = init_var, the
    mean as the best action so far with Q -inf."""
    d = init_mean.shape[-1]
    mean = (jnp.clip(init_mean.astype(jnp.float32), -1.0, 1.0) if config.actor_init
            else jnp.zeros((d,), jnp.float32))
    return Carry(mean, jnp.full((d,), config.init_var, jnp.float32), mean,
                  jnp.float32(-jnp.inf))


def step(q_fn: QFn, config: SearchConfig, carry: Carry, eps: jax.Array
          ) -> tuple[Carry, dict[str, jax.Array]]:
    """One iteration of Algorithm 1 (lines 3-7) for one state; eps f32[N, d] ->
    (carry, trace: candidates [N + 1, d], q [N + 1], elite_idx [M], weights [M], mean [d],
    var [d])."""
    mean, var, best_a, best_q = carry
    samples = jnp.clip(mean + jnp.sqrt(var) * eps, -1.0, 1.0)
    cand = jnp.concatenate([mean[None], samples], axis=0)  # [N + 1, d], mu first
    q = q_fn(cand)
    chex.assert_shape(q, (cand.shape[0],))
    q = q.astype(jnp.float32)
    q_rank = jnp.where(jnp.isnan(q), -jnp.inf, q)
    i = jnp.argmax(q_rank)  # first index among ties
    better = q_rank[i] > best_q
    best_a = jnp.where(better, cand[i], best_a)
    best_q = jnp.where(better, q_rank[i], best_q)
    q_elite, idx = jax.lax.top_k(q_rank, config.elites)  # ties: lower index first
    elites = cand[idx]  # [M, d]
    w = elite_weights(q_elite, config)
    new_mean = w @ elites
    new_var = jnp.maximum(w @ jnp.square(elites - new_mean), jnp.float32(config.var_floor))
    trace = dict(candidates=cand, q=q, elite_idx=idx, weights=w, mean=new_mean, var=new_var)
    return Carry(new_mean, new_var, best_a, best_q), trace


def finish(q_fn: QFn, config: SearchConfig, carry: Carry) -> tuple[jax.Array, jax.Array]:
    """The returned action f32[d] and its Q f32[]: the best seen (record_best), else the last
    mean."""
    if config.record_best:
        return carry.best_action, carry.best_q
    # The last mean was never evaluated: one more Q evaluation gives its honest value.
    return carry.mean, q_fn(carry.mean[None])[0].astype(jnp.float32)


def _run(q_fn: QFn, init_mean: jax.Array, key: chex.PRNGKey, config: SearchConfig,
         with_trace: bool = False) -> tuple[jax.Array, jax.Array, dict[str, jax.Array]]:
    eps = noise(key, config, init_mean.shape[-1])
    carry0 = initial(init_mean, config)
    carry, trace = jax.lax.scan(lambda c, e: step(q_fn, config, c, e), carry0, eps)
    action, q = finish(q_fn, config, carry)
    if not with_trace:
        return action, q, {}
    trace = dict(trace, noise=eps, init_mean=carry0.mean, best_action=carry.best_action,
                 best_q=carry.best_q, action=action, action_q=q)
    return action, q, trace


def _eval_sizes(config: SearchConfig) -> tuple[int, ...]:
    """The batch sizes K that q_fn is called with: N + 1, and 1 for the last mean's Q."""
    return (config.population + 1,) if config.record_best else (config.population + 1, 1)


def _check_generic(q_fn: QFn, init_mean: Any, key: Any, config: SearchConfig) -> int:
    _check_config(config)
    d = _action_dim(init_mean, 1)
    _check_key(key)
    if not callable(q_fn):
        raise ValueError(f"q_fn: must be callable, got {type(q_fn).__name__}")
    for k in _eval_sizes(config):
        _check_q_fn_out(jax.eval_shape(q_fn, jax.ShapeDtypeStruct((k, d), jnp.float32)), k)
    return d


def search(q_fn: QFn, init_mean: jax.Array, key: chex.PRNGKey,
           config: SearchConfig = DEFAULT) -> tuple[jax.Array, jax.Array]:
    """Algorithm 1 for one state.

    q_fn: batched Q, f32[K, d] -> f32[K] (K = N + 1, and K = 1 for record_best=False).
    init_mean: f32[d], the actor's action in [-1, 1]^d (ignored when config.actor_init=False:
    the search then starts from 0). key: one PRNG key.
    Returns (action f32[d] in [-1, 1]^d, q f32[] = q_fn of that action).
    Pure and traceable: call it under jax.jit (and jax.vmap over states, or use search_batch).
    """
    _check_generic(q_fn, init_mean, key, config)
    action, q, _ = _run(q_fn, jnp.asarray(init_mean), key, config)
    return action, q


def search_trace(q_fn: QFn, init_mean: jax.Array, key: chex.PRNGKey,
                 config: SearchConfig = DEFAULT) -> dict[str, jax.Array]:
    """`search` with every intermediate, per iteration r (leading axis R):

    candidates f32[R, N+1, d] (index 0 = the mean), q f32[R, N+1], elite_idx i32[R, M],
    weights f32[R, M], mean / var f32[R, d] (after the update), noise f32[R, N, d];
    plus init_mean f32[d] (the start actually used), best_action, best_q, action, action_q.
    """
    _check_generic(q_fn, init_mean, key, config)
    return _run(q_fn, jnp.asarray(init_mean), key, config, with_trace=True)[2]


def _check_batch(init_mean: Any, key: Any, config: SearchConfig) -> tuple[int, int]:
    _check_config(config)
    d = _action_dim(init_mean, 2)
    _check_key(key)
    return int(jnp.shape(init_mean)[0]), d


def search_batch(q_fn: Callable[[Any, jax.Array], jax.Array], ctx: Any, init_mean: jax.Array,
                 key: chex.PRNGKey, config: SearchConfig = DEFAULT
                 ) -> tuple[jax.Array, jax.Array]:
    """Algorithm 1 for B states at once (vmap over states).

    q_fn(ctx_b, a f32[K, d]) -> f32[K]: Q of state b; ctx: a pytree whose leaves have a leading
    axis B (per-state data, e.g. critic features). init_mean f32[B, d]; key: one PRNG key
    (split into B). Returns (actions f32[B, d], q f32[B]). Pure: call it under jax.jit.
    """
    b, d = _check_batch(init_mean, key, config)
    leaves = jax.tree_util.tree_leaves(ctx)
    for leaf in leaves:
        if jnp.ndim(leaf) < 1 or jnp.shape(leaf)[0] != b:
            raise ValueError(f"ctx: every leaf needs the leading batch axis B = {b}, "
                             f"got a leaf of shape {jnp.shape(leaf)}")
    ctx_one = jax.tree_util.tree_map(
        lambda x: jax.ShapeDtypeStruct(jnp.shape(x)[1:], jnp.result_type(x)), ctx)
    for k in _eval_sizes(config):
        _check_q_fn_out(jax.eval_shape(q_fn, ctx_one, jax.ShapeDtypeStruct((k, d), jnp.float32)),
                        k)
    return _vmapped(q_fn, ctx, jnp.asarray(init_mean), key, config)


def _vmapped(q_fn: Callable[[Any, jax.Array], jax.Array], ctx: Any, init_mean: jax.Array,
             key: chex.PRNGKey, config: SearchConfig) -> tuple[jax.Array, jax.Array]:
    keys = jax.random.split(key, init_mean.shape[0])

    def one(c: Any, m: jax.Array, k: chex.PRNGKey) -> tuple[jax.Array, jax.Array]:
        a, q, _ = _run(functools.partial(q_fn, c), m, k, config)
        return a, q

    return jax.vmap(one)(ctx, init_mean, keys)


# ----------------------------------------------------------------------------- the critic


def head_split(networks: Networks, critic_params: Params
               ) -> tuple[Callable[[jax.Array], jax.Array],
                          Callable[[jax.Array, jax.Array], jax.Array]]:
    """The critic head as (pre(h[..., F]) -> z[..., H1], post(z, a[..., d]) -> q[...]).

    The head's first layer is linear in concat(h, a) (`layers.CriticHead`): `pre` (the
    F x H1 product) runs once per state and `post` (d x H1, then the rest of the head and the
    output map) once per sample; post(pre(h), a) == q_from_features(h, a).
    """
    return (functools.partial(networks.head_pre, critic_params),
            functools.partial(networks.q_from_pre, critic_params))


def _check_critic(networks: Networks, critic_params: Params, obs: Any, init_mean: Any, key: Any,
                  config: SearchConfig) -> None:
    if not isinstance(networks, Networks):
        raise ValueError(f"networks: must be a Networks, got {type(networks).__name__}")
    networks.check_params(critic_params, "critic_params")
    b, d = _check_batch(init_mean, key, config)
    if d != networks.action_dim:
        raise ValueError(f"init_mean: action dimension {d} != networks.action_dim "
                         f"{networks.action_dim}")
    want = (b, *networks.obs_shape)
    if tuple(jnp.shape(obs)) != want:
        raise ValueError(f"obs: must have shape [B, *obs_shape] = {want} (B from init_mean), "
                         f"got {tuple(jnp.shape(obs))}")


def lower_bound(q_members: jax.Array, kappa: float) -> jax.Array:
    """mean - kappa * std over the members' Q [K, ...] (the leading axis); K = 1: Q."""
    if q_members.shape[0] == 1:
        return q_members[0]
    if kappa == 0:
        return jnp.mean(q_members, axis=0)
    return jnp.mean(q_members, axis=0) - kappa * jnp.std(q_members, axis=0)


def search_critic_unchecked(critic_params: Params, obs: jax.Array, init_mean: jax.Array,
                  key: chex.PRNGKey, *, networks: Networks, config: SearchConfig,
                  factored: bool = True) -> tuple[jax.Array, jax.Array]:
    """The network path without validation or jit: for use inside other jitted code (the
    trainer's search-in-training). Same arguments and results as `search_critic`."""
    if networks.ensemble > 1:
        return _search_ensemble(critic_params, obs, init_mean, key, networks, config)
    h = networks.features(critic_params, obs)  # [B, F]: the trunk, once per state
    if factored:
        pre, post = head_split(networks, critic_params)
        return _anchored(lambda z, a: post(z, a)[None], pre(h), init_mean, key, config)

    def q_fn(h_b: jax.Array, a: jax.Array) -> jax.Array:
        return networks.q_from_features(critic_params,
                                        jnp.broadcast_to(h_b, (a.shape[0], *h_b.shape)), a)

    return _anchored(lambda h_b, a: q_fn(h_b, a)[None], h, init_mean, key, config)


def _search_ensemble(critic_params: Params, obs: jax.Array, init_mean: jax.Array,
                     key: chex.PRNGKey, networks: Networks, config: SearchConfig
                     ) -> tuple[jax.Array, jax.Array]:
    """The search over an ensemble critic: its trunk once per state and member, the heads'
    pre once per state (`head_pre`, member axis first, moved after the state axis), the post
    of every member for every sample; samples scored by `lower_bound` (config.kappa)."""
    z = networks.head_pre(critic_params, networks.features(critic_params, obs))  # [K, B, ...]
    z = jnp.moveaxis(z, 0, 1)  # [B, K, ...]
    return _anchored(lambda z_b, a: networks.q_from_pre(critic_params, z_b, a), z,
                     init_mean, key, config)


def _anchored(members_fn: Callable[[Any, jax.Array], jax.Array], ctx: Any,
              init_mean: jax.Array, key: chex.PRNGKey, config: SearchConfig
              ) -> tuple[jax.Array, jax.Array]:
    """Algorithm 1 over states with per-member Q members_fn(ctx_b, a [K', d]) -> [K, K'],
    each sample scored by lower_bound(., config.kappa); with config.anchor_kappa > 0 the
    start (the actor's action) is kept wherever the searched action's lower bound at
    anchor_kappa does not beat the start's. Returns (actions [B, d], their scores [B])."""
    def q_fn(c: Any, a: jax.Array) -> jax.Array:
        return lower_bound(members_fn(c, a), config.kappa)

    actions, q = _vmapped(q_fn, ctx, init_mean, key, config)
    if config.anchor_kappa <= 0:
        return actions, q
    start = jnp.clip(init_mean.astype(jnp.float32), -1.0, 1.0)

    def gate(c: Any, a: jax.Array, s: jax.Array) -> jax.Array:
        bound = lower_bound(members_fn(c, jnp.stack([a, s])), config.anchor_kappa)  # [2]
        return bound[0] > bound[1]

    better = jax.vmap(gate)(ctx, actions, start)
    keep = jnp.where(better[:, None], actions, start)
    q_keep = jax.vmap(lambda c, a: q_fn(c, a[None])[0])(ctx, keep)
    return keep, jnp.where(better, q, q_keep)


_search_critic_jit = jax.jit(search_critic_unchecked,
                             static_argnames=("networks", "config", "factored"))


def search_critic(networks: Networks, critic_params: Params, obs: jax.Array,
                  init_mean: jax.Array, key: chex.PRNGKey,
                  config: SearchConfig = DEFAULT, factored: bool = True
                  ) -> tuple[jax.Array, jax.Array]:
    """Algorithm 1 over the critic for B states in one jitted call (one XLA executable).

    obs [B, *networks.obs_shape] (uint8 images or float vectors); init_mean f32[B, d] (the
    actor's actions); key: one PRNG key. The conv trunk runs once per state; only the head
    runs for the (N + 1) R samples. factored=True also hoists the head's first-layer product
    with the features out of the sample loop (`head_split`); False evaluates
    q_from_features(h broadcast to K, a) literally. Returns (actions f32[B, d], q f32[B]).
    Compiles once per (B, networks, config, factored); params, obs, means and keys are traced.
    """
    _check_config(config)
    _check_critic(networks, critic_params, obs, init_mean, key, config)
    return _search_critic_jit(critic_params, obs, init_mean, key, networks=networks,
                              config=config, factored=factored)


@functools.partial(jax.jit, static_argnames=("networks", "config", "chunk"))
def _search_critic_naive_jit(critic_params: Params, obs: jax.Array, init_mean: jax.Array,
                             key: chex.PRNGKey, *, networks: Networks, config: SearchConfig,
                             chunk: int) -> tuple[jax.Array, jax.Array]:
    keys = jax.random.split(key, init_mean.shape[0])

    def one(args: tuple[jax.Array, jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
        o, m, k = args

        def q_fn(a: jax.Array) -> jax.Array:  # the whole critic on every sample
            return lower_bound(networks.critic_members(
                critic_params, jnp.broadcast_to(o, (a.shape[0], *o.shape)), a), config.kappa)

        a, q, _ = _run(q_fn, m, k, config)
        return a, q

    return jax.lax.map(one, (obs, init_mean, keys), batch_size=chunk)


def search_critic_naive(networks: Networks, critic_params: Params, obs: jax.Array,
                        init_mean: jax.Array, key: chex.PRNGKey,
                        config: SearchConfig = DEFAULT, chunk: int = 32
                        ) -> tuple[jax.Array, jax.Array]:
    """Like `search_critic`, but the whole critic (trunk included) runs on every sample.

    The reference for the factored path and the benchmark's baseline; (N + 1) R trunk
    evaluations per state. States are processed `chunk` at a time (lax.map with batch_size;
    all 1,100 at once asked XLA for a 35 GB buffer on an H100). Same keys -> same result as
    `search_critic` up to float rounding.
    """
    _check_config(config)
    _check_critic(networks, critic_params, obs, init_mean, key, config)
    if not isinstance(chunk, int) or chunk < 1:
        raise ValueError(f"chunk: must be a positive int, got {chunk!r}")
    return _search_critic_naive_jit(critic_params, obs, init_mean, key, networks=networks,
                                    config=config, chunk=min(chunk, int(jnp.shape(obs)[0])))
