"""Nonlinear stability on Hopf normal forms with known answers (periodic orbits, Floquet
multipliers, first Lyapunov coefficient, cycle continuation, folds, implicit gradients).

Normal forms in Cartesian coordinates with ω = 1 (r² = x² + y², g(r², μ) the radial rate):
    ẋ = g x − y,  ẏ = x + g y,   ṙ = r g,
* quintic subcritical  g = μ + a r² − b r⁴: Hopf at μ = 0, fold of cycles at
  r² = a/(2b), μ = −a²/(4b); cycle radii r² = (a ± √(a² + 4bμ))/(2b);
* cubic supercritical  g = μ − c − r²:      Hopf at μ = c, stable cycle r = √(μ − c).
Floquet multiplier of a cycle: exp(2π r ∂g/∂r) = exp(2π · 2r² ∂g/∂r²).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrail.stability import nonlinear as nl


def quintic(x, mu, th):
    a, b = th
    r2 = x[0] ** 2 + x[1] ** 2
    g = mu + a * r2 - b * r2 ** 2
    return jnp.stack([g * x[0] - x[1], x[0] + g * x[1]])


def cubic(x, mu, th):
    (c,) = th
    r2 = x[0] ** 2 + x[1] ** 2
    g = mu - c - r2
    return jnp.stack([g * x[0] - x[1], x[0] + g * x[1]])


A, B = 1.3, 0.7
NQ, NC = 32, 12          # branch lengths: one compiled program per normal form, shared by the tests
QUINTIC = nl.FunctionField(quintic, (jnp.array(A), jnp.array(B)), 2)
CUBIC = nl.FunctionField(cubic, (jnp.array(0.5),), 2)


@pytest.fixture(scope="module")
def quintic_branch():
    hp = nl.hopf_point(QUINTIC, (-0.3, 0.2))
    br = nl.cycle_branch(QUINTIC, hp.parameter, hp.omega, hp.x_eq, hp.mode, p_bounds=(-1.0, 1.0), n_points=NQ)
    return hp, br


def test_lyapunov_coefficient_sign_and_hopf_point():
    hp = nl.hopf_point(QUINTIC, (-0.3, 0.2))
    assert bool(hp.converged) and abs(float(hp.parameter)) < 1e-12
    assert float(hp.frequency) == pytest.approx(1 / (2 * np.pi), rel=1e-12)
    assert float(hp.lyapunov) > 0 and bool(hp.subcritical)
    hc = nl.hopf_point(CUBIC, (0.0, 1.0))
    assert float(hc.parameter) == pytest.approx(0.5, abs=1e-12)
    assert float(hc.lyapunov) < 0
    # normal-form value: for g = mu + a r^2 with |q| = 1, l1 = a (Kuznetsov's normalisation, q = (1, -i)/sqrt 2)
    l1 = nl.first_lyapunov_coefficient(nl.FunctionField(quintic, (jnp.array(1.0), jnp.array(1.0)), 2), 0.0,
                                       jnp.zeros(2))
    assert float(l1) == pytest.approx(2.0, rel=1e-10)


@pytest.mark.parametrize("segments", [1, 3])
def test_periodic_orbit_radius_period_and_floquet(segments):
    mu = -0.2
    r2_out = (A + np.sqrt(A ** 2 + 4 * B * mu)) / (2 * B)
    r2_in = (A - np.sqrt(A ** 2 + 4 * B * mu)) / (2 * B)
    for r2, stable in ((r2_out, True), (r2_in, False)):
        o = nl.periodic_orbit(QUINTIC, mu, (jnp.array([np.sqrt(r2) * 1.05, 0.0]), 6.0), segments=segments, steps=96)
        assert int(o.status) == nl.ORBIT_CONVERGED
        assert float(o.period) == pytest.approx(2 * np.pi, rel=1e-8)        # Tsit5, 96 steps per period
        np.testing.assert_allclose(np.asarray(o.amplitudes), np.sqrt(r2), rtol=1e-7)
        assert abs(complex(o.multipliers[int(o.trivial_index)]) - 1) < 1e-8     # the trivial multiplier is 1
        assert float(o.trivial_error) < 1e-7                        # |M f - f| / |f|
        dg = A - 2 * B * r2                                          # ∂g/∂r²
        mult = np.exp(2 * np.pi * 2 * r2 * dg)
        other = np.delete(np.asarray(o.multipliers), int(o.trivial_index))
        assert abs(other[0] - mult) < 1e-7 * max(1.0, mult)
        assert bool(o.stable) == stable


def test_floquet_deflates_the_known_trivial_eigenvector():
    # M = S diag(1, others) S^-1: given the eigenvector of 1, the others come out exactly,
    # and an error in M's action on that vector alone (a badly resolved orbit velocity)
    # leaves them unchanged, where plain eigenvalues move by O(sqrt) near the cluster
    rng = np.random.default_rng(3)
    others = np.array([0.97 + 0.15j, 0.97 - 0.15j, 0.5, -0.9, 0.2])
    D = np.zeros((6, 6))
    D[0, 0] = 1.0
    D[1:3, 1:3] = [[0.97, 0.15], [-0.15, 0.97]]
    D[3, 3], D[4, 4], D[5, 5] = 0.5, -0.9, 0.2
    S = rng.normal(size=(6, 6))
    M = S @ D @ np.linalg.inv(S)
    v = S[:, 0]
    mu, k, mmax, res = nl.floquet(jnp.asarray(M), jnp.asarray(v))
    got = np.delete(np.asarray(mu), int(k))
    assert np.allclose(np.sort_complex(got), np.sort_complex(others), atol=1e-12)
    assert abs(complex(mu[int(k)]) - 1.0) < 1e-12 and float(res) < 1e-12
    assert float(mmax) == pytest.approx(abs(0.97 + 0.15j), rel=1e-12)
    E = 0.05 * np.outer(rng.normal(size=6), v) / np.dot(v, v)          # wrong action on v only
    mu2, k2, _, res2 = nl.floquet(jnp.asarray(M + E), jnp.asarray(v))
    got2 = np.delete(np.asarray(mu2), int(k2))
    P = np.eye(6) - np.outer(v, v) / np.dot(v, v)
    assert np.allclose(P @ E @ P, 0.0, atol=1e-14)
    assert np.allclose(np.sort_complex(got2), np.sort_complex(others), atol=1e-12)
    assert float(res2) == pytest.approx(np.linalg.norm(E @ v) / np.linalg.norm(v), rel=1e-10)
    raw = np.linalg.eigvals(M + E)
    assert np.max(np.min(np.abs(raw[:, None] - np.r_[1.0, others][None, :]), axis=1)) > 1e-3   # plain eig moves


def test_monodromy_equals_central_differences():
    mu = -0.2
    o = nl.periodic_orbit(QUINTIC, mu, (jnp.array([0.9, 0.0]), 6.3), steps=96)
    x0, T = o.x0, o.period
    phi = lambda x: nl.flow(QUINTIC, x, T, jnp.asarray(mu), steps=96)
    M_ad = np.asarray(jax.jacfwd(phi)(x0))
    h = 1e-6
    M_fd = np.stack([(np.asarray(phi(x0 + h * e)) - np.asarray(phi(x0 - h * e))) / (2 * h) for e in np.eye(2)], axis=1)
    np.testing.assert_allclose(M_ad, M_fd, atol=1e-7)
    mu_ad = np.sort(np.abs(np.linalg.eigvals(M_ad)))
    np.testing.assert_allclose(mu_ad, np.sort(np.abs(np.asarray(o.multipliers))), rtol=1e-9, atol=1e-12)


def test_cycle_branch_fold_of_the_quintic_normal_form(quintic_branch):
    hp, br = quintic_branch
    assert int(br.status) in (nl.BRANCH_COMPLETE, nl.BRANCH_PARAMETER_LIMIT)
    folds = np.asarray(br.folds)
    folds = folds[np.isfinite(folds)]
    assert folds.size == 1 and bool(br.fold_ok[0])
    assert abs(folds[0] - (-A ** 2 / (4 * B))) < 1e-6
    assert abs(float(br.fold_amplitudes[0]) ** 2 - A / (2 * B)) < 1e-6
    n = int(br.count)
    p, amp, stable = (np.asarray(v)[:n] for v in (br.parameter, br.amplitude, br.stable))
    # every branch point lies on the analytic cycle curve mu = -a r^2 + b r^4
    np.testing.assert_allclose(p, -A * amp ** 2 + B * amp ** 4, atol=1e-8)
    # the inner (small) cycles are unstable, the outer ones past the fold stable
    r2f = A / (2 * B)
    assert not stable[amp ** 2 < r2f - 1e-3].any() and stable[amp ** 2 > r2f + 1e-3].all()
    k = br.event_points(nl.EVENT_FOLD)
    assert k.size == 1 and p[k[0]:k[0] + 2].max() >= folds[0]


def test_supercritical_branch_has_sqrt_amplitude():
    hc = nl.hopf_point(CUBIC, (0.0, 1.0))
    br = nl.cycle_branch(CUBIC, hc.parameter, hc.omega, hc.x_eq, hc.mode, p_bounds=(0.0, 1.5), n_points=NC)
    n = int(br.count)
    p, amp = np.asarray(br.parameter)[:n], np.asarray(br.amplitude)[:n]
    assert (p[1:] > 0.5).all()                                     # leaves towards the unstable side
    np.testing.assert_allclose(amp, np.sqrt(p - 0.5), rtol=1e-7)
    assert np.asarray(br.stable)[:n].all() and not np.isfinite(np.asarray(br.folds)).any()


def test_nonlinear_critical_speed_and_its_implicit_gradient():
    th = (jnp.array(A), jnp.array(B))
    f = lambda th: nl.nonlinear_critical_speed(nl.FunctionField(quintic, th, 2), bracket=(-0.3, 0.2),
                                               n_points=NQ).speed
    r = nl.nonlinear_critical_speed(QUINTIC, bracket=(-0.3, 0.2), n_points=NQ)
    assert int(r.status) == nl.NCS_FOLD and bool(r.subcritical) and bool(r.type_agrees)
    assert abs(float(r.speed) + A ** 2 / (4 * B)) < 1e-6
    assert float(r.fold_frequency) == pytest.approx(1 / (2 * np.pi), rel=1e-9)
    g = jax.grad(f)(th)
    # analytic: mu_f = -a^2/(4b)
    np.testing.assert_allclose([float(g[0]), float(g[1])], [-A / (2 * B), A ** 2 / (4 * B ** 2)], rtol=1e-6)
    # and central finite differences of the whole computation
    h = 1e-5
    fd = [(float(f((th[0] + h, th[1]))) - float(f((th[0] - h, th[1])))) / (2 * h),
          (float(f((th[0], th[1] + h))) - float(f((th[0], th[1] - h)))) / (2 * h)]
    np.testing.assert_allclose([float(g[0]), float(g[1])], fd, rtol=1e-5)


def test_cycle_fold_from_a_computed_orbit_and_its_implicit_gradient():
    # start on the outer (stable) cycle at mu = -0.2, continue towards lower mu: the fold
    # mu = -a^2/(4b), r^2 = a/(2b), with d mu/d(a, b) = (-a/(2b), a^2/(4b^2))
    mu0 = -0.2
    r_out = np.sqrt((A + np.sqrt(A ** 2 + 4 * B * mu0)) / (2 * B))
    orb = nl.periodic_orbit(QUINTIC, mu0, (jnp.array([r_out * 1.02, 0.0]), 6.2), steps=96, phase_index=1)
    assert int(orb.status) == nl.ORBIT_CONVERGED

    def fold(th, **kw):      # the start orbit is data: the gradient is that of the fold
        return nl.cycle_fold(nl.FunctionField(quintic, th, 2), orb, n_points=NQ, steps=96, parameter_scale=0.1,
                             **({"p_bounds": (-2.0, 1.0)} | kw))

    th = (jnp.array(A), jnp.array(B))
    r = fold(th)
    assert int(r.status) == nl.FOLD_FOUND and bool(r.refined)
    assert abs(float(r.speed) + A ** 2 / (4 * B)) < 1e-6
    assert float(r.amplitude) == pytest.approx(np.sqrt(A / (2 * B)), rel=1e-6)
    assert float(r.frequency) == pytest.approx(1 / (2 * np.pi), rel=1e-8)
    br = r.branch
    assert np.all(np.diff(np.asarray(br.parameter[:3])) < 0)             # it left towards lower mu
    assert bool(br.stable[0])                                             # the outer cycle is stable
    assert np.nanmin(np.asarray(br.amplitude)) > 0.5                      # never onto the equilibrium
    g = jax.grad(lambda th: fold(th).speed)(th)
    np.testing.assert_allclose([float(g[0]), float(g[1])], [-A / (2 * B), A ** 2 / (4 * B ** 2)], rtol=1e-6)
    # a window that ends before the fold: a status, NaN speed, zero gradient
    r2 = fold(th, p_bounds=(-0.4, 1.0))
    assert int(r2.status) == nl.FOLD_NOT_FOUND and np.isnan(float(r2.speed))
    g2 = jax.grad(lambda th: jnp.nan_to_num(fold(th, p_bounds=(-0.4, 1.0)).speed))(th)
    assert float(g2[0]) == 0.0 and float(g2[1]) == 0.0


def test_supercritical_critical_speed_is_the_hopf_speed_with_its_gradient():
    f = lambda c: nl.nonlinear_critical_speed(nl.FunctionField(cubic, (c,), 2), bracket=(0.0, 1.0),
                                              n_points=NC).speed
    r = nl.nonlinear_critical_speed(CUBIC, bracket=(0.0, 1.0), n_points=NC)
    assert int(r.status) == nl.NCS_HOPF and not bool(r.subcritical) and bool(r.type_agrees)
    assert float(r.speed) == pytest.approx(0.5, abs=1e-12)
    assert float(jax.grad(f)(jnp.array(0.5))) == pytest.approx(1.0, rel=1e-9)


def test_vmap_over_parameters_equals_a_python_loop():
    bs = jnp.array([0.7, 0.8, 0.9])
    run = lambda b: nl.nonlinear_critical_speed(nl.FunctionField(quintic, (jnp.array(A), b), 2),
                                                bracket=(-0.3, 0.2), n_points=NQ).speed
    batched = np.asarray(jax.vmap(run)(bs))
    loop = np.array([float(run(b)) for b in bs])
    np.testing.assert_allclose(batched, loop, rtol=1e-10)
    np.testing.assert_allclose(batched, -A ** 2 / (4 * np.asarray(bs)), atol=1e-6)


def test_bad_guess_and_bad_bracket_give_statuses_not_nan():
    o = nl.periodic_orbit(QUINTIC, 0.5, (jnp.array([5.0, 0.0]), 1.0), steps=32, max_steps=8)
    assert int(o.status) != nl.ORBIT_CONVERGED
    r = nl.nonlinear_critical_speed(QUINTIC, bracket=(0.1, 0.3), n_points=NQ)    # no Hopf point inside
    assert int(r.status) == nl.NCS_NO_HOPF and np.isnan(float(r.speed))
    with pytest.raises(ValueError, match="bracket"):
        nl.nonlinear_critical_speed(QUINTIC, bracket=(0.3, 0.1))
    with pytest.raises(ValueError, match="segments"):
        nl.periodic_orbit(QUINTIC, -0.2, (jnp.array([0.9, 0.0]), 6.3), segments=0)


def test_amplitude_limit_ends_the_branch_with_an_event():
    hp = nl.hopf_point(QUINTIC, (-0.3, 0.2))
    br = nl.cycle_branch(QUINTIC, hp.parameter, hp.omega, hp.x_eq, hp.mode, p_bounds=(-1.0, 1.0), n_points=NQ,
                         amplitude_limit=0.6)
    assert int(br.status) == nl.BRANCH_MONITOR_LIMIT
    n = int(br.count)
    assert float(br.amplitude[n - 1]) > 0.6 > float(br.amplitude[n - 2])
    assert br.event_points(nl.EVENT_AMPLITUDE_LIMIT).tolist() == [n - 2]


def test_equilibrium_branch_finds_the_hopf_event():
    br = nl.equilibrium_branch(CUBIC, 0.0, 1.0, n_points=12)
    n = int(br.count)
    p = np.asarray(br.parameter)[:n]
    assert p[0] == 0.0 and p[-1] >= 1.0
    k = br.event_points(nl.EVENT_HOPF)
    assert k.size == 1 and p[k[0]] < 0.5 <= p[k[0] + 1]
    np.testing.assert_array_equal(np.asarray(br.stable)[:n], p < 0.5)


def test_bifurcation_diagram_and_its_figure(quintic_branch):
    import matplotlib

    matplotlib.use("Agg")
    from jaxrail.plot import plot_bifurcation

    d = nl.bifurcation_diagram(QUINTIC, bracket=(-0.3, 0.2), n_points=NQ, equilibria=True, equilibrium_points=NC)
    assert abs(float(d.critical.speed) + A ** 2 / (4 * B)) < 1e-6
    eq = d.equilibrium
    n = int(eq.count)
    p = np.asarray(eq.parameter)[:n]
    np.testing.assert_array_equal(np.asarray(eq.stable)[:n], p < 0)            # stable below the Hopf point
    assert eq.event_points(nl.EVENT_HOPF).size == 1
    ax = plot_bifurcation(d.cycles, labels=["quintic"], speed_kmh=False, amplitude_scale=1.0, amplitude_unit="-",
                          hopf_speeds=[0.0])
    styles = [(l.get_linestyle(), l.get_label()) for l in ax.get_lines()]
    assert ("--", "quintic") in styles or any(s == "-" for s, _ in styles)
    fold = [l for l in ax.get_lines() if l.get_label() == "fold of cycles"][0]
    assert abs(fold.get_xdata()[0] + A ** 2 / (4 * B)) < 1e-6
    assert abs(fold.get_ydata()[0] - np.sqrt(A / (2 * B))) < 1e-6
    dashed = [l for l in ax.get_lines() if l.get_linestyle() == "--" and len(l.get_xdata()) > 2]
    # inner cycles unstable (the dashed run is joined to the first stable point past the fold)
    assert dashed and np.all(np.asarray(dashed[0].get_ydata())[:-1] <= np.sqrt(A / (2 * B)) + 1e-6)
