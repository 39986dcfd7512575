"""jaxrail.design.sobol_indices and dgsm against closed forms (Ishigami, Sobol' G-function,
linear functions), the population against a Python loop, failed rows flagged and left out,
and (if SALib is installed, test extra) SALib's Sobol' analysis on SALib's own sample."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import qmc

from jaxrail.design import DesignSpace, Parameter, dgsm, saltelli_design, sobol_indices

A_ISH, B_ISH = 7.0, 0.1
G_A = np.array([0.0, 1.0, 4.5, 9.0, 99.0, 99.0])


def _space(d, low=0.0, high=1.0):
    return DesignSpace([Parameter(f"x{i + 1}", (lambda m, i=i: m[i]), low, high) for i in range(d)])


ISH_SPACE = _space(3, -np.pi, np.pi)


def _ishigami(u):
    x = ISH_SPACE.values(u)
    return jnp.sin(x[0]) + A_ISH * jnp.sin(x[1]) ** 2 + B_ISH * x[2] ** 4 * jnp.sin(x[0])


def _ishigami_exact(a=A_ISH, b=B_ISH):
    """Ishigami & Homma (1990): Sᵢ, Sᵢᵀ, D on [−π, π]³, and νᵢ = E[(∂f/∂uᵢ)²] (u = (x + π)/2π):
    ∂f/∂x₁ = cos x₁ (1 + b x₃⁴), ∂f/∂x₂ = a sin 2x₂, ∂f/∂x₃ = 4b x₃³ sin x₁ with E x⁴ = π⁴/5,
    E x⁶ = π⁶/7, E x⁸ = π⁸/9."""
    v1 = 0.5 * (1.0 + b * np.pi ** 4 / 5.0) ** 2
    v2 = a ** 2 / 8.0
    v13 = b ** 2 * np.pi ** 8 * (1.0 / 18.0 - 1.0 / 50.0)
    v = v1 + v2 + v13
    nu_x = np.array([0.5 * (1 + 2 * b * np.pi ** 4 / 5 + b ** 2 * np.pi ** 8 / 9), a ** 2 / 2,
                     8 * b ** 2 * np.pi ** 6 / 7])
    return np.array([v1, v2, 0.0]) / v, np.array([v1 + v13, v2, v13]) / v, v, nu_x * (2 * np.pi) ** 2


def _g_function(u):
    return jnp.prod((jnp.abs(4.0 * u - 2.0) + G_A) / (1.0 + G_A))


def _g_exact(a=G_A):
    """Sobol' G-function: Vᵢ = 1/(3(1 + aᵢ)²), D = Π(1 + Vᵢ) − 1, Sᵢ = Vᵢ/D,
    Sᵢᵀ = Vᵢ Π_{j≠i}(1 + Vⱼ)/D, νᵢ = 16/(1 + aᵢ)² Π_{j≠i}(1 + Vⱼ) (E gⱼ² = 1 + Vⱼ)."""
    vi = 1.0 / (3.0 * (1.0 + a) ** 2)
    D = np.prod(1.0 + vi) - 1.0
    rest = np.prod(1.0 + vi) / (1.0 + vi)
    return vi / D, vi * rest / D, D, 16.0 / (1.0 + a) ** 2 * rest


def _sobol_sequence(n, d, rng):
    return qmc.Sobol(d, scramble=True, rng=rng).random(n)


def test_ishigami_random_sample_within_the_bootstrap_intervals():
    s, st, v, _ = _ishigami_exact()
    res = sobol_indices(_ishigami, ISH_SPACE, 8192, key=jax.random.key(1), sampling="lhs", confidence=0.99)
    assert res.evaluations == 8192 * 5 and res.first_order.shape == (3,) and not res.failed.any()
    for est, ci, exact in ((res.first_order, res.first_order_ci, s), (res.total, res.total_ci, st)):
        assert np.all((ci[0] <= exact) & (exact <= ci[1])), (est, ci, exact)
        assert np.all(ci[1] - ci[0] < 0.09)                  # half-widths ≈ 0.03 at N = 8192
        np.testing.assert_allclose(est, exact, atol=0.02)    # measured ≤ 6e-3
    assert float(res.variance) == pytest.approx(v, rel=0.03)
    text = repr(res)
    assert "S_Ti [99%]" in text and "x3" in text and "0 failed" in text


def test_ishigami_and_g_function_on_a_scrambled_sobol_sequence():
    s, st, _, _ = _ishigami_exact()
    res = sobol_indices(_ishigami, ISH_SPACE, 8192, sample=_sobol_sequence(8192, 6, 3))
    assert res.sampling == "given"
    np.testing.assert_allclose(res.first_order, s, atol=5e-3)     # measured ≤ 1e-3
    np.testing.assert_allclose(res.total, st, atol=5e-3)
    s, st, _, _ = _g_exact()
    res = sobol_indices(_g_function, _space(6), 4096, sample=_sobol_sequence(4096, 12, 5))
    np.testing.assert_allclose(res.first_order, s, atol=1e-2)
    np.testing.assert_allclose(res.total, st, atol=1e-2)
    assert np.all((res.total_ci[0] <= st + 1e-2) & (st - 1e-2 <= res.total_ci[1]))


def test_population_equals_a_python_loop_and_the_textbook_estimators():
    d, n = 3, 16
    q = np.asarray(jax.random.uniform(jax.random.key(4), (n, 2 * d)))
    res = sobol_indices(_ishigami, ISH_SPACE, n, sample=q)
    U = np.asarray(saltelli_design(q[:, :d], q[:, d:]))
    assert U.shape == (n * (d + 2), d)
    np.testing.assert_array_equal(U[2 * n + n:3 * n + n, 1], q[:, d + 1])      # A_B⁽²⁾ column 2 from B
    one = jax.jit(_ishigami)
    y = np.array([float(one(jnp.asarray(r))) for r in U]).reshape(d + 2, n)
    ya, yb, yab = y[0], y[1], y[2:]
    var = np.var(np.r_[ya, yb])
    ybc = yb - np.mean(y)                                  # centred on the mean of all designs (as SALib)
    np.testing.assert_allclose(res.first_order, np.mean(ybc * (yab - ya), axis=1) / var, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(res.total, 0.5 * np.mean((ya - yab) ** 2, axis=1) / var, rtol=1e-12)
    g = dgsm(_ishigami, ISH_SPACE, n, sample=q[:, :d])
    grad = jax.jit(jax.grad(_ishigami))
    grads = np.stack([np.asarray(grad(jnp.asarray(r))) for r in q[:, :d]])
    np.testing.assert_allclose(g.nu, np.mean(grads ** 2, axis=0), rtol=1e-12)
    np.testing.assert_allclose(g.mean_abs, np.mean(np.abs(grads), axis=0), rtol=1e-12)
    gf = dgsm(_ishigami, ISH_SPACE, n, sample=q[:, :d], mode="forward")
    np.testing.assert_allclose(gf.nu, g.nu, rtol=1e-12)


def test_failed_rows_are_flagged_and_left_out():
    """NaN where u₀ > 0.9: those rows are flagged, the indices equal the estimators on the
    other rows (never NaN), and DGSM leaves the same designs out."""
    def fn(u):
        return jnp.where(u[0] > 0.9, jnp.nan, _ishigami(u))

    d, n = 3, 256
    q = np.asarray(jax.random.uniform(jax.random.key(5), (n, 2 * d)))
    res = sobol_indices(fn, ISH_SPACE, n, sample=q)
    U = np.asarray(saltelli_design(q[:, :d], q[:, d:])).reshape(d + 2, n, d)
    bad = np.any(U[..., 0] > 0.9, axis=0)
    np.testing.assert_array_equal(res.failed, bad)
    assert 0 < bad.sum() < n and int(res.n_valid) == n - bad.sum()
    ok = ~bad
    y = np.asarray(jax.vmap(_ishigami)(jnp.asarray(U.reshape(-1, d)))).reshape(d + 2, n)[:, ok]
    var = np.var(np.r_[y[0], y[1]])
    yb = y[1] - np.mean(y)
    np.testing.assert_allclose(res.first_order, np.mean(yb * (y[2:] - y[0]), axis=1) / var, rtol=1e-10)
    assert np.all(np.isfinite(res.total)) and np.all(np.isfinite(res.first_order_ci))
    assert f"{bad.sum()} failed rows left out" in repr(res)
    g = dgsm(fn, ISH_SPACE, n, sample=q[:, :d])
    np.testing.assert_array_equal(g.failed, q[:, 0] > 0.9)
    assert np.all(np.isfinite(g.nu))


def test_dgsm_against_closed_forms_and_the_bound_on_the_total_index():
    _, st, v, nu = _ishigami_exact()
    g = dgsm(_ishigami, ISH_SPACE, 8192, sample=_sobol_sequence(8192, 3, 7))
    np.testing.assert_allclose(g.nu, nu, rtol=0.01)                # measured ≤ 1e-4
    assert float(g.variance) == pytest.approx(v, rel=0.01)
    assert np.all(g.total_bound >= st)
    _, st, D, nu = _g_exact()
    g = dgsm(_g_function, _space(6), 4096, sample=_sobol_sequence(4096, 6, 8))
    np.testing.assert_allclose(g.nu, nu, rtol=0.01)
    assert np.all(g.total_bound >= st)
    assert "S_Ti bound" in repr(g)


def test_linear_functions_uniform_and_normal_inputs_vector_outputs():
    """f = Σ cᵢ uᵢ (two outputs, c and c'): νᵢ = cᵢ² exactly; uniform: Sᵢ = Sᵢᵀ = cᵢ²/Σc², the
    bound = 12/π² Sᵢᵀ; normal inputs u ~ N(1/2, σ²): the bound σ² νᵢ / D equals Sᵢᵀ (the
    Poincaré inequality is tight for a linear function)."""
    c = jnp.array([[1.0, 2.0, 0.5, 0.0], [0.0, 1.0, 0.0, 3.0]])
    fn = lambda u: c @ u                                                       # noqa: E731
    sp = _space(4)
    share = np.asarray((c ** 2 / jnp.sum(c ** 2, axis=1, keepdims=True)).T)   # (d, M)
    g = dgsm(fn, sp, 4096, key=jax.random.key(2), sampling="lhs")
    assert g.nu.shape == (4, 2) and g.variance.shape == (2,) and "nu=" in repr(g)
    np.testing.assert_allclose(g.nu, np.asarray(c.T) ** 2, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(g.total_bound, 12.0 / np.pi ** 2 * share, rtol=0.02)
    res = sobol_indices(fn, sp, 4096, key=jax.random.key(3))
    assert res.first_order.shape == (4, 2) and res.first_order_ci.shape == (2, 4, 2) and res.variance.shape == (2,)
    assert "first_order=" in repr(res)
    np.testing.assert_allclose(res.total, share, atol=0.03)
    np.testing.assert_allclose(res.first_order, share, atol=0.03)
    assert np.all(res.total[share == 0] == 0.0)                               # an input the output ignores
    assert np.all(g.total_bound >= res.total - 0.02)
    sig = 0.1
    g = dgsm(fn, sp, 4096, key=jax.random.key(2), distribution="normal", sigma=sig)
    np.testing.assert_allclose(g.total_bound, share, atol=0.03)


def test_argument_checks():
    fn = lambda u: u[0] + 2.0 * u[1]                                           # noqa: E731
    with pytest.raises(ValueError, match="n must be >= 2"):
        sobol_indices(fn, _space(2), 1)
    with pytest.raises(ValueError, match="sample must have shape"):
        sobol_indices(fn, _space(2), 8, sample=np.zeros((8, 2)))
    with pytest.raises(ValueError, match="probabilities"):
        dgsm(fn, _space(2), 8, sample=np.full((8, 2), 2.0))
    with pytest.raises(ValueError, match="distribution"):
        dgsm(fn, _space(2), 8, distribution="beta")
    with pytest.raises(ValueError, match="mode"):
        dgsm(fn, _space(2), 8, mode="central")
    with pytest.raises(ValueError, match="sampling"):
        sobol_indices(fn, _space(2), 8, sampling="halton")


def test_against_salib_on_its_own_sample():
    """SALib's Saltelli sample and `sobol.analyze` (the same two estimators) on the Ishigami
    function: the indices agree to rounding, and both contain the closed forms in their
    intervals."""
    salib_sample = pytest.importorskip("SALib.sample.sobol")
    salib_analyze = pytest.importorskip("SALib.analyze.sobol")
    d, n = 3, 4096
    problem = {"num_vars": d, "names": ["x1", "x2", "x3"], "bounds": [[-np.pi, np.pi]] * d}
    X = salib_sample.sample(problem, n, calc_second_order=False, scramble=True, seed=11)  # rows j: A, A_B⁽¹⁾…, B
    u = (X + np.pi) / (2 * np.pi)
    y = np.asarray(jax.vmap(_ishigami)(jnp.asarray(u)))
    si = salib_analyze.analyze(problem, y, calc_second_order=False, num_resamples=200, seed=12)
    blocks = u.reshape(n, d + 2, d)
    res = sobol_indices(_ishigami, ISH_SPACE, n, sample=np.c_[blocks[:, 0], blocks[:, -1]])
    np.testing.assert_allclose(res.first_order, si["S1"], atol=1e-10)
    np.testing.assert_allclose(res.total, si["ST"], atol=1e-10)
    s, st, _, _ = _ishigami_exact()
    assert np.all(np.abs(si["S1"] - s) <= si["S1_conf"]) and np.all(np.abs(si["ST"] - st) <= si["ST_conf"])
    # the interval widths agree (SALib: 1.96 × bootstrap standard deviation; here percentiles)
    np.testing.assert_allclose((res.total_ci[1] - res.total_ci[0]) / 2, si["ST_conf"], rtol=0.5)


def test_resumable_through_the_population_checkpoint(tmp_path):
    """``checkpoint=`` stores the chunks of the Saltelli population; a second call loads them
    (no chunk is written again) and gives the same indices."""
    kw = dict(key=jax.random.key(6), n_bootstrap=20, chunk_size=64, checkpoint=tmp_path / "sobol")
    a = sobol_indices(_ishigami, ISH_SPACE, 64, **kw)
    chunks = sorted((tmp_path / "sobol").glob("chunk_*.npz"))
    assert len(chunks) == 5                                                  # 64 (d + 2) / 64
    stamps = [c.stat().st_mtime_ns for c in chunks]
    b = sobol_indices(_ishigami, ISH_SPACE, 64, **kw)
    assert [c.stat().st_mtime_ns for c in chunks] == stamps
    np.testing.assert_array_equal(a.first_order, b.first_order)
    np.testing.assert_array_equal(a.total_ci, b.total_ci)
