"""jaxrail.metrics.safety: the GB/T six-peak rule on exactly 5 / 6 peaks, AP(t), and every
criterion against an independent SciPy/NumPy implementation of the same definition; limits;
vmap over 1000 signals vs a loop; jit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal as ss

import jaxrail  # noqa: F401
from jaxrail.metrics import safety as S

FS = 400.0
DT = 1 / FS
V = 300 / 3.6
Q0 = 65e3
RNG = np.random.default_rng(11)


def half_waves(amps, f=5.0):
    """Alternating half-sines of the given amplitudes (40 samples each at 5 Hz), sampled mid-interval."""
    m = int(FS / (2 * f))
    shape = np.sin(np.pi * (np.arange(m) + 0.5) / m)
    return np.concatenate([a * shape * (-1) ** k for k, a in enumerate(amps)]), shape.max()


def np_peaks(a, m=6, limit=8.0):
    """Independent reference: half-wave peaks by reduceat, AP = min over m consecutive, runs."""
    pos = a >= 0
    starts = np.r_[0, np.flatnonzero(pos[1:] != pos[:-1]) + 1]
    peaks = np.maximum.reduceat(np.abs(a), starts)
    windows = np.lib.stride_tricks.sliding_window_view(peaks, m).min(1) if peaks.size >= m else np.zeros(0)
    value = windows.max() if windows.size else 0.0
    ex = np.r_[False, peaks >= limit, False]
    d = np.flatnonzero(ex[1:] != ex[:-1])
    run = int((d[1::2] - d[0::2]).max()) if d.size else 0
    hw = np.cumsum(np.r_[0, pos[1:] != pos[:-1]])
    j = np.clip(hw - (m - 1) // 2, 0, max(peaks.size - m, 0))
    ap = windows[j] if windows.size else np.zeros(a.size)
    return value, run, peaks, ap


def np_butter(x, cutoff, btype, order=4):
    sos = ss.butter(order, cutoff, btype, fs=FS, output="sos")
    return ss.sosfilt(sos, x, zi=ss.sosfilt_zi(sos) * x[0])[0]


def np_windows(x, window_m, step_m):
    ds = V * DT
    w, s = int(round(window_m / ds)), int(np.floor(step_m / ds + 1e-9))
    return np.array([x[k * s:k * s + w].mean() for k in range((x.size - w) // s + 1)])


def hunting(n, amp, f=6.0, noise=0.5, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    return amp * np.sin(2 * np.pi * f * t) * np.exp(-((t - t[-1] / 2) / 2.0) ** 2) + rng.normal(0, noise, n)


# ----------------------------------------------------------------------------- GB/T 5599 six peaks
@pytest.mark.parametrize("series", [True, False])
def test_exactly_five_vs_six_peaks(series):
    five, c = half_waves([5, 5, 5] + [10] * 5 + [5, 5, 5])
    six, _ = half_waves([5, 5, 5] + [10] * 6 + [5, 5])
    r5 = S.six_peak_criterion(five, series=series)
    r6 = S.six_peak_criterion(six, series=series)
    assert bool(r5.passed) and not bool(r6.passed)
    assert int(r5.longest_run) == 5 and int(r6.longest_run) == 6
    np.testing.assert_allclose(float(r5.value), 5 * c, rtol=1e-14)   # best 6-run holds one 5
    np.testing.assert_allclose(float(r6.value), 10 * c, rtol=1e-14)
    assert int(r5.n_half_waves) == 11 and int(r6.n_half_waves) == 11
    broken, _ = half_waves([10] * 5 + [7.9] + [10] * 5)  # ten peaks above 8, never six in a row
    rb = S.six_peak_criterion(broken, series=series)
    assert bool(rb.passed) and int(rb.longest_run) == 5
    np.testing.assert_allclose(float(rb.value), 7.9 * c, rtol=1e-14)
    exact, _ = half_waves([8.0 / c] * 6)  # "reaches": peaks exactly at the limit are unstable
    assert not bool(S.six_peak_criterion(exact, series=series).passed)


def test_ap_series_and_peaks():
    amps = [2, 4, 9, 9, 12, 9, 9, 9, 3, 2]
    x, c = half_waves(amps)
    r = S.six_peak_criterion(x)
    np.testing.assert_allclose(np.asarray(r.peaks)[:10], np.array(amps) * c, rtol=1e-14)
    assert np.all(np.asarray(r.peaks)[10:] == 0)
    value, run, peaks, ap = np_peaks(x)
    np.testing.assert_allclose(np.asarray(r.ap), ap, rtol=1e-14)
    np.testing.assert_allclose(float(r.value), 9 * c, rtol=1e-14)  # AP = min of six consecutive peaks
    np.testing.assert_allclose(float(np.max(r.ap)), float(r.value), rtol=1e-14)
    # fewer half-waves than n_peaks: AP = 0, stable
    short = S.six_peak_criterion(half_waves([20, 20, 20])[0])
    assert float(short.value) == 0.0 and bool(short.passed) and np.all(np.asarray(short.ap) == 0)
    # drop_edges ignores the record-truncated first and last half-waves
    x2, _ = half_waves([20] + [9] * 6 + [20])
    d = S.six_peak_criterion(x2, drop_edges=True)
    assert int(d.n_half_waves) == 6
    np.testing.assert_allclose(float(d.value), 9 * c, rtol=1e-14)
    d2 = S.six_peak_criterion(x2, drop_edges=True, series=False)
    assert float(d2.value) == float(d.value) and int(d2.n_half_waves) == 6


@pytest.mark.parametrize("seed", range(6))
def test_gbt5599_vs_numpy(seed):
    amp = [4.0, 9.0, 12.0, 6.0, 15.0, 8.5][seed]
    acc = hunting(6000, amp, f=[3.0, 6.0, 9.0, 4.5, 7.0, 5.0][seed], seed=seed)
    r = S.gbt5599_stability(acc, DT)
    fa = np_butter(acc, (0.5, 10.0), "bandpass")
    value, run, peaks, ap = np_peaks(fa)
    np.testing.assert_allclose(float(r.value), value, rtol=1e-10)
    assert int(r.longest_run) == run and bool(r.passed) == (value < 8.0)
    # the half-wave bookkeeping on the very same filtered samples (a sample within ~1e-13 of
    # zero -- the steady-state start is one -- may change sign between implementations)
    fj = np.asarray(S.butter_filter(jnp.asarray(acc), DT, (0.5, 10.0), "bandpass"))
    value, run, peaks, ap = np_peaks(fj)
    assert int(r.n_half_waves) == peaks.size and int(r.longest_run) == run
    np.testing.assert_allclose(np.asarray(r.peaks)[:peaks.size], peaks, rtol=1e-14)
    np.testing.assert_allclose(np.asarray(r.ap), ap, rtol=1e-14)
    fast = S.gbt5599_stability(acc, DT, series=False)
    assert float(fast.value) == float(r.value) and int(fast.longest_run) == run and fast.ap is None
    np.testing.assert_allclose(float(S.a_high(acc, DT)), np.percentile(np.abs(fa), 99.85), rtol=1e-10)
    np.testing.assert_allclose(float(S.a_high(acc, DT, q=100.0)), np.max(np.abs(fa)), rtol=1e-10)


# ----------------------------------------------------------------------------- EN 14363
def test_en14363_limits():
    np.testing.assert_allclose(float(S.en14363_force_limit(Q0)), 0.5 * (10e3 + 2 * Q0 / 3))
    np.testing.assert_allclose(float(S.en14363_force_limit(Q0)), 26666.666666666668)
    np.testing.assert_allclose(float(S.en14363_acceleration_limit(2400.0)), 0.5 * (12 - 2.4 / 5))


@pytest.mark.parametrize("quantity", ["force", "acceleration"])
def test_en14363_vs_numpy(quantity):
    n = 8000
    x = hunting(n, 2e4 if quantity == "force" else 6.0, f=3.5, noise=2e3 if quantity == "force" else 0.8)
    kw = dict(static_wheel_load=Q0) if quantity == "force" else dict(bogie_mass=2400.0)
    r = S.en14363_stability(x, DT, speed=V, f0=3.5, quantity=quantity, **kw)
    rms = np.sqrt(np_windows(np_butter(x, (1.5, 5.5), "bandpass") ** 2, 100.0, 10.0))
    assert r.series.shape == rms.shape == ((n - 480) // 48 + 1,)
    np.testing.assert_allclose(np.asarray(r.series), rms, rtol=1e-10)
    np.testing.assert_allclose(float(r.value), rms.max(), rtol=1e-10)
    lim = 0.5 * (10e3 + 2 * Q0 / 3) if quantity == "force" else 0.5 * (12 - 2.4 / 5)
    np.testing.assert_allclose(float(r.limit), lim)
    assert bool(r.passed) == (rms.max() <= lim)


def test_en14363_steady_sine():
    n = 12000
    t = np.arange(n) * DT
    f = 10 / 3  # four periods per 100 m window (480 samples at 300 km/h): the window rms is steady
    r = S.en14363_stability(3e3 * np.sin(2 * np.pi * f * t), DT, speed=V, f0=3.5, static_wheel_load=Q0)
    _, h = ss.sosfreqz(ss.butter(4, (1.5, 5.5), "bandpass", fs=FS, output="sos"), worN=[f], fs=FS)
    steady = np.asarray(r.series)[60:]  # after the filter's start-up (~6 s)
    np.testing.assert_allclose(steady, 3e3 * abs(h[0]) / np.sqrt(2), rtol=1e-6)
    assert bool(r.passed) and abs(float(r.ratio) - float(r.value) / 26666.666666666668) < 1e-12


# ----------------------------------------------------------------------------- quasi-static forces
def test_track_shift_force_vs_numpy():
    x = hunting(8000, 3e4, f=4.0, noise=4e3, seed=3) + 3e3
    r = S.track_shift_force(x, DT, speed=V, static_wheel_load=Q0)
    m = np_windows(np_butter(x, 20.0, "lowpass"), 2.0, 0.5)
    np.testing.assert_allclose(np.asarray(r.series), m, rtol=1e-10, atol=1e-8)
    ref = max(abs(np.percentile(m, 99.85)), abs(np.percentile(m, 0.15)))
    np.testing.assert_allclose(float(r.value), ref, rtol=1e-10)
    np.testing.assert_allclose(float(r.limit), 10e3 + 2 * Q0 / 3)
    freight = S.track_shift_force(x, DT, speed=V, static_wheel_load=Q0, alpha=0.85)
    np.testing.assert_allclose(float(freight.limit), 0.85 * (10e3 + 2 * Q0 / 3))


def test_derailment_and_unloading():
    n = 8000
    t = np.arange(n) * DT
    Q = Q0 * np.ones(n)
    r = S.derailment_coefficient(-0.4 * Q, Q, DT, speed=V)  # sign of Y does not matter
    np.testing.assert_allclose(float(r.value), 0.4, rtol=1e-12)
    assert bool(r.passed) and float(r.limit) == 0.8
    Y, Qn = hunting(n, 4e4, f=2.0, noise=3e3, seed=5), Q0 + RNG.normal(0, 5e3, n)
    r = S.derailment_coefficient(Y, Qn, DT, speed=V)
    m = np_windows(np_butter(Y / Qn, 20.0, "lowpass"), 2.0, 0.5)
    np.testing.assert_allclose(float(r.value), max(abs(np.percentile(m, 99.85)), abs(np.percentile(m, 0.15))),
                               rtol=1e-10)
    Qs = Q0 * (1 - 0.3 * np.sin(2 * np.pi * 1.0 * t))
    u = S.wheel_unloading(Qs, DT, static_load=Q0)
    np.testing.assert_allclose(float(u.value), np.max((Q0 - np_butter(Qs, 20.0, "lowpass")) / Q0), rtol=1e-10)
    assert abs(float(u.value) - 0.3) < 1e-3 and bool(u.passed)
    u_mean = S.wheel_unloading(Qs, DT)  # Q0 = the record mean
    np.testing.assert_allclose(float(u_mean.value), float(u.value), rtol=1e-6)
    h = S.wheelset_lateral_force(Y, DT, axle_load=2 * Q0)
    np.testing.assert_allclose(float(h.value), np.max(np.abs(Y)))
    np.testing.assert_allclose(float(h.limit), 10e3 + 2 * Q0 / 3)
    h15 = S.wheelset_lateral_force(Y, DT, axle_load=2 * Q0, a=15e3)  # [Li-yaw]: 15 + P0/3
    np.testing.assert_allclose(float(h15.limit), 15e3 + 2 * Q0 / 3)


def test_errors():
    x = np.zeros(4000)
    with pytest.raises(ValueError, match="static_wheel_load"):
        S.en14363_stability(x, DT, speed=V, f0=3.5)
    with pytest.raises(ValueError, match="bogie_mass"):
        S.en14363_stability(x, DT, speed=V, f0=3.5, quantity="acceleration")
    with pytest.raises(ValueError, match="f0"):
        S.en14363_stability(x, DT, speed=V, f0=1.5, static_wheel_load=Q0)
    with pytest.raises(ValueError, match="quantity"):
        S.en14363_stability(x, DT, speed=V, f0=3.5, quantity="displacement", static_wheel_load=Q0)
    with pytest.raises(ValueError, match="static"):
        jax.jit(lambda v, s: S.track_shift_force(s, DT, speed=v, static_wheel_load=Q0).value)(V, x)
    with pytest.raises(ValueError, match="axle_load"):
        S.wheelset_lateral_force(x, DT)


# ----------------------------------------------------------------------------- vmap / jit
def test_vmap_1000_equals_loop():
    n = 2000
    xs = jnp.asarray(np.stack([hunting(n, a, f=f, seed=i) for i, (a, f) in
                               enumerate(zip(RNG.uniform(0, 15, 1000), RNG.uniform(2.5, 9, 1000)))]))

    def one(x):
        g = S.gbt5599_stability(x, DT)
        gf = S.gbt5599_stability(x, DT, series=False)
        e = S.en14363_stability(x, DT, speed=V, f0=3.5, quantity="acceleration", bogie_mass=2400.0, window=50.0)
        ts = S.track_shift_force(1e3 * x, DT, speed=V, static_wheel_load=Q0)
        return jnp.stack([g.value, gf.value, g.longest_run.astype(x.dtype), jnp.max(g.ap), e.value, ts.value,
                          S.a_high(x, DT), S.derailment_coefficient(x, 10 + x ** 2, DT, speed=V).value])

    batched = np.asarray(jax.jit(jax.vmap(one))(xs))
    single = jax.jit(one)
    loop = np.stack([np.asarray(single(x)) for x in xs])
    np.testing.assert_allclose(batched, loop, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.asarray(one(xs[0])), loop[0], rtol=1e-10, atol=1e-12)
    assert 0 < np.mean(loop[:, 0] >= 8.0) < 1  # the population holds stable and unstable runs
    # results vmap as modules too
    res = jax.vmap(lambda x: S.gbt5599_stability(x, DT, series=False))(xs[:10])
    assert res.value.shape == (10,) and res.passed.dtype == jnp.bool_
