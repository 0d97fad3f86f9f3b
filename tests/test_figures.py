"""The paper's figures: Fig. 2's toy (one CE and one WCE iteration on a step-shaped Q)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wce_mjx import figures


def test_fig2_toy():
    fake_elites = 0
    for seed in range(4):
        out = figures.fig2_toy(jax.random.key(seed))
        assert out["samples"].shape == (64, 2) and out["elites"].shape == (6, 2)
        np.testing.assert_array_equal(out["init_mean"], np.float32([0.3, 0.3]))
        np.testing.assert_array_equal(out["optimum"], np.float32([0.5, 0.5]))
        np.testing.assert_allclose(out["ce_mean"], out["elites"].mean(0), atol=1e-6)
        np.testing.assert_allclose(out["wce_weights"].sum(), 1.0, rtol=1e-6)
        # the elites are the top 6 of {mean} + samples
        allq = np.concatenate([np.asarray(figures.fig2_q(out["init_mean"]))[None], out["sample_q"]])
        assert np.min(out["elite_q"]) >= np.sort(allq)[-6]
        inside = np.linalg.norm(out["elites"] - out["optimum"], axis=1) <= out["radius"]
        if 0 < inside.sum() < 6:  # fake elites present: WCE's mean is nearer the optimum
            fake_elites += 1
            d_ce = np.linalg.norm(out["ce_mean"] - out["optimum"])
            d_wce = np.linalg.norm(out["wce_mean"] - out["optimum"])
            assert d_wce < d_ce
    assert fake_elites >= 1  # the comparison above ran (every seed here has fake elites)
    q = np.asarray(figures.fig2_q(jnp.array([[0.5, 0.5], [0.55, 0.5], [0.0, 0.0], [-0.9, 0.7]])))
    assert q[0] == pytest.approx(1.0) and 0.99 <= q[1] < 1.0
    assert np.all((q[2:] >= 1e-5) & (q[2:] <= 1e-3))
