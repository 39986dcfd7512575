"""Track layout and speed profiles: curvature/cant shape and signs, quasi-static helpers, FD derivatives, vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrail  # noqa: F401
from jaxrail import track as T

R, H, LT, LB, S0 = 300.0, 0.125, 100.0, 200.0, 100.0


@pytest.fixture(scope="module")
def states():
    s = jnp.linspace(0.0, 700.0, 1401)
    out = {}
    for d in ("left", "right"):
        tr = T.curve(R, H, length=LB, transition=LT, direction=d, start=S0, smoothing=5.0)
        out[d] = (tr, s, jax.jit(jax.vmap(lambda x, tr=tr: tr(x)))(s))
    return out


@pytest.mark.parametrize("direction,sign", [("left", 1.0), ("right", -1.0)])
def test_curve_shape_and_sign(states, direction, sign):
    tr, s, st = states[direction]
    s = np.asarray(s)
    k, r = np.asarray(st.curvature), np.asarray(st.roll)
    phi = np.arcsin(H / 1.5)
    body = (s >= S0 + LT + 5.0) & (s <= S0 + LT + LB - 5.0)
    np.testing.assert_allclose(k[body], sign / R, rtol=1e-13)
    np.testing.assert_allclose(r[body], -sign * phi, rtol=1e-13)   # outer rail raised: left curve -> roll < 0
    straight = (s <= S0 - 5.0) | (s >= S0 + 2 * LT + LB + 5.0)
    assert np.all(k[straight] == 0.0) and np.all(r[straight] == 0.0)
    entry = (s >= S0 + 5.0) & (s <= S0 + LT - 5.0)
    np.testing.assert_allclose(k[entry], sign / R * (s[entry] - S0) / LT, rtol=1e-12, atol=1e-15)
    exit_ = (s >= S0 + LT + LB + 5.0) & (s <= S0 + 2 * LT + LB - 5.0)
    np.testing.assert_allclose(r[exit_], -sign * phi * (S0 + 2 * LT + LB - s[exit_]) / LT, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(np.asarray(tr.cant(S0 + LT + LB / 2)), -sign * H, rtol=1e-13)
    assert np.all(np.asarray(st.alignment) == 0.0) and np.all(np.asarray(st.gauge) == 0.0)


def test_derivatives_match_finite_differences(states):
    tr, s, st = states["left"]
    h = 1e-4
    plus = jax.vmap(tr)(s + h)
    minus = jax.vmap(tr)(s - h)
    for f in ("curvature", "roll"):
        fd = (np.asarray(getattr(plus, f)) - np.asarray(getattr(minus, f))) / (2 * h)
        np.testing.assert_allclose(np.asarray(getattr(st, f + "_ds")), fd, atol=1e-9 * np.max(np.abs(fd)) + 1e-14)
    # C1 at the corners: autodiff of curvature_ds equals the analytic second derivative, which is bounded
    d2 = jax.vmap(jax.grad(lambda x: tr(x).curvature_ds))(s)
    np.testing.assert_allclose(np.asarray(d2), np.asarray(tr.curvature_body * tr.profile_d2(s)), atol=1e-15)
    assert np.max(np.abs(np.asarray(d2))) <= 1.5 / (R * LT * 5.0) * 1.001   # 3/(2w) / (R LT)


def test_gradient_in_radius_and_vmap_over_tracks():
    def k_body(radius):
        return T.curve(radius, H, length=LB, transition=LT).curvature_body * 1.0 + \
            T.curve(radius, H, length=LB, transition=LT)(S0 + LT + LB / 2).curvature
    g = jax.grad(k_body)(R)
    np.testing.assert_allclose(g, -2.0 / R**2, rtol=1e-12)
    radii = jnp.array([300.0, 600.0, 1000.0])
    tracks = jax.vmap(lambda r: T.curve(r, 0.15, length=LB, transition=LT, direction="right"))(radii)
    s = jnp.array([50.0, 150.0, 300.0])
    batched = jax.vmap(lambda tr: jax.vmap(tr)(s))(tracks)
    for i, r in enumerate(np.asarray(radii)):
        ref = jax.vmap(T.curve(float(r), 0.15, length=LB, transition=LT, direction="right"))(s)
        np.testing.assert_allclose(np.asarray(batched.curvature[i]), np.asarray(ref.curvature), rtol=1e-14)
        np.testing.assert_allclose(np.asarray(batched.roll[i]), np.asarray(ref.roll), rtol=1e-14)
    # straights and curves share one pytree structure
    both = jax.tree.map(lambda a, b: jnp.stack([a, b]), T.straight(), T.curve(R, H, length=LB, transition=LT))
    k = jax.vmap(lambda tr: tr(S0 + LT + LB / 2).curvature)(both)
    np.testing.assert_allclose(np.asarray(k), [0.0, 1.0 / R], rtol=1e-14)


def test_quasi_static_helpers():
    v = 70 / 3.6   # [Li-yaw]: R300, 125 mm, 70 km/h
    aq = float(T.quasi_static_acceleration(R, H, v))
    np.testing.assert_allclose(aq, v**2 / R - 9.81 * H / 1.5, rtol=1e-14)
    np.testing.assert_allclose(aq, 0.44278807, rtol=1e-7)
    hd = float(T.cant_deficiency(R, H, v))
    np.testing.assert_allclose(hd, 1.5 * aq / 9.81, rtol=1e-13)
    np.testing.assert_allclose(hd, 0.0677046, rtol=1e-5)
    veq = float(T.equilibrium_speed(R, H))
    np.testing.assert_allclose(float(T.cant_deficiency(R, H, veq)), 0.0, atol=1e-15)
    # signed version from the TrackState, for both directions
    for d, sgn in (("left", 1.0), ("right", -1.0)):
        st = T.curve(R, H, length=LB, transition=LT, direction=d)(S0 + LT + LB / 2)
        np.testing.assert_allclose(float(T.track_plane_acceleration(st.curvature, st.roll, v)), sgn * aq,
                                   rtol=1e-13)
    # cant from speed and cant deficiency ([EMU-wear] style)
    tr = T.curve(5000.0, speed=350 / 3.6, cant_deficiency=0.110, length=1000.0, transition=600.0)
    h = float(T.angle_to_cant(-tr.roll_body))
    np.testing.assert_allclose(float(T.cant_deficiency(5000.0, h, 350 / 3.6)), 0.110, rtol=1e-12)
    np.testing.assert_allclose(h, 1.5 * (350 / 3.6) ** 2 / (9.81 * 5000) - 0.110, rtol=1e-12)


def test_curve_validation():
    with pytest.raises(ValueError, match="radius"):
        T.curve(-300.0, H, length=LB, transition=LT)
    with pytest.raises(ValueError, match="direction"):
        T.curve(R, H, length=LB, transition=LT, direction="up")
    with pytest.raises(ValueError, match="exactly one"):
        T.curve(R, length=LB, transition=LT)
    with pytest.raises(ValueError, match="transition"):
        T.curve(R, H, length=LB, transition=0.0)
    with pytest.raises(ValueError, match="smoothing"):
        T.curve(R, H, length=LB, transition=LT, smoothing=60.0)
    with pytest.raises(ValueError, match="cant"):
        T.curve(R, 2.0, length=LB, transition=LT)


# ----------------------------------------------------------------------------- speed profiles
def test_constant_speed():
    p = T.ConstantSpeed(350 / 3.6, s0=10.0)
    t = jnp.linspace(0, 5, 6)
    np.testing.assert_allclose(np.asarray(p.distance(t)), 10.0 + 350 / 3.6 * np.asarray(t), rtol=1e-15)
    assert np.all(np.asarray(p.acceleration(t)) == 0.0)
    with pytest.raises(ValueError, match="ConstantSpeed.v"):
        T.ConstantSpeed(0.0)


def test_linear_speed_decreasing_profile():
    p = T.LinearSpeed(700 / 3.6, -5.56, 100 / 3.6, smoothing=0.5)
    t = jnp.linspace(0.0, 40.0, 4001)
    v = np.asarray(p.speed(t))
    tt = np.asarray(t)
    early = tt < float(p.time_to_floor()) - 0.5 / 5.56
    np.testing.assert_allclose(v[early], 700 / 3.6 - 5.56 * tt[early], rtol=1e-13)
    late = tt > float(p.time_to_floor()) + 0.5 / 5.56
    np.testing.assert_allclose(v[late], 100 / 3.6, rtol=1e-14)
    np.testing.assert_allclose(float(p.time_to_floor()), (700 - 100) / 3.6 / 5.56, rtol=1e-14)
    # distance is the integral of speed, acceleration its derivative
    np.testing.assert_allclose(np.asarray(jax.vmap(jax.grad(p.distance))(t)), v, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(jax.vmap(jax.grad(p.speed))(t)), np.asarray(p.acceleration(t)),
                               atol=1e-12)
    from scipy.integrate import quad
    tf = float(p.time_to_floor())
    speed = jax.jit(lambda x: p.speed(x))
    ref = quad(lambda x: float(speed(x)), 0.0, 40.0, points=[tf - 0.09, tf, tf + 0.09], limit=200)[0]
    np.testing.assert_allclose(float(p.distance(40.0)), ref, rtol=1e-12)
    # gradient w.r.t. v0 before the floor: d s / d v0 = t
    g = jax.grad(lambda v0: T.LinearSpeed(v0, -5.56, 100 / 3.6).distance(5.0))(700 / 3.6)
    np.testing.assert_allclose(float(g), 5.0, rtol=1e-12)
    # a = 0 is exact constant speed
    np.testing.assert_allclose(float(T.LinearSpeed(50.0, 0.0, 10.0).distance(2.0)), 100.0, rtol=1e-14)
    for kw, name in (({"v0": -1.0}, "v0"), ({"v_min": 0.0}, "v_min"), ({"v_min": 300.0}, "v_min"),
                     ({"acceleration": np.nan}, "acceleration")):
        args = {"v0": 700 / 3.6, "acceleration": -5.56, "v_min": 100 / 3.6} | kw
        with pytest.raises(ValueError, match=name):
            T.LinearSpeed(**args)


# ---------------------------------------------------------------------------- paper presets
def test_paper_presets():
    sc = T.r5000_curve()
    h = float(T.angle_to_cant(-sc.track.roll_body))
    np.testing.assert_allclose(h, 1.5 * (350 / 3.6) ** 2 / (9.81 * 5000.0) - 0.110, rtol=1e-12)   # 179.1 mm
    np.testing.assert_allclose(h, 0.17906, atol=1e-5)
    np.testing.assert_allclose(float(T.cant_deficiency(5000.0, h, sc.speed.v)), 0.110, rtol=1e-12)
    sc4 = T.r300_curve()
    mid = sc4.track.start + sc4.track.transition + 0.5 * sc4.track.length
    st = sc4.track(mid)
    np.testing.assert_allclose(float(st.curvature), 1 / 300.0, rtol=1e-13)
    np.testing.assert_allclose(float(T.track_plane_acceleration(st.curvature, st.roll, sc4.speed.v)), 0.4427881,
                               rtol=1e-6)
    os_ = T.operating_scenarios()
    assert list(os_) == ["OS1", "OS2", "OS3", "OS4", "OS5"]
    for name, (radius, v_kmh, cant_mm) in T.OPERATING_SCENARIOS.items():
        tr, v = os_[name].track, os_[name].speed.v
        np.testing.assert_allclose(float(v), v_kmh / 3.6, rtol=1e-14)
        if radius is None:
            assert float(tr.curvature_body) == 0.0
            continue
        np.testing.assert_allclose(float(tr.curvature_body), -1 / radius, rtol=1e-13)    # right-hand curves
        np.testing.assert_allclose(float(tr.cant(tr.start + tr.transition + tr.smoothing + 1.0)), cant_mm / 1e3, rtol=1e-12)
        np.testing.assert_allclose(float(tr.start), 300.0)
        np.testing.assert_allclose(float(tr.transition), 200.0)
        aq = float(T.quasi_static_acceleration(radius, cant_mm / 1e3, v))
        assert 0.98 <= aq <= 1.03, (name, aq)          # paper: a_y,lim = 0.98 m/s^2 (speeds rounded)
    p = T.decreasing_speed_profile()
    np.testing.assert_allclose(float(p.speed(1.0)), 700 / 3.6 - 5.56, rtol=1e-14)
    irr = T.decreasing_speed_irregularity(0)
    np.testing.assert_allclose(float(irr.s[-1] - irr.s[0]), 2 * 700 / 3.6, atol=0.5)


def test_shifted_track_is_the_same_track():
    """`Track.shifted(ds)` (and `Irregularity.shifted`) moves the origin: shifted(ds)(s) ==
    track(s + ds) for the layout and the windowed irregularity, on a negative ``start`` too."""
    irr = T.irregularity("german-high", 400.0, 3)
    tr = T.curve(R, H, length=LB, transition=LT, direction="right", start=12.0, irregularity=irr)
    d = 127.3                                        # past the entry transition's start: start < 0
    sh = tr.shifted(d)
    assert float(sh.start) == pytest.approx(12.0 - d)
    s = jnp.linspace(-20.0, 250.0, 541)
    a = jax.vmap(lambda x: tr(x + d))(s)
    b = jax.vmap(sh)(s)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=0, atol=1e-12)
    assert float(jnp.max(jnp.abs(b.alignment))) > 1e-4          # the irregularity is there
    v, dv = irr.shifted(d)(5.0)
    v0, dv0 = irr(5.0 + d)
    np.testing.assert_allclose(np.asarray(v), np.asarray(v0), atol=1e-15)
    np.testing.assert_allclose(np.asarray(dv), np.asarray(dv0), atol=1e-15)
