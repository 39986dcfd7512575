"""Track irregularities: PSD models, synthesis (Welch PSD, variance), window, spline derivatives, vmap, CSV."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.signal import welch

import jaxrail  # noqa: F401
from jaxrail import track as T
from jaxrail._spline import CubicSpline
from jaxrail.track.spectra import Chinese

CH = T.CHANNELS
#: one jitted evaluator of a track at many s (compiled once per pytree structure and shape)
EVAL = jax.jit(jax.vmap(lambda tr, x: tr(x), in_axes=(None, 0)))


def _long_sample(name, seed=1):
    sp = T.spectrum(name)
    lo, hi = sp.wavelengths
    length = 20000.0 if hi <= 100 else 40 * hi
    s, v = T.sample(sp, length, seed)
    return sp, float(s[1] - s[0]), np.asarray(v)


@pytest.mark.parametrize("name", ["german-low", "german-high", "erri-b176-low", "fra-1", "fra-6", "chinese"])
def test_welch_psd_matches_target(name):
    """Welch PSD of a long sample within ±20 % of the target, in 6 log-spaced bands inside the band."""
    sp, ds, v = _long_sample(name)
    lo, hi = sp.wavelengths
    nper = int(2 ** np.ceil(np.log2(8 * hi / ds)))
    edges = np.geomspace(2 * np.pi / hi * 2, 2 * np.pi / lo / 1.2, 7)
    for i, c in enumerate(CH):
        f, p = welch(v[i], fs=1 / ds, nperseg=nper)
        om, s_om = 2 * np.pi * f, p / (2 * np.pi)          # one-sided, m^2/(rad/m)
        target = np.asarray(sp.psd(c, np.maximum(om, 1e-6)))
        for a, b in zip(edges[:-1], edges[1:]):
            m = (om >= a) & (om < b)
            ratio = np.trapezoid(s_om[m], om[m]) / np.trapezoid(target[m], om[m])
            assert 0.8 < ratio < 1.2, (name, c, a, b, ratio)


@pytest.mark.parametrize("name", ["german-low", "fra-5", "chinese"])
def test_variance_matches_integral(name):
    sp, ds, v = _long_sample(name, seed=7)
    n = v.shape[1]
    lo, hi = sp.wavelengths
    d_om = 2 * np.pi / (n * ds)
    k = np.arange(n // 2 + 1)
    om = k * d_om
    lo_om, hi_om = 2 * np.pi / hi, 2 * np.pi / lo
    width = np.clip(np.minimum(om + d_om / 2, hi_om) - np.maximum(om - d_om / 2, lo_om), 0.0, d_om)
    band = (width > 0) & (k > 0)
    for i, c in enumerate(CH):
        # exact: over the full period the sample variance is sum S_k w_k (harmonic orthogonality)
        riemann = float(np.sum(np.asarray(sp.psd(c, om[band])) * width[band]))
        np.testing.assert_allclose(np.mean(v[i] ** 2), riemann, rtol=1e-9)
        np.testing.assert_allclose(np.mean(v[i]), 0.0, atol=1e-12)
        ref = sp.variance_closed_form(c) if isinstance(sp, Chinese) else float(sp.variance(c))
        np.testing.assert_allclose(np.var(v[i]), ref, rtol=1e-3)


def test_chinese_closed_form_and_published_numbers():
    sp = Chinese()
    for c in CH:
        np.testing.assert_allclose(float(sp.variance(c, n=200001)), sp.variance_closed_form(c), rtol=1e-6)
    # continuity at the published breakpoints (left and right segments nearly equal)
    from jaxrail.track.spectra import _CHINESE
    for c, (brk, a, n) in _CHINESE.items():
        for j, fb in enumerate(brk):
            left, right = a[j] / fb ** n[j], a[j + 1] / fb ** n[j + 1]
            assert abs(left / right - 1) < 0.05, (c, fb, left, right)
    # native value and conversion: S_f(0.1) for level = 1.9784e-2 / 0.1^1.3643 mm^2/(1/m)
    np.testing.assert_allclose(float(sp.psd_f_native("level", 0.1)), 1.9784e-2 / 0.1**1.3643, rtol=1e-14)
    np.testing.assert_allclose(float(sp.psd_f("level", 0.1)), 1e-6 * 1.9784e-2 / 0.1**1.3643, rtol=1e-12)


def test_german_and_fra_formulas():
    g = T.German("high")
    om = 0.3
    base = 0.8246**2 / ((om**2 + 0.0206**2) * (om**2 + 0.8246**2))
    np.testing.assert_allclose(float(g.psd("level", om)), 1.080e-6 * base, rtol=1e-14)
    np.testing.assert_allclose(float(g.psd("alignment", om)), 6.125e-7 * base, rtol=1e-14)
    np.testing.assert_allclose(float(g.psd("cross_level", om)),
                               1.5**2 * 1.080e-6 / 0.75**2 * base * om**2 / (om**2 + 0.438**2), rtol=1e-14)
    f = T.FRA(4)
    np.testing.assert_allclose(float(f.psd("level", om)), 1e-4 * 0.25 * 0.5376 * 0.8245**2 / (om**2 * (om**2 + 0.8245**2)),
                               rtol=1e-14)
    with pytest.raises(ValueError, match="track_class"):
        T.FRA(7)
    with pytest.raises(ValueError, match="unknown spectrum"):
        T.spectrum("german-medium")
    with pytest.raises(ValueError, match="channel"):
        g.psd("twist", om)


def test_reproducible_and_vmap_over_seeds():
    a = T.irregularity("german-low", 300.0, 5)
    b = T.irregularity("german-low", 300.0, jax.random.PRNGKey(5))
    c = T.irregularity("german-low", 300.0, jax.random.key(5))
    np.testing.assert_array_equal(np.asarray(a.values), np.asarray(b.values))
    np.testing.assert_array_equal(np.asarray(a.values), np.asarray(c.values))
    assert not np.allclose(np.asarray(a.values), np.asarray(T.irregularity("german-low", 300.0, 6).values))
    # one channel alone: the same samples as in the full set
    only = T.irregularity("german-low", 300.0, 5, channels=("level",))
    np.testing.assert_array_equal(np.asarray(only.values[1]), np.asarray(a.values[1]))
    assert np.all(np.asarray(only.values[np.array([0, 2, 3])]) == 0.0)
    seeds = jnp.arange(4)
    batch = T.irregularities("german-low", 300.0, seeds)
    s = jnp.array([20.0, 133.3, 250.0])
    tracks = jax.vmap(T.straight)(batch)
    got = jax.jit(jax.vmap(lambda tr: jax.vmap(tr)(s)))(tracks)
    for i in range(4):
        ref = EVAL(T.straight(T.irregularity("german-low", 300.0, i)), s)
        for f in ("alignment", "level_ds", "roll", "gauge"):
            np.testing.assert_allclose(np.asarray(getattr(got, f)[i]), np.asarray(getattr(ref, f)), rtol=1e-12,
                                       atol=1e-18)


def test_harmonic_sum_path():
    s, v = T.sample("erri-b176-low", 389.0, 3, wavelengths=(40.0, 100.0), n_harmonics=30, ds=0.5)
    sp = T.ERRIB176("low")
    om_lo, om_hi = 2 * np.pi / 100, 2 * np.pi / 40
    d_om = (om_hi - om_lo) / 30
    om = om_lo + (np.arange(30) + 0.5) * d_om
    theta = np.asarray(jax.random.uniform(jax.random.split(jax.random.PRNGKey(3), 4)[1], (30,), jnp.float32, 0.0,
                                          2 * np.pi))
    amp = np.sqrt(2 * np.asarray(sp.psd("level", om)) * d_om)
    ss = np.asarray(s)
    ref = (amp[None, :] * np.cos(ss[:, None] * om[None, :] + theta[None, :])).sum(axis=1)
    np.testing.assert_allclose(np.asarray(v[1]), ref, rtol=1e-10, atol=1e-15)


def test_window_and_derivatives():
    irr = T.irregularity("chinese", 400.0, 2, start=100.0, taper=20.0)
    tr = T.curve(1000.0, 0.1, length=200.0, transition=50.0, irregularity=irr, start=150.0)
    s = jnp.linspace(50.0, 560.0, 2041)
    st = EVAL(tr, s)
    ss = np.asarray(s)
    outside = (ss <= 100.0) | (ss >= 500.0)
    for f in ("alignment", "level", "gauge", "alignment_ds", "gauge_ds"):
        assert np.all(np.asarray(getattr(st, f))[outside] == 0.0), f
    # inside the fully weighted section the state equals the spline of the raw samples
    inner = (ss > 121.0) & (ss < 479.0)
    spl = CubicSpline(irr.s, irr.values[1], irr.m[1], uniform=True)(s)
    np.testing.assert_allclose(np.asarray(st.level)[inner], np.asarray(spl)[inner], rtol=1e-13)
    # grid points are interpolated exactly
    k = 400
    np.testing.assert_allclose(float(tr(irr.s[k]).alignment), float(irr.values[0, k]), rtol=1e-12)
    # derivative fields vs central differences of the value fields (incl. tapers)
    h = 1e-4
    p, m = EVAL(tr, s + h), EVAL(tr, s - h)
    for f in ("alignment", "level", "roll", "gauge", "curvature"):
        fd = (np.asarray(getattr(p, f)) - np.asarray(getattr(m, f))) / (2 * h)
        got = np.asarray(getattr(st, f + "_ds"))
        np.testing.assert_allclose(got, fd, atol=1e-6 * np.max(np.abs(fd)) + 1e-15, err_msg=f)
    # autodiff in s agrees with the analytic derivative
    g = jax.jit(jax.vmap(jax.grad(lambda x: tr(x).level)))(s)
    np.testing.assert_allclose(np.asarray(g), np.asarray(st.level_ds), rtol=1e-9, atol=1e-14)
    # roll = cant + cross level / rail distance
    np.testing.assert_allclose(np.asarray(st.roll),
                               np.asarray(tr.roll_body * tr.profile(s)[0])
                               + np.asarray(EVAL(T.straight(irr), s).roll), rtol=1e-12, atol=1e-16)
    # re-windowing: a 100 m section inside, with a 5 m taper
    w = T.window(irr, 200.0, 100.0, taper=5.0)
    vals = EVAL(T.straight(w), s)
    out = (ss <= 200.0) | (ss >= 300.0)
    assert np.all(np.asarray(vals.level)[out] == 0.0) and np.any(np.asarray(vals.level)[~out] != 0.0)
    with pytest.raises(ValueError, match="inside the grid"):
        T.window(irr, 450.0, 100.0)


def test_differentiable_in_values_and_float32():
    irr = T.irregularity("german-low", 300.0, 0)
    g = jax.grad(lambda a: T.straight(irr.scaled(a))(100.0).level)(2.0)
    np.testing.assert_allclose(float(g), float(T.straight(irr)(100.0).level), rtol=1e-12)
    s64, v64 = T.sample("german-low", 300.0, 0)
    s32, v32 = T.sample("german-low", 300.0, 0, dtype=jnp.float32)
    assert v32.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(v32), np.asarray(v64), atol=2e-6 * float(jnp.max(jnp.abs(v64))))


def test_synthesis_validation():
    with pytest.raises(ValueError, match="wavelengths"):
        T.irregularity("german-low", 50.0, 0)            # lambda_max = 80 m > length
    with pytest.raises(ValueError, match="Nyquist"):
        T.irregularity("german-low", 500.0, 0, ds=0.6)
    with pytest.raises(ValueError, match="channels"):
        T.irregularity("german-low", 500.0, 0, channels=("twist",))
    with pytest.raises(ValueError, match="seed"):
        T.irregularity("german-low", 500.0, -1)


def test_csv_round_trip(tmp_path):
    irr = T.irregularity("german-low", 300.0, 4, start=10.0)
    path = tmp_path / "irr.csv"
    T.save_irregularity_csv(irr, path)
    back = T.load_irregularity_csv(path)
    np.testing.assert_allclose(np.asarray(back.s), np.asarray(irr.s), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(back.values), np.asarray(irr.values), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(float(back.taper), 10.0)  # min(10 m, L/10)
    # mm in the file, m inside; a non-uniform file is resampled linearly
    s = np.array([0.0, 0.5, 1.5, 2.0, 3.0])
    data = np.column_stack([s, 2 * s, -s, s**2, np.ones_like(s)])
    p2 = tmp_path / "nonuniform.csv"
    np.savetxt(p2, data, delimiter=",")
    m = T.load_irregularity_csv(p2, ds=0.5)
    np.testing.assert_allclose(np.asarray(m.s), np.arange(7) * 0.5)
    np.testing.assert_allclose(np.asarray(m.values[0]), 1e-3 * np.arange(7) * 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(m.values[2]), 1e-3 * np.interp(np.arange(7) * 0.5, s, s**2), rtol=1e-12)
    bad = tmp_path / "bad.csv"
    np.savetxt(bad, data[:, :4], delimiter=",")
    with pytest.raises(ValueError, match="5 columns"):
        T.load_irregularity_csv(bad)
