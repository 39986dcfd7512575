"""contact.geometry: analytic cone, symmetry, EN 15302 Annex D → E chain, gradients, vmap, float32."""

from __future__ import annotations

import os
import subprocess
import sys

import jaxrail as jr  # noqa: F401  (enables float64)
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrail.contact import ContactTable, Profile, geometry, hollow_wear, load_profile, s1002, uic60
from reference_data import EN_CASES, en_delta_r_lib, shared_data

EN_DIR = shared_data() / "profiles" / "en15302"


@pytest.fixture(scope="module")
def s1002_uic60():
    return geometry(s1002(), uic60(), n=201, y_max=0.010)


@pytest.fixture(scope="module")
def en_profiles():
    wheels = {k: load_profile(EN_DIR / f"RUIC519{k}.dat", kind="wheel") for k in "ABHI"}
    rail = load_profile(EN_DIR / "SUIC519A.dat", kind="rail")
    return wheels, rail


def _cone_wheel(lam: float) -> Profile:
    s = np.linspace(-0.060, 0.060, 241)
    return Profile(s, lam * s, kind="wheel", name=f"cone {lam}")


def _crown_rail(radius: float = 0.300) -> Profile:
    u = np.linspace(-0.035, 0.035, 281)
    return Profile(u, np.sqrt(radius**2 - u**2) - radius, kind="rail", name="crown")


def test_level_cone_on_crown_is_exactly_linear():
    # A cone (z = λ s) on a circular crown, wheelset kept level: the contact on the rail stays
    # where the rail slope equals λ, so Δr = 2 λ y and the contact angle is atan λ exactly.
    lam = 0.05
    t = geometry(_cone_wheel(lam), _crown_rail(), cant=0.0, n=41, y_max=0.006, wheelset_roll=False,
                 rail_origin=0.75)
    np.testing.assert_allclose(t.delta_r, 2 * lam * t.y, atol=1e-10)
    np.testing.assert_allclose(t.contact_angle_left, np.arctan(lam), atol=1e-9)
    np.testing.assert_allclose(t.contact_angle_right, np.arctan(lam), atol=1e-9)
    # contact on the crown where slope = λ:  u = -R sin(atan λ)  (gauge side of the crown top)
    np.testing.assert_allclose(t.rail_contact_left, -0.300 * np.sin(np.arctan(lam)), atol=1e-9)
    assert bool(np.all(t.converged))


def test_cone_with_roll_satisfies_two_point_kinematics():
    # With roll φ the wheel bottoms move left by r0·φ and the contact on each crown (radius R)
    # moves by R·φ, so to first order Δr = 2λ (y + (r0 + R) φ); the axle tilt balances Δr and the
    # crown-height change 2Rαφ over the contact distance 2(Yw − Rα): φ = Δr / (2 Yw), Yw = 0.75 m.
    # Together Δr = 2λy (1 + λ (r0 + R) / Yw)  — 5.07 % above the level-wheelset value here.
    lam, r0, R = 0.05, 0.46, 0.300
    t = geometry(_cone_wheel(lam), _crown_rail(R), cant=0.0, n=41, y_max=0.006, rail_origin=0.75)
    np.testing.assert_allclose(t.delta_r, 2 * lam * (t.y + (r0 + R) * t.roll), rtol=2e-3, atol=1e-9)
    np.testing.assert_allclose(t.roll, t.delta_r / (2 * 0.75), rtol=2e-3, atol=1e-9)
    assert np.all(np.sign(t.roll[t.y > 0]) > 0)  # left wheel climbs -> left side up
    assert bool(np.all(t.converged))


def test_symmetric_profiles_give_odd_delta_r(s1002_uic60):
    t = s1002_uic60
    np.testing.assert_allclose(t.delta_r, -t.delta_r[::-1], atol=1e-12)
    np.testing.assert_allclose(t.roll, -t.roll[::-1], atol=1e-12)
    np.testing.assert_allclose(t.r_left, t.r_right[::-1], atol=1e-12)
    np.testing.assert_allclose(t.contact_angle_left, t.contact_angle_right[::-1], atol=1e-12)
    assert bool(np.all(t.converged))
    # sign convention: shift to the left -> larger left radius
    assert float(t.at(0.003).delta_r) > 0


def test_s1002_uic60_contact_features(s1002_uic60):
    t = s1002_uic60
    mid = t.at(0.0)
    # centred: 1:40 rail on the S1002 tread -> contact angle close to the cant plus tread slope
    assert 0.015 < float(mid.contact_angle_left) < 0.035
    # nominal half contact distance ≈ 0.75 m (tape circle at 750 mm from the track centre)
    assert abs(float(t.e0) - 0.75) < 0.005
    # flange contact: the steepest contact angle is that of S1002's straight flange flank
    # (section E, slope 2.7475 -> 70.0°), reached between 6 and 7 mm
    fine = geometry(s1002(), uic60(), n=201, y_max=0.010)
    i = int(np.argmax(fine.contact_angle_left))
    np.testing.assert_allclose(np.degrees(float(fine.contact_angle_left[i])), np.degrees(np.arctan(2.747477419)),
                               atol=0.3)
    assert 0.006 < float(fine.y[i]) < 0.007
    # jumps (tread -> flange root -> flange) are reported, not hidden
    assert bool(t.has_jumps)
    jumps_mm = np.asarray(t.y[np.asarray(t.jump_left)]) * 1e3
    assert np.any((jumps_mm > 4) & (jumps_mm < 7.5))


@pytest.mark.parametrize("case", [1, 2, 3, 4, 9])
def test_en15302_annex_d_profiles_reproduce_annex_e_delta_r(case, en_profiles):
    """Annex D profiles → contact search → Δr, against the Annex E Δr functions.

    Placement derived from the data (data/README.md): flange back 1360 mm, tape
    circle 70 mm from the flange back, rail file used as given (its ~1:20
    inclination included, cant=1/20), rail origin under the tape circle of the
    centred wheelset (rail_origin = 0.750 m, i.e. gauge 1435.0 mm measured 14 mm
    below the rail-origin level) and a level wheelset (the Annex E convention;
    with roll the tread values differ by ~0.1 mm).  Measured (float64): median
    |error| 0.002–0.025 mm; away from contact jumps the error is below 0.2 mm.
    """
    wheels, rail = en_profiles
    right, left, d_right, d_left = EN_CASES[case]
    t = geometry((wheels[left], wheels[right]), rail, cant=1 / 20, flange_back=1.360,
                 r0=(d_left / 2e3, d_right / 2e3), rail_origin=0.750, y_max=0.0075, n=151,
                 wheelset_roll=False)
    y_ref, dr_ref = en_delta_r_lib(case)
    dr = np.asarray(t.delta_r_at(jnp.asarray(y_ref)))
    err = np.abs(dr - dr_ref)
    # away from the flange (|y| <= 6 mm) and from the contact jumps (where a 0.1 mm grid cannot
    # resolve the jump position) the error is a few micrometres to 0.2 mm
    jumps = np.asarray(t.y[np.asarray(t.jump_left) | np.asarray(t.jump_right)])
    near_jump = np.any(np.abs(y_ref[:, None] - jumps[None, :]) < 0.25e-3, axis=1) if jumps.size else 0 * y_ref > 1
    ok = (np.abs(y_ref) <= 6e-3) & ~near_jump
    assert np.median(err) < 3e-5, np.median(err)
    assert err[ok].max() < 2.2e-4, err[ok].max()
    assert bool(np.all(t.converged))


def test_asymmetric_diameters_case_e5(en_profiles):
    # E5: wheel A both sides, right 920 mm / left 918 mm -> Δr(0) = r_left - r_right = -1 mm
    wheels, rail = en_profiles
    t = geometry(wheels["A"], rail, cant=1 / 20, r0=(0.459, 0.460), rail_origin=0.750, y_max=0.0075,
                 n=151, wheelset_roll=False)
    y_ref, dr_ref = en_delta_r_lib(5)
    np.testing.assert_allclose(float(t.at(0.0).delta_r), -1e-3, atol=2e-5)
    err = np.abs(np.asarray(t.delta_r_at(jnp.asarray(y_ref))) - dr_ref)
    assert np.median(err) < 3e-5


def test_gradient_wrt_hollow_wear_depth_matches_finite_differences():
    w, r = s1002(), uic60()

    def dr3(depth):
        t = geometry(hollow_wear(w, depth, 0.040, 0.0), r, n=81, y_max=0.008)
        return t.delta_r_at(0.003)

    d0, h = 0.5e-3, 1e-6
    g_rev = jax.jit(jax.grad(dr3))(d0)       # jitted: one compilation each (eager grad: test below)
    g_fwd = jax.jit(jax.jacfwd(dr3))(d0)
    dr3_jit = jax.jit(dr3)
    fd = (dr3_jit(d0 + h) - dr3_jit(d0 - h)) / (2 * h)
    np.testing.assert_allclose(g_rev, fd, rtol=1e-4)
    np.testing.assert_allclose(g_fwd, g_rev, rtol=1e-10)
    assert abs(float(g_rev)) > 0.05  # a real sensitivity, not a zero gradient


def test_gradient_wrt_gauge_matches_finite_differences():
    w, r = s1002(), uic60()
    f = lambda g: geometry(w, r, gauge=g, n=81, y_max=0.008).delta_r_at(0.002)  # noqa: E731
    g0, h = 1.435, 1e-6
    np.testing.assert_allclose(jax.grad(f)(g0), (f(g0 + h) - f(g0 - h)) / (2 * h), rtol=1e-4)


def test_vmap_over_hollow_wear_variants_equals_loop():
    w, r = s1002(), uic60()
    depths = jnp.linspace(0.0, 1.0e-3, 4)

    def table(d):
        return geometry(hollow_wear(w, d, 0.040, 0.002), r, n=61, y_max=0.006)

    batched = jax.vmap(table)(depths)
    for i, d in enumerate(depths):
        single = table(d)
        np.testing.assert_allclose(batched.delta_r[i], single.delta_r, atol=1e-13)
        np.testing.assert_allclose(batched.roll[i], single.roll, atol=1e-13)
    assert batched.delta_r.shape == (4, 61)


def test_contact_table_interpolation_and_derivative(s1002_uic60):
    t = s1002_uic60
    # interpolation reproduces the nodes
    np.testing.assert_allclose(t.at(t.y).delta_r, t.delta_r, atol=1e-15)
    # y-derivative under jax.grad vs central differences between the nodes (away from jumps)
    y0, h = 0.0021, 1e-7
    d = jax.grad(lambda y: t.at(y).delta_r)(y0)
    fd = (t.at(y0 + h).delta_r - t.at(y0 - h).delta_r) / (2 * h)
    np.testing.assert_allclose(d, fd, rtol=1e-6)
    # C2: second derivative continuous across a node
    d2 = jax.grad(jax.grad(lambda y: t.at(y).r_left))
    node = float(t.y[120])
    np.testing.assert_allclose(d2(node - 1e-9), d2(node + 1e-9), rtol=1e-4, atol=1e-6)



def test_contact_table_steps_across_jumps_without_ringing(s1002_uic60):
    """At the S1002/UIC60 contact-point jumps (y = ±0.1...0.2 mm) the table steps by a
    monotone C1 cubic; a natural spline through the same nodes rings and reverses the
    slope of Δr at y = 0 (a negative local conicity: the centred wheelset of the old
    table had a real eigenvalue of +57 1/s at 300 km/h)."""
    from jaxrail._spline import natural_second_derivatives
    from jaxrail.contact.table import _evaluate_uniform

    t = s1002_uic60
    steps = np.asarray(t.jump_left | t.jump_right)[:-1]
    yj = np.asarray(t.y)[:-1][steps]
    assert np.any(np.abs(yj) < 0.5e-3)               # the centre jumps are flagged
    # Δr increases monotonically on a fine grid through the centre jumps (and the nodes)
    yf = jnp.linspace(-3e-3, 3e-3, 6001)
    dr = np.asarray(t.at(yf).delta_r)
    assert np.all(np.diff(dr) > 0)
    np.testing.assert_allclose(t.at(t.y).delta_r, t.delta_r, atol=1e-15)
    # the old natural spline through the same nodes is not monotone there
    m_nat = natural_second_derivatives(t.y, t.delta_r)
    dr_nat = np.asarray(_evaluate_uniform(t.y, t.delta_r[None], jnp.stack([m_nat, m_nat])[None], yf)[0])
    assert np.min(np.diff(dr_nat)) < 0
    # C1 at both ends of every step interval: the one-sided derivatives (linear
    # extrapolation to the node from e and 2e, e = 1 nm) agree
    ddr = jax.vmap(jax.grad(lambda y: t.at(y).delta_r))
    i = np.flatnonzero(steps)
    for node in np.concatenate([np.asarray(t.y)[i], np.asarray(t.y)[i + 1]]):
        l1, l2, r1, r2 = ddr(node + jnp.array([-1e-9, -2e-9, 1e-9, 2e-9]))
        np.testing.assert_allclose(2 * l1 - l2, 2 * r1 - r2, rtol=1e-6)
    # between the centre jumps the table is the natural spline of that segment's nodes
    # alone, with a positive slope (conicity) at y = 0
    from jaxrail._spline import CubicSpline

    yl = np.asarray(t.y)[:-1]
    lo, hi = np.flatnonzero(steps & (yl < 0))[-1] + 1, np.flatnonzero(steps & (yl >= 0))[0]
    seg = CubicSpline.fit(t.y[lo:hi + 1], t.delta_r[lo:hi + 1])
    yc = jnp.linspace(float(t.y[lo]), float(t.y[hi]), 41)
    np.testing.assert_allclose(t.at(yc).delta_r, seg(yc), rtol=0, atol=1e-15)
    slope0 = float(jax.grad(lambda y: t.at(y).delta_r)(0.0))
    np.testing.assert_allclose(slope0, float(seg.derivative(0.0)), rtol=1e-12)
    assert 0.1 < slope0 / 2 < 0.3          # local conicity at the centre (natural spline: < 0)


def test_stepped_spline_reduces_to_natural_and_steps_monotonically():
    from jaxrail._spline import natural_second_derivatives, stepped_second_derivatives
    from jaxrail.contact.table import _evaluate_uniform

    x = jnp.linspace(0.0, 1.0, 21)
    y = jnp.sin(3.0 * x) + 0.3 * x ** 2
    m = stepped_second_derivatives(x, y, jnp.zeros(20, bool))
    np.testing.assert_allclose(m[0], natural_second_derivatives(x, y), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(m[1], m[0], rtol=0, atol=0)
    # a step of 1 between x[10] and x[11] on a gentle slope; two adjacent steps as well
    for marked in ([10], [10, 11]):
        ys = 0.05 * x + jnp.where(jnp.arange(21) > marked[-1], 1.0, 0.0)
        steps = jnp.zeros(20, bool).at[jnp.array(marked)].set(True)
        ms = stepped_second_derivatives(x, ys, steps)
        xf = jnp.linspace(0.0, 1.0, 4001)
        f = lambda q: _evaluate_uniform(x, ys[None], ms[None], q)[0]  # noqa: E731
        v = np.asarray(f(xf))
        assert np.all(np.diff(v) > 0)                                   # monotone, no ringing
        np.testing.assert_allclose(f(x), ys, atol=1e-14)                # interpolates
        np.testing.assert_allclose(v[xf <= x[marked[0]]], 0.05 * np.asarray(xf[xf <= x[marked[0]]]),
                                   atol=1e-12)                          # linear data stay exact
        g = jax.vmap(jax.grad(f))
        for k in (marked[0], marked[-1] + 1):                           # C1 at the step ends
            l1, l2, r1, r2 = g(x[k] + jnp.array([-1e-7, -2e-7, 1e-7, 2e-7]))
            np.testing.assert_allclose(2 * l1 - l2, 2 * r1 - r2, rtol=1e-6)


def test_from_conicity_linear_table():
    t = ContactTable.from_conicity(0.18, r0=0.46, e0=0.75)
    y = jnp.array([-0.004, 0.001, 0.0035])
    p = t.at(y)
    np.testing.assert_allclose(p.delta_r, 2 * 0.18 * y, atol=1e-15)
    np.testing.assert_allclose(p.r_left, 0.46 + 0.18 * y, atol=1e-15)
    np.testing.assert_allclose(p.roll, 0.18 * y / 0.75, atol=1e-15)
    # differentiable in the conicity
    g = jax.grad(lambda lam: ContactTable.from_conicity(lam).at(0.003).delta_r)(0.2)
    np.testing.assert_allclose(g, 0.006, rtol=1e-12)
    with pytest.raises(ValueError, match="lam"):
        ContactTable.from_conicity(-0.1)


def test_bad_inputs_raise_clear_errors():
    w, r = s1002(), uic60()
    with pytest.raises(ValueError, match="wheel"):
        geometry(r, r)
    with pytest.raises(ValueError, match="rail"):
        geometry(w, w)
    with pytest.raises(ValueError, match="n must be"):
        geometry(w, r, n=3)
    with pytest.raises(ValueError, match="gauge point"):
        geometry(w, _crown_rail())
    with pytest.raises(ValueError, match="left, right"):
        geometry((w, w, w), r)


def test_runs_in_float32():
    code = (
        "import jaxrail as jr, numpy as np\n"
        "t = jr.contact.geometry(jr.contact.s1002(), jr.contact.uic60(), n=61, y_max=0.006)\n"
        "assert t.delta_r.dtype == np.float32, t.delta_r.dtype\n"
        "print(float(t.at(0.003).delta_r), float(t.at(0.0015).delta_r))\n"
    )
    env = dict(os.environ, JAXRAIL_X64="0")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    f32 = np.array(out.stdout.split(), float)
    t64 = geometry(s1002(), uic60(), n=61, y_max=0.006)
    f64 = np.array([float(t64.at(0.003).delta_r), float(t64.at(0.0015).delta_r)])
    # float32: Δr within 2 µm of float64 (documented accuracy)
    np.testing.assert_allclose(f32, f64, atol=2e-6)


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_en15302_full_chain_profiles_to_conicity(case, en_profiles):
    """Annex D profiles → geometry → Annex B conicity vs the Annex E reference tanγe (66 rows).

    Same placement as the Δr test (level wheelset, rail_origin 0.750 m, cant 1/20 in the
    data, flange back 1360 mm), table to ±8.5 mm.  Measured worst margins (tolerance −
    |error|): E1 +0.040, E2 +0.013, E4 +0.010 (all rows inside the Annex F band
    ±min(0.05, 0.5·tanγe)).  E3 passes everywhere except at its conicity jump (ŷ = 2.5–2.7
    mm, error up to 0.07), where our contact jump sits ~0.1 mm away from the standard's;
    there it lies inside the wider, amplitude-tolerant band of the file's columns 5–6.
    """
    from jaxrail.contact import equivalent_conicity
    from reference_data import en_reference_conicity

    wheels, rail = en_profiles
    right, left, d_right, d_left = EN_CASES[case]
    t = geometry((wheels[left], wheels[right]), rail, cant=1 / 20, r0=(d_left / 2e3, d_right / 2e3),
                 rail_origin=0.750, y_max=0.0085, n=171, wheelset_roll=False)
    ben = en_reference_conicity(case)
    lam = np.asarray(equivalent_conicity(t, jnp.asarray(ben[:, 0] * 1e-3)))
    ref = ben[:, 1]
    tol = np.where(ref == 0, ben[:, 2], np.minimum(0.05, 0.5 * ref))  # E4 dead zone: file limit 0.010
    inside = np.abs(lam - ref) <= tol + 1e-9
    if case == 3:
        jump = (ben[:, 0] >= 2.45) & (ben[:, 0] <= 2.75)
        assert np.all(inside[~jump])
        assert np.all((lam[jump] <= ben[jump, 4]) & (lam[jump] >= ben[jump, 5]))
    else:
        assert np.all(inside), ben[~inside, 0]


def test_smoothed_contact_is_close_to_rigid_and_differentiable():
    """`smoothing=ε` (soft-minimum contact): close to the rigid result away from jumps, exact gradients.

    Measured (ε = 20 µm, 0.1 mm candidates): Δr(3 mm) within 17 µm of the rigid value;
    d C3 / d(hollow depth) matches central differences to 2e-5 relative.
    """
    w, r = s1002(), uic60()
    kw = dict(n=81, y_max=0.008, smoothing=2e-5, candidate_step=1e-4)
    rigid = geometry(w, r, n=81, y_max=0.008)
    smooth = geometry(w, r, **kw)
    assert abs(float(smooth.at(0.003).delta_r - rigid.at(0.003).delta_r)) < 3e-5
    assert bool(np.all(smooth.converged))
    np.testing.assert_allclose(smooth.delta_r, -smooth.delta_r[::-1], atol=1e-12)

    def dr3(depth):
        return geometry(hollow_wear(w, depth, 0.040, 0.003), r, **kw).delta_r_at(0.003)

    d0, h = 5e-4, 1e-6
    np.testing.assert_allclose(jax.grad(dr3)(d0), (dr3(d0 + h) - dr3(d0 - h)) / (2 * h), rtol=1e-4)
