"""jaxrail.design gradient optimisation against analytic minimisers (Rosenbrock, an active
bound), a Python loop for vmap over starts, a failing member, and the analytic non-convex
Pareto front of Fonseca & Fleming's problem."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxrail.design import OPT_CONVERGED, OPT_NONFINITE, minimize, pareto_front, simplex_weights


def _rosen(u):                    # x = 4u − 2 ∈ [−2, 2]²; minimum at x = (1, 1), u = (0.75, 0.75)
    x = 4.0 * u - 2.0
    return (1.0 - x[0]) ** 2 + 100.0 * (x[1] - x[0] ** 2) ** 2


def test_minimize_many_starts_equals_a_loop_and_finds_the_minimum():
    u0 = jax.random.uniform(jax.random.key(0), (4, 2), minval=0.1, maxval=0.9)
    res = minimize(_rosen, u0, optimizer=optax.lbfgs(), steps=200, gtol=1e-10)
    np.testing.assert_allclose(res.u, 0.75, atol=1e-7)
    assert np.all(np.asarray(res.status) == OPT_CONVERGED) and np.all(np.asarray(res.loss) < 1e-12)
    for i in range(4):
        one = minimize(_rosen, u0[i], optimizer=optax.lbfgs(), steps=200, gtol=1e-10)
        np.testing.assert_allclose(one.u, res.u[i], rtol=1e-10, atol=1e-12)
        assert int(one.steps) == int(res.steps[i])
    # reverse-mode gradients give the same iterates as the forward mode "auto" picks at d = 2
    rev = minimize(_rosen, u0, optimizer=optax.lbfgs(), steps=200, gtol=1e-10, mode="reverse")
    np.testing.assert_allclose(rev.u, res.u, rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="mode"):
        minimize(_rosen, u0, mode="sideways")
    # minimize is itself jit-able (the unit-cube check is skipped for traced starts)
    jitted = jax.jit(lambda u: minimize(_rosen, u, optimizer=optax.lbfgs(), steps=200, gtol=1e-10).u)(u0)
    np.testing.assert_allclose(jitted, res.u, rtol=1e-9, atol=1e-12)
    # the default (Adam, cosine-decaying step) reaches it too, more slowly
    res = minimize(_rosen, jnp.array([0.2, 0.8]), steps=3000, gtol=1e-8)
    np.testing.assert_allclose(res.u, 0.75, atol=1e-5)
    assert np.all(np.diff(np.asarray(res.history)) <= 0.0)           # best-so-far loss


def test_minimize_stops_on_an_active_bound_and_flags_a_failing_member():
    res = minimize(lambda u: jnp.sum((u - jnp.array([1.5, 0.3])) ** 2), jnp.array([0.1, 0.9]))
    np.testing.assert_allclose(res.u, [1.0, 0.3], atol=1e-6)
    assert int(res.status) == OPT_CONVERGED and float(res.gradient_norm) < 1e-6

    def loss(u):                  # fails (NaN) for u₀ > 0.6: the member starting there is rolled back
        return jnp.where(u[0] > 0.6, jnp.nan, jnp.sum((u - 0.4) ** 2))

    res = minimize(loss, jnp.array([[0.2, 0.2], [0.8, 0.2], [0.5, 0.9]]), steps=1000)
    st = np.asarray(res.status)
    assert st[1] == OPT_NONFINITE and np.all(np.asarray(res.u[1]) == [0.8, 0.2])
    assert st[0] == OPT_CONVERGED and st[2] == OPT_CONVERGED
    np.testing.assert_allclose(np.asarray(res.u)[[0, 2]], 0.4, atol=1e-6)


def test_pareto_front_reaches_the_non_convex_fonseca_fleming_front():
    """FON (Fonseca & Fleming 1995), n = 3, x ∈ [−4, 4]ⁿ: the Pareto set is xᵢ = s/√n,
    s ∈ [−1, 1], so f₁ = 1 − exp(−(s − 1)²), f₂ = 1 − exp(−(s + 1)²) — a non-convex front
    that weighted sums cannot reach inside."""
    n = 3

    def fon(u):
        x = 8.0 * u - 4.0
        c = 1.0 / np.sqrt(n)
        return jnp.stack([1.0 - jnp.exp(-jnp.sum((x - c) ** 2)), 1.0 - jnp.exp(-jnp.sum((x + c) ** 2))])

    W = simplex_weights(11)
    u0 = jax.random.uniform(jax.random.key(0), (11, n), minval=0.4, maxval=0.6)
    pf = pareto_front(fon, u0, W, steps=500)
    F = np.asarray(pf.objectives)
    assert np.all(np.asarray(pf.optimization.status) == OPT_CONVERGED)
    s = 1.0 - np.sqrt(-np.log(1.0 - F[:, 0]))
    np.testing.assert_allclose(F[:, 1], 1.0 - np.exp(-(s + 1.0) ** 2), atol=1e-8)
    x = 8.0 * np.asarray(pf.u) - 4.0
    np.testing.assert_allclose(x, x[:, :1] * np.ones((1, n)), atol=1e-5)     # on the Pareto set
    assert F[:, 0].min() < 1e-6 and F[:, 1].min() < 1e-6                     # both ends
    assert np.max(np.diff(np.sort(F[:, 0]))) < 0.2                           # spread along it
    # the middle weight gives the symmetric point s = 0, f1 = f2 = 1 − e⁻¹
    np.testing.assert_allclose(F[5], 1.0 - np.exp(-1.0), atol=1e-7)


def test_simplex_weights_and_errors():
    W3 = simplex_weights(15, 3)
    assert W3.shape == (15, 3) and np.allclose(W3.sum(1), 1.0) and W3.min() >= 0
    np.testing.assert_allclose(simplex_weights(3), [[0, 1], [0.5, 0.5], [1, 0]])
    with pytest.raises(ValueError, match="unit cube"):
        minimize(_rosen, jnp.array([1.5, 0.5]))
    with pytest.raises(ValueError, match="steps"):
        minimize(_rosen, jnp.array([0.5, 0.5]), steps=0)
    with pytest.raises(ValueError, match="weights"):
        pareto_front(lambda u: jnp.stack([u[0], -u[0]]), jnp.array([0.5]), -jnp.ones((2, 2)))
