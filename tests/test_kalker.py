"""Kalker coefficients: table points, nu schemes (REFERENCES.md §3.1), smoothness, asymptotes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrail  # noqa: F401
from jaxrail.contact.kalker import KALKER_TABLE, creep_coefficients, kalker_coefficients

A_OVER_B = np.concatenate([np.arange(1, 11) / 10.0, 10.0 / np.arange(9, 0, -1)])

NU03_LOW = np.array([  # a/b = 0.1 .. 1.0 : C11, C22, C23, C33 (linear scheme, sourced)
    [3.618, 2.522, 0.5246, 8.964], [3.658, 2.636, 0.6442, 4.548], [3.712, 2.762, 0.7498, 3.112],
    [3.788, 2.900, 0.8538, 2.410], [3.862, 3.036, 0.9572, 1.988], [3.958, 3.174, 1.060, 1.716],
    [4.042, 3.320, 1.170, 1.520], [4.138, 3.458, 1.280, 1.380], [4.232, 3.596, 1.390, 1.270],
    [4.336, 3.732, 1.502, 1.184]])
NU03_HIGH = np.array([  # b/a = 0.9 .. 0.1
    [4.436, 3.880, 1.626, 1.100], [4.572, 4.070, 1.788, 1.0228], [4.748, 4.302, 1.996, 0.9424],
    [4.984, 4.608, 2.284, 0.8638], [5.302, 5.032, 2.688, 0.7852], [5.770, 5.646, 3.332, 0.7074],
    [6.540, 6.622, 4.458, 0.6284], [7.988, 8.470, 6.882, 0.5490], [11.94, 13.44, 15.28, 0.4664]])

kc = jax.jit(kalker_coefficients, static_argnames="scheme")


@pytest.mark.parametrize("scheme", ["contact", "linear"])
@pytest.mark.parametrize("col, nu", [(1, 0.25), (2, 0.5)])
def test_table_points_exact(scheme, col, nu):
    C = np.stack(kc(A_OVER_B, nu, scheme=scheme), -1)
    np.testing.assert_allclose(C, KALKER_TABLE[:, col::3], rtol=1e-13)


def test_nu_zero_column_contact_scheme():
    C = np.stack(kc(A_OVER_B, 0.0), -1)
    np.testing.assert_allclose(C, KALKER_TABLE[:, 0::3], rtol=1e-13)


def test_nu_schemes_at_0p3():
    # contact parabola in 1/C at a/b = 1, nu = 0.3 (derived/checked values)
    np.testing.assert_allclose(np.array(kc(1.0, 0.3)), [4.300, 3.7285, 1.5003, 1.1848], atol=6e-5)
    # linear scheme reproduces the sourced nu = 0.3 table at every row
    C = np.stack(kc(A_OVER_B, 0.3, scheme="linear"), -1)
    np.testing.assert_allclose(C, np.concatenate([NU03_LOW, NU03_HIGH]), rtol=6e-4)


def test_smooth_across_nodes_and_edges():
    """One-sided FD slopes agree at nodes (no kinks), also at the table edges (C1)."""
    f = jax.jit(lambda t: jnp.stack(kalker_coefficients(jnp.exp(t), 0.28)))
    df = jax.jit(jax.jacfwd(lambda t: jnp.stack(kalker_coefficients(jnp.exp(t), 0.28))))
    h = 1e-6
    for t0 in np.log(A_OVER_B):
        left = (f(t0) - f(t0 - h)) / h
        right = (f(t0 + h) - f(t0)) / h
        scale = np.abs(np.asarray(df(t0))) + 1e-3
        np.testing.assert_array_less(np.abs(left - right) / scale, 1e-4)
        np.testing.assert_allclose(df(t0), 0.5 * (left + right), rtol=1e-5, atol=1e-6)


def test_asymptotes_far_out():
    nu = 0.25
    c11, c22, c23, c33 = (float(v) for v in kc(1e-5, nu))
    g = 1e-5
    np.testing.assert_allclose(c11, np.pi**2 / (4 * (1 - nu)), rtol=1e-3)
    np.testing.assert_allclose(c22, np.pi**2 / 4, rtol=1e-3)
    np.testing.assert_allclose(c23, np.pi * np.sqrt(g) / (3 * (1 - nu)) * (1 + nu * (np.log(16 / g) - 5)), rtol=1e-3)
    np.testing.assert_allclose(c33, np.pi**2 / (16 * (1 - nu) * g), rtol=1e-3)
    lam = np.log(16 / g**2)
    c11h = float(kc(1 / g, nu)[0])
    np.testing.assert_allclose(c11h, 2 * np.pi / ((lam - 2 * nu) * g) * (1 + (3 - np.log(4)) / (lam - 2 * nu)), rtol=1e-3)


def test_gradient_and_vmap():
    f = jax.jit(lambda x: jnp.stack(kalker_coefficients(x[0], x[1])))
    J = jax.jit(jax.jacfwd(lambda x: jnp.stack(kalker_coefficients(x[0], x[1]))))
    for x0 in ([0.37, 0.28], [1.6, 0.3], [0.05, 0.27], [14.0, 0.3]):
        x0 = jnp.array(x0)
        for i in range(2):
            h = 1e-6 * float(x0[i])
            e = jnp.zeros(2).at[i].set(h)
            np.testing.assert_allclose(J(x0)[:, i], (f(x0 + e) - f(x0 - e)) / (2 * h), rtol=1e-5, atol=1e-9)
    g = np.geomspace(0.02, 50, 101)
    out = np.stack(jax.vmap(lambda x: jnp.stack(kalker_coefficients(x, 0.3)))(g))
    for i in range(0, 101, 10):
        np.testing.assert_allclose(out[i], f(jnp.array([g[i], 0.3])), rtol=1e-14)


def test_creep_coefficients_and_float32():
    a, b, G, nu = 6e-3, 4e-3, 8e10, 0.25
    f11, f22, f23, f33 = creep_coefficients(a, b, G, nu)
    C = kc(a / b, nu)
    np.testing.assert_allclose([f11, f22, f23, f33],
                               [G * a * b * C[0], G * a * b * C[1], G * (a * b) ** 1.5 * C[2], G * (a * b) ** 2 * C[3]],
                               rtol=1e-14)
    c32 = kalker_coefficients(jnp.float32(0.7), jnp.float32(0.3))
    assert c32[0].dtype == jnp.float32
    np.testing.assert_allclose(np.array(c32), np.array(kc(0.7, 0.3)), rtol=2e-6)


def test_errors():
    with pytest.raises(ValueError, match="a_over_b"):
        kalker_coefficients(-1.0, 0.3)
    with pytest.raises(ValueError, match="nu"):
        kalker_coefficients(1.0, 0.7)
    with pytest.raises(ValueError, match="scheme"):
        kalker_coefficients(1.0, 0.3, scheme="cubic")


@pytest.mark.parametrize("scheme", ["contact", "linear"])
def test_fast_path_matches_exact(scheme):
    """method='fast' (quintic Hermite table, default) vs the defining spline: < 1e-10 relative
    inside the table and beyond it (asymptotic continuation), concrete and traced nu."""
    g = np.concatenate([np.geomspace(1e-5, 1e5, 2001), np.geomspace(0.099, 10.1, 2001), A_OVER_B])
    exact = jax.jit(lambda gg, nn: jnp.stack(kalker_coefficients(gg, nn, scheme=scheme, method="exact")))
    traced = jax.jit(lambda gg, nn: jnp.stack(kalker_coefficients(gg, nn, scheme=scheme)))
    for nu in (0.0, 0.28, 0.5):
        ex = exact(g, nu)
        np.testing.assert_allclose(traced(g, nu), ex, rtol=1e-10)
        if nu != 0.0:  # concrete nu: the table pre-combined in nu
            np.testing.assert_allclose(np.stack(kalker_coefficients(g, nu, scheme=scheme)), ex, rtol=1e-10)
    # batches entirely inside the table skip the asymptotic branch (lax.cond); entirely
    # outside, only the asymptotes are used: both give the same numbers as the mixed batch
    for part in (g[(g >= 0.1) & (g <= 10.0)], g[(g < 0.1) | (g > 10.0)]):
        np.testing.assert_allclose(traced(part, 0.28), exact(part, 0.28), rtol=1e-10)
        # elementwise, so the gradient of the sum is the per-contact derivative (no vmap: the
        # cond stays a cond)
        d_fast = jax.grad(lambda x: kalker_coefficients(x, 0.28, scheme=scheme)[2].sum())(part)
        d_exact = jax.grad(lambda x: kalker_coefficients(x, 0.28, scheme=scheme, method="exact")[2].sum())(part)
        np.testing.assert_allclose(d_fast, d_exact, rtol=1e-6)
    # derivatives of the fast path: test_gradient_and_vmap (AD vs central differences) and
    # test_smooth_across_nodes_and_edges (no kinks) run on it, as it is the default


def test_fast_path_method_option():
    with pytest.raises(ValueError, match="method"):
        kalker_coefficients(1.0, 0.3, method="table")
    c32 = kalker_coefficients(jnp.float32(2.7), jnp.float32(0.28))
    assert c32[2].dtype == jnp.float32
    np.testing.assert_allclose(np.array(c32), np.array(kalker_coefficients(2.7, 0.28, method="exact")), rtol=2e-6)
    # per-contact nu (a concrete array) takes the traced-nu combination: same numbers
    nus, gs = np.array([0.28, 0.45]), np.array([1.7, 25.0])
    per = np.stack(kalker_coefficients(gs, nus))
    one = np.stack([np.stack(kalker_coefficients(g, n)) for g, n in zip(gs, nus)], -1)
    np.testing.assert_allclose(per, one, rtol=1e-13)
