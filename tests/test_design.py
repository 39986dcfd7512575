"""jaxrail.design: design spaces, NSGA-II and sensitivities against references (brute-force
Pareto ranks, hand-computed crowding distances, the analytic ZDT1 front, numpy.corrcoef,
central finite differences)."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrail as jr
from jaxrail.design import (DesignSpace, Parameter, correlation_ratio, crowding_distance, elasticities, mdrm,
                            nondominated_rank, nsga2, pearson, polynomial_mutation, sbx_crossover)


def _brute_ranks(F):
    F = np.asarray(F)
    left, rank, k = set(range(len(F))), np.full(len(F), -1), 0
    while left:
        front = [i for i in left if not any(np.all(F[j] <= F[i]) and np.any(F[j] < F[i]) for j in left)]
        rank[front] = k
        left -= set(front)
        k += 1
    return rank


def test_nondominated_rank_equals_brute_force_with_ties_and_duplicates():
    rng = np.random.default_rng(1)
    F = np.round(rng.uniform(size=(70, 3)), 1)            # coarse grid: many ties and duplicates
    F[5] = F[9]
    np.testing.assert_array_equal(np.asarray(nondominated_rank(jnp.asarray(F))), _brute_ranks(F))
    F2 = rng.uniform(size=(50, 2))
    np.testing.assert_array_equal(np.asarray(nondominated_rank(jnp.asarray(F2))), _brute_ranks(F2))


def test_infeasible_members_rank_after_every_feasible_one():
    F = np.array([[0.0, 1.0], [1.0, 0.0], [2.0, 2.0], [np.nan, 0.0], [-5.0, np.inf]])
    r = np.asarray(nondominated_rank(jnp.asarray(F)))
    np.testing.assert_array_equal(r, [0, 0, 1, 2, 2])


def test_rank_stops_once_enough_members_are_ranked():
    F = jnp.asarray(np.stack([np.arange(10.0), np.arange(10.0)], 1))   # a chain: 10 fronts of one
    r = np.asarray(nondominated_rank(F, n_required=4))
    assert list(r[:4]) == [0, 1, 2, 3] and np.all(r[4:] == np.iinfo(np.int32).max)


def test_crowding_distance_equals_hand_computation():
    # front 0: (0, 4) (1, 2) (2, 1) (4, 0); front 1: (3, 3) (2, 4) (4, 2.5)
    F = np.array([[0, 4], [1, 2], [2, 1], [4, 0], [3, 3], [2, 4], [4, 2.5]], float)
    rank = nondominated_rank(jnp.asarray(F))
    np.testing.assert_array_equal(np.asarray(rank), [0, 0, 0, 0, 1, 1, 1])
    d = np.asarray(crowding_distance(jnp.asarray(F), rank))
    # member 1: (f1: 2-0)/4 + (f2: 4-1)/4; member 2: (4-1)/4 + (2-0)/4; front 1 member 4 (middle in
    # both objectives): (4-2)/2 + (4-2.5)/1.5
    np.testing.assert_allclose(d[[1, 2, 4]], [0.5 + 0.75, 0.75 + 0.5, 1.0 + 1.0])
    assert np.all(np.isinf(d[[0, 3, 5, 6]]))


def test_variation_operators_stay_in_the_unit_cube_and_sbx_preserves_the_mean():
    keys = jax.random.split(jax.random.key(3), 4000)
    p1 = jnp.full((4000, 3), 0.2)
    p2 = jnp.full((4000, 3), 0.9)
    c1, c2 = jax.vmap(lambda k, a, b: sbx_crossover(k, a, b, probability=1.0, per_variable=1.0))(keys, p1, p2)
    c1, c2 = np.asarray(c1), np.asarray(c2)
    assert c1.min() >= 0 and c1.max() <= 1 and c2.min() >= 0 and c2.max() <= 1
    # far from the bounds SBX is the unbounded operator (Deb & Agrawal 1995): mean-preserving,
    # and the spread factor β = |c2 − c1|/|p2 − p1| has P(β ≤ 1) = 1/2
    q1, q2 = jnp.full((4000, 3), 0.5), jnp.full((4000, 3), 0.52)
    c1, c2 = jax.vmap(lambda k, a, b: sbx_crossover(k, a, b, probability=1.0, per_variable=1.0))(keys, q1, q2)
    c1, c2 = np.asarray(c1), np.asarray(c2)
    np.testing.assert_allclose(c1 + c2, 1.02, atol=1e-12)
    beta = np.abs(c2 - c1) / 0.02
    assert abs(np.mean(beta <= 1.0) - 0.5) < 0.02
    m = np.asarray(jax.vmap(lambda k: polynomial_mutation(k, jnp.full(5, 0.99), probability=1.0))(keys))
    assert m.min() >= 0 and m.max() <= 1 and np.mean(m != 0.99) > 0.99


def _zdt1(u):
    f1 = u[:, 0]
    g = 1.0 + 9.0 * jnp.mean(u[:, 1:], axis=1)
    return jnp.stack([f1, g * (1.0 - jnp.sqrt(f1 / g))], 1)


def test_nsga2_finds_the_analytic_zdt1_front():
    """ZDT1 (Zitzler, Deb & Thiele 2000): the Pareto front is f2 = 1 − √f1, f1 ∈ [0, 1]."""
    res = nsga2(_zdt1, 6, key=jax.random.key(0), population=80, generations=80)
    F = res.pareto_objectives
    assert len(F) >= 60 and res.evaluations == 80 * 81
    gap = np.abs(F[:, 1] - (1.0 - np.sqrt(F[:, 0])))
    assert np.mean(gap) < 5e-3 and np.max(gap) < 3e-2
    assert F[:, 0].min() < 0.02 and F[:, 0].max() > 0.98           # the whole front, not a piece
    # the front spreads: no gap in f1 wider than 0.1
    assert np.max(np.diff(np.sort(F[:, 0]))) < 0.1
    # reproducible from the key
    res2 = nsga2(_zdt1, 6, key=jax.random.key(0), population=80, generations=80)
    np.testing.assert_array_equal(res.x, res2.x)


def test_nsga2_failed_members_are_flagged_and_never_win():
    """Members that fail (NaN objectives) in a region of the space are infeasible: the run
    finishes and the reported front holds only feasible members."""
    def obj(u):
        F = _zdt1(u)
        return jnp.where((u[:, :1] > 0.3) & (u[:, :1] < 0.5), jnp.nan, F)

    res = nsga2(obj, 4, key=jax.random.key(1), population=40, generations=30)
    assert np.all(res.feasible[res.pareto_mask])
    assert np.all(np.isfinite(res.pareto_objectives))
    f1 = res.pareto_x[:, 0]
    assert not np.any((f1 > 0.3) & (f1 < 0.5))
    assert f1.min() < 0.05 and f1.max() > 0.95


def test_nsga2_errors_name_the_argument():
    with pytest.raises(ValueError, match="population"):
        nsga2(_zdt1, 3, key=jax.random.key(0), population=2)
    with pytest.raises(ValueError, match="objective must return"):
        nsga2(lambda u: jnp.zeros((3, 2)), 3, key=jax.random.key(0), population=8, generations=1)
    with pytest.raises(ValueError, match="crossover"):
        nsga2(_zdt1, 3, key=jax.random.key(0), crossover=1.5)


def _space():
    return DesignSpace([
        Parameter("yaw damper c", lambda m: m.params.yaw_damper.damper.damping, 2e5, 2e6, log=True),
        Parameter("primary kx", lambda m: m.params.primary.kx, 1e7, 1e8),
    ])


def test_latin_hypercube_is_stratified_and_maps_to_the_bounds():
    sp = _space()
    u = np.asarray(sp.sample(jax.random.key(2), 50))
    assert u.shape == (50, 2)
    for j in range(2):                     # one point in each of the 50 strata per dimension
        np.testing.assert_array_equal(np.sort(np.floor(u[:, j] * 50)), np.arange(50))
    th = np.asarray(sp.values(jnp.asarray([[0.0, 0.0], [1.0, 1.0], [0.5, 0.5]])))
    np.testing.assert_allclose(th, [[2e5, 1e7], [2e6, 1e8], [np.sqrt(2e5 * 2e6), 5.5e7]], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(sp.unit(sp.values(jnp.asarray(u)))), u, atol=1e-12)
    w = np.asarray(sp.sample(jax.random.key(2), 4000, method="uniform"))
    assert w.shape == (4000, 2) and w.min() >= 0 and w.max() < 1 and abs(w.mean() - 0.5) < 0.02
    with pytest.raises(ValueError, match="method"):
        sp.sample(jax.random.key(2), 4, method="sobol")


def test_apply_sets_the_leaves_under_vmap():
    sp = _space()
    base = jr.VehicleModel(jr.vehicles.high_speed_car(), jr.contact.ContactTable.from_conicity(0.2, r0=0.46),
                           config="lateral")
    u = sp.sample(jax.random.key(4), 5)
    ms = jax.vmap(lambda ui: sp.apply(base, ui))(u)
    th = np.asarray(sp.values(u))
    np.testing.assert_allclose(np.asarray(ms.params.yaw_damper.damper.damping), th[:, 0], rtol=1e-14)
    np.testing.assert_allclose(np.asarray(ms.params.primary.kx), th[:, 1], rtol=1e-14)


def test_design_space_errors_name_the_parameter():
    with pytest.raises(ValueError, match="'c'.*low < high"):
        Parameter("c", lambda m: m, 2.0, 1.0)
    with pytest.raises(ValueError, match="'k'.*low > 0"):
        Parameter("k", lambda m: m, 0.0, 1.0, log=True)
    with pytest.raises(ValueError, match="duplicate"):
        DesignSpace([Parameter("a", lambda m: m, 0, 1), Parameter("a", lambda m: m, 0, 1)])
    with pytest.raises(ValueError, match="last axis of size 2"):
        _space().values(jnp.zeros((4, 3)))


def test_pearson_equals_numpy_and_skips_failed_samples():
    rng = np.random.default_rng(5)
    x = rng.uniform(size=(200, 3))
    y = np.stack([2 * x[:, 0] + 0.1 * rng.normal(size=200), -x[:, 2] ** 2], 1)
    r = np.asarray(pearson(jnp.asarray(x), jnp.asarray(y)))
    ref = np.corrcoef(np.concatenate([x, y], 1).T)[:3, 3:]
    np.testing.assert_allclose(r, ref, rtol=1e-12, atol=1e-14)
    y_bad = y.copy()
    y_bad[:20, 1] = np.nan
    r2 = np.asarray(pearson(jnp.asarray(x), jnp.asarray(y_bad)))
    ref2 = np.corrcoef(np.concatenate([x[20:], y[20:]], 1).T)[:3, 3:]
    np.testing.assert_allclose(r2, ref2, rtol=1e-12, atol=1e-14)


def test_elasticities_match_finite_differences_on_the_analytic_critical_speed():
    """εᵢ = θᵢ/v ∂v/∂θᵢ of the single suspended wheelset's analytic critical speed
    (REFERENCES.md §5.2) against central differences."""
    wheelset = jr.vehicles.single_wheelset()
    names = ["ky", "kpsi", "conicity", "mass"]
    sp = DesignSpace([Parameter(n, (lambda m, n=n: getattr(m, n)), 0.5 * float(getattr(wheelset, n)),
                                2.0 * float(getattr(wheelset, n))) for n in names])
    study = lambda m: m.analytic_critical_speed()  # noqa: E731
    e = np.asarray(elasticities(study, wheelset, sp))
    th0 = np.asarray([float(getattr(wheelset, n)) for n in names])
    v0 = float(study(wheelset))
    assert np.all(np.abs(e) > 1e-3)                 # every parameter matters here
    for i, h in itertools.product(range(len(names)), [1e-5]):
        up, dn = th0.copy(), th0.copy()
        up[i] *= 1 + h
        dn[i] *= 1 - h
        fd = (float(study(sp.apply_values(wheelset, jnp.asarray(up)))) -
              float(study(sp.apply_values(wheelset, jnp.asarray(dn))))) / (2 * h * th0[i]) * th0[i] / v0
        np.testing.assert_allclose(e[i], fd, rtol=1e-6, atol=1e-9)


def _unit_space(d):
    return DesignSpace([Parameter(f"x{i}", (lambda m, i=i: m[i]), 0.0, 1.0) for i in range(d)])


def test_mdrm_is_exact_for_a_product_function_uniform_inputs():
    """f(u) = Πᵢ (1 + aᵢ uᵢ²), uᵢ ~ U(0, 1): closed-form moments E = 1 + a/3,
    E² = 1 + 2a/3 + a²/5 give the ANOVA indices; M-DRM with 4 Gauss–Legendre points is exact."""
    a = np.array([5.0, 1.0, 0.2, 0.0])
    fn = lambda u: jnp.prod(1.0 + jnp.asarray(a) * u ** 2, axis=1)  # noqa: E731
    res = mdrm(fn, _unit_space(4), n_points=4)
    al, be = 1 + a / 3, 1 + 2 * a / 3 + a ** 2 / 5
    V = np.prod(be) - np.prod(al ** 2)
    S = (be - al ** 2) * np.prod(al ** 2) / al ** 2 / V
    ST = 1 - np.array([np.prod(np.delete(be, i)) * al[i] ** 2 - np.prod(al ** 2) for i in range(4)]) / V
    np.testing.assert_allclose(res.first_order, S, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res.total, ST, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res.mean, np.prod(al), rtol=1e-12)
    np.testing.assert_allclose(res.variance, V, rtol=1e-10)
    assert res.evaluations == 4 * 4 + 1 and res.total[3] == 0.0


def test_mdrm_normal_inputs_and_vector_outputs():
    """f = Πᵢ exp(bᵢ uᵢ), uᵢ ~ N(1/2, σ²) (lognormal f): βᵢ/αᵢ² = exp(bᵢ²σ²), so
    Sᵢ = (exp(bᵢ²σ²) − 1)/(Πₖ exp(bₖ²σ²) − 1); a second output column with other bᵢ."""
    b = np.array([[3.0, 0.5], [1.0, 2.0], [0.1, 0.0]])          # (d, M)
    sig = 0.2
    fn = lambda u: jnp.exp(u @ jnp.asarray(b))                      # noqa: E731  (n, M)
    res = mdrm(fn, _unit_space(3), n_points=12, distribution="normal", sigma=sig)
    r = np.exp(b ** 2 * sig ** 2)
    np.testing.assert_allclose(res.first_order, (r - 1) / (np.prod(r, axis=0) - 1), rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(res.total, (1 - 1 / r) / (1 - 1 / np.prod(r, axis=0)), rtol=1e-9, atol=1e-14)
    assert res.first_order.shape == (3, 2)


def test_mdrm_flags_a_constant_output_and_checks_its_arguments():
    res = mdrm(lambda u: jnp.ones(u.shape[0]), _unit_space(2), n_points=3)
    assert np.all(np.isnan(res.first_order)) and np.all(np.isnan(res.total))
    with pytest.raises(ValueError, match="n_points"):
        mdrm(lambda u: u[:, 0], _unit_space(2), n_points=1)
    with pytest.raises(ValueError, match="distribution"):
        mdrm(lambda u: u[:, 0], _unit_space(2), distribution="beta")


def test_correlation_ratio_estimates_the_first_order_indices():
    """Pearson's correlation ratio from 20 000 uniform samples of the product function of
    the M-DRM test against its analytic first-order indices (sampling error ~0.01)."""
    a = np.array([5.0, 1.0, 0.2])
    u = np.random.default_rng(7).uniform(size=(20000, 3))
    y = np.prod(1.0 + a * u ** 2, axis=1)
    al, be = 1 + a / 3, 1 + 2 * a / 3 + a ** 2 / 5
    S = (be / al ** 2 - 1) / (np.prod(be / al ** 2) - 1)
    eta = correlation_ratio(u, y, bins=40)
    np.testing.assert_allclose(eta, S, atol=0.015)
    assert np.all(np.isnan(correlation_ratio(u, np.ones(20000))))
    with pytest.raises(ValueError, match="bins"):
        correlation_ratio(u[:10], y[:10], bins=20)
