"""jaxrail.design.rbf_hdmr against analytic Sobol indices (Ishigami; an additive function),
held-out predictions, a Python loop for vmap over bootstrap weights and the dropped-sample
fit for failed designs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrail.design import latin_hypercube, rbf_hdmr


def _ishigami(u, a=7.0, b=0.1):
    x = jnp.pi * (2.0 * u - 1.0)
    return jnp.sin(x[:, 0]) + a * jnp.sin(x[:, 1]) ** 2 + b * x[:, 2] ** 4 * jnp.sin(x[:, 0])


def _ishigami_exact(a=7.0, b=0.1):
    """Ishigami & Homma (1990); Sobol' & Levitan (1999): partial variances on [−π, π]³."""
    v1 = 0.5 * (1.0 + b * np.pi ** 4 / 5.0) ** 2
    v2 = a ** 2 / 8.0
    v13 = b ** 2 * np.pi ** 8 * (1.0 / 18.0 - 1.0 / 50.0)
    v = v1 + v2 + v13
    return np.array([v1, v2, 0.0]) / v, v13 / v, v


def test_ishigami_indices_mean_and_variance():
    u = latin_hypercube(jax.random.key(0), 500, 3)
    res = rbf_hdmr(u, _ishigami(u), centres=10, pair_centres=6)
    s1, s13, v = _ishigami_exact()
    np.testing.assert_allclose(res.first_order, s1, atol=5e-3)
    assert float(res.second_order[0, 2]) == pytest.approx(s13, abs=5e-3)
    assert abs(float(res.second_order[0, 1])) < 2e-3 and abs(float(res.second_order[1, 2])) < 2e-3
    np.testing.assert_allclose(res.second_order, res.second_order.T)
    np.testing.assert_allclose(res.total, [s1[0] + s13, s1[1], s13], atol=5e-3)
    assert float(res.mean) == pytest.approx(3.5, abs=0.02)                 # a/2
    assert float(res.variance) == pytest.approx(v, rel=5e-3)
    assert float(res.q2) > 0.999 and float(res.r2) >= float(res.q2)
    # the surrogate predicts fresh points
    ut = latin_hypercube(jax.random.key(7), 1000, 3)
    err = jax.vmap(res.surrogate)(ut) - _ishigami(ut)
    assert float(jnp.mean(err ** 2) / jnp.var(_ishigami(ut))) < 1e-3


def test_additive_model_matches_the_analytic_first_order_indices():
    """f = u₀ + 2u₁² + 0·u₂: Var u₀ = 1/12, Var 2u₁² = 4(1/5 − 1/9) = 16/45."""
    u = latin_hypercube(jax.random.key(1), 300, 3)
    y = u[:, 0] + 2.0 * u[:, 1] ** 2
    res = rbf_hdmr(u, y, order=1)
    v = np.array([1.0 / 12.0, 16.0 / 45.0, 0.0])
    np.testing.assert_allclose(res.first_order, v / v.sum(), atol=2e-3)   # measured 7e-4
    np.testing.assert_allclose(res.total, res.first_order)
    assert np.all(np.asarray(res.second_order) == 0.0)
    assert float(res.variance) == pytest.approx(v.sum(), rel=5e-3)
    # a chosen pair list: only (0, 1) modelled; the pure-additive output gives it no share
    res2 = rbf_hdmr(u, y, pairs=[(1, 0)])
    assert res2.surrogate.pairs == ((0, 1),)
    assert abs(float(res2.second_order[0, 1])) < 1e-3


def test_failed_samples_are_left_out_and_bootstrap_vmaps_like_a_loop():
    u = latin_hypercube(jax.random.key(2), 200, 3)
    y = _ishigami(u)
    y_failed = y.at[::7].set(jnp.nan)
    keep = np.ones(200, bool)
    keep[::7] = False
    a = rbf_hdmr(u, y_failed, centres=8, pair_centres=4)
    b = rbf_hdmr(u[keep], y[keep], centres=8, pair_centres=4)
    assert float(a.n_valid) == keep.sum()
    np.testing.assert_allclose(a.total, b.total, atol=1e-8)
    np.testing.assert_allclose(a.q2, b.q2, atol=1e-8)
    W = jax.random.multinomial(jax.random.key(3), 200, jnp.full(200, 1 / 200), shape=(3, 200)).astype(float)
    batched = jax.vmap(lambda w: rbf_hdmr(u, y, weights=w, centres=8, pair_centres=4).total)(W)
    looped = np.stack([np.asarray(rbf_hdmr(u, y, weights=w, centres=8, pair_centres=4).total) for w in W])
    np.testing.assert_allclose(batched, looped, rtol=1e-7, atol=1e-10)
    # a constant output has no indices
    c = rbf_hdmr(u, jnp.ones(200), order=1)
    assert np.all(np.isnan(np.asarray(c.first_order)))


def test_rbf_hdmr_errors_name_the_argument():
    u = jnp.zeros((10, 2))
    with pytest.raises(ValueError, match="y must be"):
        rbf_hdmr(u, jnp.zeros((10, 2)))
    with pytest.raises(ValueError, match="order"):
        rbf_hdmr(u, jnp.zeros(10), order=3)
    with pytest.raises(ValueError, match="pairs"):
        rbf_hdmr(u, jnp.zeros(10), pairs=[(0, 0)])
    with pytest.raises(ValueError, match="weights"):
        rbf_hdmr(u, jnp.zeros(10), weights=jnp.ones(3))
