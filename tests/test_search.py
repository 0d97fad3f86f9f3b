"""Tests of wce_mjx.search (Algorithm 1: CE / WCE and its switches), on CPU.

Synthetic Q functions with known optima, a straightforward NumPy reference of Algorithm 1 fed
the same Gaussian noise, and tiny networks for the critic path.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wce_mjx import search as S
from wce_mjx.config import CameraConfig, ConfigError, EnvConfig, NetworkConfig, SearchConfig
from wce_mjx.networks import make_networks

# the module's fixtures compile large programs: one pytest-xdist worker builds them once
pytestmark = pytest.mark.xdist_group("test_search")

# ----------------------------------------------------------------------------- helpers


def bumps(a, centres, heights, widths, xp=jnp):
    """Sum of Gaussian bumps: a[K, d] -> [K]; centres [J, d], heights [J], widths [J]."""
    d2 = xp.sum((a[:, None, :] - centres[None]) ** 2, axis=-1)  # [K, J]
    return xp.sum(heights[None] * xp.exp(-d2 / widths[None]), axis=-1)


def bimodal_params(d: int):
    c = np.stack([np.linspace(-0.6, 0.5, d), np.linspace(0.7, -0.2, d)]).astype(np.float32)
    return c, np.array([1.0, 0.8], np.float32), np.array([0.15, 0.05], np.float32)


def reference(q, init_mean, eps, cfg: SearchConfig):
    """Algorithm 1 in plain NumPy (float64), written from the paper; eps [R, N, d]."""
    eps = np.asarray(eps, np.float64)
    d = eps.shape[-1]
    mu = np.clip(np.asarray(init_mean, np.float64), -1, 1) if cfg.actor_init else np.zeros(d)
    var = np.full(d, cfg.init_var)
    best_a, best_q = mu.copy(), -np.inf
    for r in range(cfg.iterations):
        samples = np.clip(mu + np.sqrt(var) * eps[r], -1.0, 1.0)
        cand = np.concatenate([mu[None], samples])
        qs = q(cand)
        i = int(np.argmax(qs))
        if qs[i] > best_q:
            best_a, best_q = cand[i].copy(), qs[i]
        top = np.argsort(-qs, kind="stable")[: cfg.elites]
        elites, qe = cand[top], qs[top]
        if cfg.weighted:
            w = np.exp((qe - qe.max()) / cfg.temperature)  # = exp(Q/T) / sum exp(Q/T)
            w = w / w.sum()
        else:
            w = np.full(cfg.elites, 1.0 / cfg.elites)
        mu = w @ elites
        var = np.maximum(w @ (elites - mu) ** 2, cfg.var_floor)
    if cfg.record_best:
        return best_a, best_q
    return mu, q(mu[None])[0]


@contextlib.contextmanager
def count_compiles():
    """Counts XLA backend compiles and jaxpr traces inside the block."""
    counts = {"compile": 0, "trace": 0, "names": []}

    def listener(event, duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            counts["compile"] += 1
            counts["names"].append(kwargs.get("fun_name"))
        elif event == "/jax/core/compile/jaxpr_trace_duration":
            counts["trace"] += 1

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield counts
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


@functools.cache
def jitted_search(cfg: SearchConfig, record: bool = False):
    """jit(search) over bump parameters (one compile per config and shapes)."""

    def run(centres, heights, widths, mean, key):
        q = functools.partial(bumps, centres=centres, heights=heights, widths=widths)
        if record:
            return S.search_trace(q, mean, key, cfg)
        return S.search(q, mean, key, cfg)

    return jax.jit(run)


# ----------------------------------------------------------------------------- presets


def test_presets_are_the_paper_switches():
    sw = {k: (c.actor_init, c.weighted, c.record_best) for k, c in S.PRESETS.items()}
    assert sw == {
        "CE": (False, False, False),
        "DDPG-CE": (True, False, False),
        "DDPG-WCE": (True, True, True),
        "w/o actor_init": (False, True, True),
        "w/o weighted_statistic": (True, False, True),
        "w/o record_best": (True, True, False),
    }
    for c in S.PRESETS.values():  # paper defaults everywhere else
        assert (c.iterations, c.population, c.elites, c.init_var, c.temperature) == (
            3, 64, 6, 0.09, 0.2)
    assert S.preset("CE", iterations=5).iterations == 5
    with pytest.raises(ValueError, match="name"):
        S.preset("WCE++")
    with pytest.raises(ConfigError, match="elites"):
        S.preset("CE", elites=100)


REF_CASES = [(name, 3) for name in S.PRESETS] + [(n, d) for d in (1, 5)
                                                  for n in ("CE", "DDPG-WCE")]


@pytest.mark.parametrize("name,d", REF_CASES)
def test_presets_match_numpy_reference(name, d):
    """Each preset equals the NumPy Algorithm 1 fed the same noise (d = 1, 3, 5 all work)."""
    cfg = S.PRESETS[name]
    c, h, w = bimodal_params(d)
    init = np.linspace(0.2, -0.3, d).astype(np.float32)
    for seed in (0, 1, 2):
        key = jax.random.key(seed)
        tr = jitted_search(cfg, record=True)(c, h, w, init, key)
        eps = np.asarray(tr["noise"])
        assert eps.shape == (3, 64, d)
        ref_a, ref_q = reference(lambda a: bumps(a, c, h, w, xp=np), init, eps, cfg)
        np.testing.assert_allclose(np.asarray(tr["action"]), ref_a, rtol=0, atol=1e-5)
        np.testing.assert_allclose(float(tr["action_q"]), ref_q, rtol=1e-5, atol=1e-6)
    if name == "DDPG-WCE" and d == 3:  # the plain entry point and the noise it uses agree
        np.testing.assert_array_equal(np.asarray(S.noise(key, cfg, d)), eps)
        a, q = jitted_search(cfg)(c, h, w, init, key)
        np.testing.assert_allclose(np.asarray(a), ref_a, rtol=0, atol=1e-5)
        assert a.shape == (d,) and q.shape == ()


def test_ce_ignores_init_mean_and_actor_init_uses_it():
    c, h, w = bimodal_params(3)
    key = jax.random.key(3)
    for name, same in (("CE", True), ("w/o actor_init", True), ("DDPG-CE", False)):
        f = jitted_search(S.PRESETS[name], record=True)
        t1 = f(c, h, w, np.array([0.9, -0.9, 0.0], np.float32), key)
        t2 = f(c, h, w, np.array([-0.5, 0.4, 0.1], np.float32), key)
        assert np.array_equal(np.asarray(t1["action"]), np.asarray(t2["action"])) == same, name
        if same:
            np.testing.assert_array_equal(np.asarray(t1["candidates"][0, 0]), np.zeros(3))


# ----------------------------------------------------------------------------- properties


@pytest.mark.parametrize("d", [1, 5])
def test_wce_reaches_optimum_of_concave_q(d):
    """Q = -|a - a*|^2 (smooth, concave): DDPG-WCE with R=10, N=256, M=32 (T = 0.2, sigma^2 =
    0.09) from a start within 0.5 of a* per coordinate (an actor's guess) lands within 1e-2 of
    a* in every coordinate, for 16 states at once. (From much farther away CE-type searches
    converge prematurely: the elite variance shrinks geometrically while the mean moves.)"""
    cfg = SearchConfig(iterations=10, population=256, elites=32)
    rng = np.random.default_rng(d)
    opt = rng.uniform(-0.8, 0.8, (16, d)).astype(np.float32)
    init = np.clip(opt + rng.uniform(-0.5, 0.5, (16, d)), -1, 1).astype(np.float32)
    q = lambda o, a: -jnp.sum((a - o) ** 2, axis=-1)
    a, qv = jax.jit(lambda o, m, k: S.search_batch(q, o, m, k, cfg))(opt, init,
                                                                     jax.random.key(0))
    assert a.shape == (16, d) and qv.shape == (16,)
    assert np.max(np.abs(np.asarray(a) - opt)) < 1e-2
    np.testing.assert_allclose(np.asarray(qv), -np.sum((np.asarray(a) - opt) ** 2, -1),
                               rtol=1e-5, atol=1e-7)


def test_search_batch_rows_equal_single_searches():
    cfg = S.PRESETS["DDPG-WCE"]
    c, h, w = bimodal_params(3)
    shifts = np.array([[0.0, 0, 0], [0.3, -0.2, 0.1], [-0.4, 0.4, 0.0]], np.float32)
    init = np.array([[0.1, 0.2, 0.3], [-0.5, 0.0, 0.5], [0.9, -0.9, 0.0]], np.float32)
    key = jax.random.key(7)
    qb = lambda s, a: bumps(a, c + s, h, w)
    a, q = jax.jit(lambda s, m, k: S.search_batch(qb, s, m, k, cfg))(shifts, init, key)
    keys = jax.random.split(key, 3)
    for b in range(3):
        a1, q1 = jitted_search(cfg)(c + shifts[b], h, w, init[b], keys[b])
        np.testing.assert_allclose(np.asarray(a[b]), np.asarray(a1), atol=1e-6)
        np.testing.assert_allclose(float(q[b]), float(q1), atol=1e-6)


RECORD_BEST = [S.PRESETS["DDPG-WCE"], S.PRESETS["w/o actor_init"],
               S.PRESETS["w/o weighted_statistic"]]


@settings(max_examples=15, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), which=st.integers(0, len(RECORD_BEST) - 1),
       data=st.data())
def test_record_best_never_below_initial_mean(seed, which, data):
    """Random Q (2 bumps of random sign, height, width, centre in d = 3) and random start: the
    returned Q is the critic's value of the returned action and never below Q of the start."""
    cfg = RECORD_BEST[which]
    rng = np.random.default_rng(seed)
    c = rng.uniform(-1.2, 1.2, (2, 3)).astype(np.float32)
    h = rng.uniform(-1, 1, 2).astype(np.float32)
    w = rng.uniform(0.01, 1.0, 2).astype(np.float32)
    init = np.asarray(data.draw(st.lists(st.floats(-1, 1, width=32), min_size=3, max_size=3)),
                      np.float32)
    tr = jitted_search(cfg, record=True)(c, h, w, init, jax.random.key(seed))
    start = np.asarray(tr["init_mean"])
    np.testing.assert_array_equal(start, init if cfg.actor_init else np.zeros(3))
    q_start = float(bumps(jnp.asarray(start[None]), c, h, w)[0])
    q_ret = float(tr["action_q"])
    assert q_ret >= q_start
    np.testing.assert_allclose(q_ret, float(bumps(tr["action"][None], c, h, w)[0]), atol=1e-6)
    assert np.all(np.abs(np.asarray(tr["candidates"])) <= 1.0)  # samples clipped to the box


def test_record_best_false_returns_honest_q_of_last_mean():
    cfg = S.PRESETS["w/o record_best"]
    c, h, w = bimodal_params(3)
    tr = jitted_search(cfg, record=True)(c, h, w, np.zeros(3, np.float32), jax.random.key(1))
    np.testing.assert_array_equal(np.asarray(tr["action"]), np.asarray(tr["mean"][-1]))
    np.testing.assert_allclose(float(tr["action_q"]),
                               float(bumps(tr["action"][None], c, h, w)[0]), rtol=1e-6)


def test_weights_sum_to_one_and_are_stable():
    cfg = SearchConfig(temperature=0.2)
    for qe in ([1e4, 9e3, -1e4, 0.0, 3.0, 5.0], [1e-3, 1e-5, 1e-4, 2e-3, 0.0, 0.99],
               [-np.inf, 1.0, 2.0, 3.0, 4.0, 5.0], [-np.inf] * 6):
        w = np.asarray(S.elite_weights(jnp.asarray(qe, jnp.float32), cfg))
        assert np.all(np.isfinite(w)) and np.all(w >= 0)
        np.testing.assert_allclose(w.sum(), 1.0, rtol=1e-6)
    w = np.asarray(S.elite_weights(jnp.asarray([1.0, 0.0, 0.0]), cfg))  # exp(Q / T) ratios
    np.testing.assert_allclose(w[0] / w[1], np.exp(1 / 0.2), rtol=1e-5)
    w = np.asarray(S.elite_weights(jnp.asarray([5.0, 0.0]), dataclasses.replace(
        cfg, weighted=False)))
    np.testing.assert_array_equal(w, [0.5, 0.5])
    c, hh, ww = bimodal_params(3)
    tr = jitted_search(S.PRESETS["DDPG-WCE"], record=True)(c, hh, ww, np.zeros(3, np.float32),
                                                           jax.random.key(2))
    np.testing.assert_allclose(np.asarray(tr["weights"]).sum(-1), np.ones(3), rtol=1e-6)
    assert tr["weights"].shape == (3, 6)


def test_large_temperature_gives_ce():
    """T -> inf makes WCE's weights equal: same key (same samples) -> CE's result."""
    c, h, w = bimodal_params(3)
    init = np.array([0.1, -0.2, 0.3], np.float32)
    ce = S.PRESETS["DDPG-CE"]
    wce = dataclasses.replace(ce, weighted=True, temperature=1e7)
    for seed in (0, 1, 2):
        key = jax.random.key(seed)
        t_ce = jitted_search(ce, record=True)(c, h, w, init, key)
        t_w = jitted_search(wce, record=True)(c, h, w, init, key)
        np.testing.assert_array_equal(np.asarray(t_ce["elite_idx"]),
                                      np.asarray(t_w["elite_idx"]))
        np.testing.assert_allclose(np.asarray(t_w["action"]), np.asarray(t_ce["action"]),
                                   atol=1e-5)
    # ...while the paper's T = 0.2 does change the result (DDPG-CE + weights = w/o record_best).
    t_02 = jitted_search(S.PRESETS["w/o record_best"], record=True)(c, h, w, init, key)
    assert np.max(np.abs(np.asarray(t_02["mean"][0]) - np.asarray(t_ce["mean"][0]))) > 1e-3


def test_variance_floor():
    """All candidates clipped onto one corner: the variance stays at var_floor, not 0."""
    cfg = SearchConfig(init_var=0.09, var_floor=1e-4, iterations=2)
    q = lambda a: jnp.sum(a, axis=-1)
    tr = jax.jit(lambda m, k: S.search_trace(q, m, k, cfg))(jnp.ones(2) * 5.0, jax.random.key(0))
    # mean starts clipped at (1, 1); elites are samples clipped to (1, 1) or close to it.
    np.testing.assert_array_equal(np.asarray(tr["init_mean"]), [1.0, 1.0])
    assert np.all(np.asarray(tr["var"]) >= 1e-4)


# ----------------------------------------------------------------------------- the critic

OBS = (16, 16, 4)


ENV16 = EnvConfig(camera=CameraConfig(image_size=16))


def _tiny(critic: str):
    cfg = NetworkConfig(channels=(4, 4), kernels=(3, 3), hidden=(16, 8), critic=critic,
                        crop_px=8, fmap_strides=(1, 2), patch_px=3)
    nets = make_networks(cfg, OBS, 3, env=ENV16)
    actor, critic = jax.jit(nets.init)(jax.random.key(0))
    obs = np.random.default_rng(1).integers(0, 256, (5, *OBS)).astype(np.uint8)
    init = jax.jit(nets.actor)(actor, obs)
    return nets, critic, obs, init


@pytest.fixture(scope="module")
def tiny():
    return _tiny("paper")


@pytest.fixture(scope="module", params=["paper", "glimpse", "fmap"])
def any_critic(request):
    return _tiny(request.param)


@pytest.mark.parametrize("dtype,atol", [("float32", 1e-6), ("bfloat16", 2e-3)])
def test_head_split_equals_head(any_critic, dtype, atol):
    """post(pre(h), a) == q_from_features(h, a) for every critic; bfloat16 compute differs by
    rounding only."""
    nets, critic, obs, _ = any_critic
    nets = make_networks(dataclasses.replace(nets.config, compute_dtype=dtype), OBS, 3,
                         env=ENV16)
    a = np.random.default_rng(2).uniform(-1, 1, (5, 3)).astype(np.float32)

    @jax.jit
    def both(critic, obs, a):
        h = nets.features(critic, obs)
        pre, post = S.head_split(nets, critic)
        return post(pre(h), a), nets.q_from_features(critic, h, a)

    split, full = both(critic, obs, a)
    assert split.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(split), np.asarray(full), rtol=0, atol=atol)


@pytest.mark.parametrize("name", ["DDPG-WCE", "w/o record_best"])
def test_network_path_equals_full_critic_per_sample(any_critic, name):
    """Trunk once per state + head per sample == the whole critic on every sample, for every
    critic (the glimpse critic's trunk is the image itself)."""
    nets, critic, obs, init = any_critic
    critic_fn = jax.jit(nets.critic)
    cfg = S.PRESETS[name]
    key = jax.random.key(4)
    a_n, q_n = S.search_critic_naive(nets, critic, obs, init, key, cfg, chunk=2)
    q_true = np.asarray(critic_fn(critic, obs, a_n))
    np.testing.assert_allclose(np.asarray(q_n), q_true, atol=1e-6)
    for factored in (True, False) if name == "DDPG-WCE" else (True,):
        a, q = S.search_critic(nets, critic, obs, init, key, cfg, factored=factored)
        assert a.shape == (5, 3) and q.shape == (5,)
        np.testing.assert_allclose(np.asarray(a), np.asarray(a_n), atol=1e-5)
        np.testing.assert_allclose(np.asarray(q), q_true, atol=1e-5)


def test_one_executable_per_batch(tiny):
    """Different keys, states and means of one batch shape: one trace, one XLA compile."""
    nets, critic, obs, init = tiny
    cfg = dataclasses.replace(S.PRESETS["DDPG-WCE"], population=17)  # a fresh cache entry
    inputs = [(np.roll(np.asarray(obs), i, axis=1), np.clip(np.asarray(init) + 0.1 * i, -1, 1),
               jax.random.key(10 + i)) for i in range(4)]
    nets.check_params(critic, "critic_params")  # the (cached) abstract validation, traced once
    before = S._search_critic_jit._cache_size()
    with count_compiles() as n:
        outs = []
        for o, m, k in inputs:
            outs.append(S.search_critic(nets, critic, o, m, k, cfg))
            jax.block_until_ready(outs[-1])
    assert n["compile"] == 1 and n["trace"] == 1, n
    assert n["names"] == ["jit(search_critic_unchecked)"]
    assert S._search_critic_jit._cache_size() == before + 1
    assert not np.allclose(np.asarray(outs[0][0]), np.asarray(outs[1][0]))


def test_invalid_settings_rejected_before_compile(tiny):
    nets, critic, obs, init = tiny
    obs, init = np.asarray(obs), np.asarray(init)
    key = jax.random.key(0)
    keys2 = np.asarray(jax.random.key_data(jax.random.split(key, 2)))
    z3, z23, z2x1, z4x1, z2x7 = (np.zeros(s, np.float32) for s in
                                 ((3,), (2, 3), (2, 1), (4, 1), (2, 7)))
    q = lambda a: -jnp.sum(a**2, -1)
    bad_cfgs = {
        "elites": SearchConfig(population=8, elites=10),
        "temperature": SearchConfig(temperature=0.0),
        "init_var": SearchConfig(init_var=0.0),
        "iterations": SearchConfig(iterations=0),
        "population": SearchConfig(population=0),
        "var_floor": SearchConfig(var_floor=-1.0),
    }
    bad_cfgs_more = [("temperature", SearchConfig(temperature=-1.0)),
                     ("temperature", SearchConfig(temperature=float("nan"))),
                     ("init_var", SearchConfig(init_var=-0.1)),
                     ("iterations", SearchConfig(iterations=2.5)),
                     ("weighted", SearchConfig(weighted=1))]
    with count_compiles() as n:
        for field, cfg in [*bad_cfgs.items(), *bad_cfgs_more]:
            with pytest.raises(ConfigError, match=field):
                cfg.validate()
            with pytest.raises(ConfigError, match=field):
                S.search(q, z3, key, cfg)
            with pytest.raises(ConfigError, match=field):
                S.search_batch(lambda c, a: q(a), z2x1, z23, key, cfg)
            with pytest.raises(ConfigError, match=field):
                S.search_critic(nets, critic, obs, init, key, cfg)
            with pytest.raises(ConfigError, match=field):
                S.search_critic_naive(nets, critic, obs, init, key, cfg)
        cfg = SearchConfig()
        shape_errors = [
            ("init_mean", lambda: S.search(q, z23, key, cfg)),
            ("init_mean", lambda: S.search(q, np.zeros(0), key, cfg)),
            ("q_fn", lambda: S.search(lambda a: a, z3, key, cfg)),  # [K, d]
            ("q_fn", lambda: S.search(lambda a: jnp.sum(a), z3, key, cfg)),  # []
            ("q_fn", lambda: S.search(lambda a: (a[:, 0] > 0), z3, key, cfg)),  # bool
            ("q_fn", lambda: S.search(lambda a: q(a)[:-1], z3, key, cfg)),  # [K-1]
            ("q_fn", lambda: S.search(3.0, z3, key, cfg)),
            ("key", lambda: S.search(q, z3, keys2, cfg)),
            ("key", lambda: S.search(q, z3, np.zeros(3, np.uint32), cfg)),
            ("config", lambda: S.search(q, z3, key, {"iterations": 3})),
            ("init_mean", lambda: S.search_batch(lambda c, a: q(a), z2x1,
                                                 z3, key, cfg)),
            ("ctx", lambda: S.search_batch(lambda c, a: q(a), z4x1,
                                           z23, key, cfg)),
            ("q_fn", lambda: S.search_batch(lambda c, a: jnp.outer(q(a), c), z2x7,
                                            z23, key, cfg)),
            ("obs", lambda: S.search_critic(nets, critic, obs[:4], init, key, cfg)),
            ("obs", lambda: S.search_critic(nets, critic, obs[..., :3], init, key, cfg)),
            ("obs", lambda: S.search_critic(nets, critic, obs[0], init[0:1], key, cfg)),
            ("init_mean", lambda: S.search_critic(nets, critic, obs, init[:, :2], key, cfg)),
            ("init_mean", lambda: S.search_critic(nets, critic, obs, init[0], key, cfg)),
            ("networks", lambda: S.search_critic(None, critic, obs, init, key, cfg)),
            ("critic_params", lambda: S.search_critic(nets, {"head": {}}, obs, init, key, cfg)),
            ("chunk", lambda: S.search_critic_naive(nets, critic, obs, init, key, cfg, chunk=0)),
            ("obs", lambda: S.search_critic_naive(nets, critic, obs[:4], init, key, cfg)),
        ]
        for field, call in shape_errors:
            with pytest.raises(ValueError, match=field):
                call()
    assert n["compile"] == 0, n
