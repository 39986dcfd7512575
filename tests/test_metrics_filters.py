"""jaxrail.metrics.filters: Butterworth vs scipy.signal, EN 12299 weightings vs the closed
forms of REFERENCES.md §6.2, sliding windows / percentiles / resampling vs NumPy, vmap, jit."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal as ss

import jaxrail  # noqa: F401
from jaxrail.metrics import filters as F

FS = 400.0
RNG = np.random.default_rng(7)
X = RNG.normal(size=3001)  # odd length: exercises the block filter's padded last block

CASES = [(order, bt, cut) for order in (1, 2, 3, 4, 5)
         for bt, cut in (("lowpass", 20.0), ("highpass", 0.5), ("bandpass", (0.5, 10.0)),
                         ("bandpass", (1.5, 5.5)), ("bandpass", (1.0, 150.0)))]
FILTER_CASES = [(1, "lowpass", 20.0), (2, "highpass", 0.5), (3, "bandpass", (0.5, 10.0)), (4, "bandpass", (0.5, 10.0)),
                (4, "lowpass", 20.0), (5, "bandpass", (1.5, 5.5)), (4, "bandpass", (1.0, 150.0)), (5, "highpass", 0.5)]


# ----------------------------------------------------------------------------- Butterworth
@pytest.mark.parametrize("order,btype,cutoff", CASES)
def test_butter_response_vs_scipy(order, btype, cutoff):
    f = np.linspace(0.01, FS / 2 - 0.01, 2000)
    ref = ss.butter(order, cutoff, btype, fs=FS, output="sos")
    _, h_ref = ss.sosfreqz(ref, worN=f, fs=FS)
    h = np.asarray(F.sos_response(F.butter_sos(order, cutoff, FS, btype), f, FS))
    assert np.max(np.abs(h - h_ref)) < 1e-10


@pytest.mark.parametrize("order,btype,cutoff", FILTER_CASES)
def test_sosfilt_and_filtfilt_vs_scipy(order, btype, cutoff):
    sos = F.butter_sos(order, cutoff, FS, btype)
    ref = ss.butter(order, cutoff, btype, fs=FS, output="sos")
    yr = ss.sosfilt(ref, X)
    scale = np.max(np.abs(yr))
    for method in ("block", "scan"):
        y = np.asarray(F.sosfilt(sos, X, method=method))
        assert np.max(np.abs(y - yr)) < 1e-10 * scale, method
    # steady-state start (the butter_filter default) = scipy with zi = sosfilt_zi * x[0]
    y = np.asarray(F.butter_filter(X + 3.0, 1 / FS, cutoff, btype, order=order))
    yr = ss.sosfilt(ref, X + 3.0, zi=ss.sosfilt_zi(ref) * (X[0] + 3.0))[0]
    assert np.max(np.abs(y - yr)) < 1e-10 * np.max(np.abs(yr))
    y2 = np.asarray(F.butter_filter(X, 1 / FS, cutoff, btype, order=order, zero_phase=True))
    yr2 = ss.sosfiltfilt(ref, X)
    assert np.max(np.abs(y2 - yr2)) < 1e-10 * np.max(np.abs(yr2))


def test_sosfilt_state_and_zero_init():
    sos = F.butter_sos(4, (0.5, 10.0), FS, "bandpass")
    y, zf = F.sosfilt(sos, X[:2048], return_state=True)  # multiple of the block: block path
    y2, zf2 = F.sosfilt(sos, X[:2048], method="scan", return_state=True)
    np.testing.assert_allclose(np.asarray(zf), np.asarray(zf2), atol=1e-12)
    # continuing from the returned state = filtering the whole signal in one go
    y_rest = F.sosfilt(sos, X[2048:], zf)
    np.testing.assert_allclose(np.concatenate([np.asarray(y), np.asarray(y_rest)]), np.asarray(F.sosfilt(sos, X)),
                               atol=1e-12)
    y0 = F.butter_filter(X, 1 / FS, 20.0, init="zero")
    np.testing.assert_allclose(np.asarray(y0), ss.sosfilt(ss.butter(4, 20.0, fs=FS, output="sos"), X), atol=1e-12)


def test_butter_traced_cutoff_vmap_grad():
    f0s = jnp.linspace(2.5, 6.0, 8)
    band = jax.vmap(lambda f0: F.butter_sos(4, (f0 - 2, f0 + 2), FS, "bandpass"))(f0s)
    for i, f0 in enumerate(np.asarray(f0s)):
        _, h = ss.sosfreqz(ss.butter(4, (f0 - 2, f0 + 2), "bandpass", fs=FS, output="sos"), worN=[1.0, 3.0, 7.0], fs=FS)
        np.testing.assert_allclose(np.asarray(F.sos_response(band[i], [1.0, 3.0, 7.0], FS)), h, atol=1e-10)
    # d/d f0 of the filtered signal's energy matches central differences
    x = jnp.asarray(X[:800])
    e = jax.jit(lambda f0: jnp.sum(F.butter_filter(x, 1 / FS, (f0 - 2.0, f0 + 2.0), "bandpass") ** 2))
    g = float(jax.jit(jax.grad(e))(4.0))
    h = 1e-5
    fd = (float(e(4.0 + h)) - float(e(4.0 - h))) / (2 * h)
    assert abs(g - fd) < 1e-6 * abs(fd)


def test_butter_errors():
    with pytest.raises(ValueError, match="cutoff"):
        F.butter_sos(4, 250.0, FS)
    with pytest.raises(ValueError, match="low < high"):
        F.butter_sos(4, (10.0, 5.0), FS, "bandpass")
    with pytest.raises(ValueError, match="order"):
        F.butter_sos(0, 10.0, FS)
    with pytest.raises(ValueError, match="btype"):
        F.butter_sos(2, 10.0, FS, "notch")
    with pytest.raises(ValueError, match="1-D"):
        F.sosfilt(F.butter_sos(2, 10.0, FS), np.zeros((2, 10)))


# ----------------------------------------------------------------------------- weightings
def closed_form(name, f):
    """REFERENCES.md §6.2, typed independently: W = H_h H_l H_t H_s, s = j 2 pi f."""
    table = {  # f1, f2, f3, f4, Q4, f5, Q5, f6, Q6, K
        "Wb": (0.4, 100, 16, 16, 0.55, 2.5, 0.9, 4, 0.95, 1.024),
        "Wd": (0.4, 100, 2, 2, 0.63, None, None, None, None, 1.0),
        "Wc": (0.4, 100, 8, 8, 0.63, None, None, None, None, 1.0),
        "Wk": (0.4, 100, 12.5, 12.5, 0.63, 2.37, 0.91, 3.35, 0.91, 1.0),
        "Wb_env": (0.4, 100, 16, 16, 0.63, 2.5, 0.8, 4, 0.8, None),
    }
    f1, f2, f3, f4, Q4, f5, Q5, f6, Q6, K = table[name]
    s = 2j * np.pi * np.asarray(f, float)
    w = lambda fi: 2 * np.pi * fi  # noqa: E731
    q = 1 / math.sqrt(2)
    Hh = 1 / (1 + w(f1) / (q * s) + (w(f1) / s) ** 2)
    Hl = 1 / (1 + s / (q * w(f2)) + (s / w(f2)) ** 2)
    Ht = (1.0 if K is None else K) * (1 + s / w(f3)) / (1 + s / (Q4 * w(f4)) + (s / w(f4)) ** 2)
    if f5 is None:
        return Hh * Hl * Ht
    num = 1 + s / (Q5 * w(f5)) + (s / w(f5)) ** 2
    den = 1 + s / (Q6 * w(f6)) + (s / w(f6)) ** 2
    step = num / den * (0.4 if K is None else (w(f5) / w(f6)) ** 2)  # ENV: 0.4 on the numerator
    return Hh * Hl * Ht * step


@pytest.mark.parametrize("name", ["Wb", "Wb_env", "Wc", "Wd", "Wk"])
def test_weighting_vs_closed_form(name):
    f = np.geomspace(0.5, 63.0, 400)
    h = np.asarray(F.weighting(name, f))
    ref = closed_form(name, f)
    assert np.max(np.abs(np.abs(h) / np.abs(ref) - 1)) < 1e-6
    assert np.max(np.abs(h - ref) / np.abs(ref)) < 1e-6  # phase too


def test_weighting_properties():
    f = np.geomspace(0.5, 63.0, 2000)
    wb, env = np.abs(np.asarray(F.weighting("Wb", f))), np.abs(np.asarray(F.weighting("Wb_env", f)))
    gap = np.max(np.abs(wb / env - 1) + np.abs(env / wb - 1)) / 2
    assert 0.11 < gap < 0.15  # "differ by up to about 13 %" (REFERENCES.md §6.2)
    # both variants ~0.4 at low frequency: 1.024 (f5/f6)^2 = 0.4 vs the ENV factor 0.4
    np.testing.assert_allclose(1.024 * (2.5 / 4) ** 2, 0.4, rtol=1e-12)
    assert abs(complex(F.weighting("Wd", 0.0))) == 0.0
    with pytest.raises(ValueError, match="unknown weighting"):
        F.weighting("Wx", 1.0)


@pytest.mark.parametrize("name", ["Wb", "Wb_env", "Wd"])
def test_weighting_sos_vs_scipy_bilinear(name):
    """scipy.signal.bilinear (no pre-warping) per analog factor, and of the whole polynomial (comfpy's way)."""
    f = np.geomspace(0.5, 63.0, 200)
    h = np.asarray(F.sos_response(F.weighting_sos(name, FS), f, FS))
    h_sec = np.ones_like(h)
    b, a = np.array([1.0]), np.array([1.0])
    for num, den in F._analog_biquads(name):
        bz, az = ss.bilinear(num[::-1], den[::-1], fs=FS)  # descending powers of s
        h_sec = h_sec * ss.freqz(bz, az, worN=f, fs=FS)[1]
        b, a = np.convolve(b, num[::-1]), np.convolve(a, den[::-1])
    assert np.max(np.abs(h - h_sec) / np.abs(h_sec)) < 1e-10
    # one 8th-order polynomial loses digits at 0.4 Hz / 400 Hz (the sections do not)
    h_poly = ss.freqz(*ss.bilinear(b, a, fs=FS), worN=f, fs=FS)[1]
    assert np.max(np.abs(h - h_poly) / np.abs(h_poly)) < 1e-5


def test_apply_weighting_on_bin_sine():
    n, dt = 4000, 1 / FS
    t = np.arange(n) * dt
    for f0 in (1.0, 4.0, 16.0):  # integer number of periods: exact on the FFT grid
        y = np.asarray(F.apply_weighting(0.7 * np.sin(2 * np.pi * f0 * t), dt, "Wb"))
        h = complex(F.weighting("Wb", f0))
        np.testing.assert_allclose(y, 0.7 * abs(h) * np.sin(2 * np.pi * f0 * t + np.angle(h)), atol=1e-12)
    # causal digital weighting: close to the analog response in the comfort band
    x = np.sin(2 * np.pi * 1.0 * t)
    iir = np.asarray(F.apply_weighting(x, dt, "Wd", method="iir"))[n // 2:]
    fft = np.asarray(F.apply_weighting(x, dt, "Wd"))[n // 2:]
    assert abs(np.sqrt(np.mean(iir ** 2)) / np.sqrt(np.mean(fft ** 2)) - 1) < 2e-3
    np.testing.assert_allclose(np.asarray(F.fft_filter(X, dt, lambda f: jnp.ones_like(f))), X, atol=1e-12)


# ----------------------------------------------------------------------------- windows, percentiles
@pytest.mark.parametrize("window,step", [(10, 2), (5, 5), (2000, 2000), (500, 50), (7, 3), (200, 1), (1, 1),
                                         (3001, 1), (100, 100)])
def test_sliding_mean_rms_vs_numpy(window, step):
    nw = (X.size - window) // step + 1
    frames = np.array([X[k * step:k * step + window] for k in range(nw)])
    np.testing.assert_allclose(np.asarray(F.sliding_mean(X, window, step)), frames.mean(1), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(np.asarray(F.sliding_rms(X, window, step)), np.sqrt((frames ** 2).mean(1)),
                               rtol=1e-12)
    np.testing.assert_allclose(np.asarray(F.frames(X, window, step)), frames)


def test_sliding_errors_and_smooth_rms():
    with pytest.raises(ValueError, match="longer than the signal"):
        F.sliding_mean(X[:5], 6, 1)
    assert float(F.sliding_rms(np.zeros(10), 5, 5)[0]) == 0.0
    g = jax.grad(lambda x: F.sliding_rms(x, 5, 5, eps=1e-3).sum())(jnp.zeros(10))
    assert np.all(np.isfinite(np.asarray(g)))
    assert F.window_samples(100.0, 83.3333 / 400) == 480


@pytest.mark.parametrize("n", [1, 2, 5, 7, 100, 1000, 3997, 8000])
def test_percentile_vs_numpy(n):
    x = RNG.normal(size=n)
    for q in (0.0, 0.15, 5.0, 50.0, 95.0, 99.85, 100.0, (0.15, 99.85), [95.0, 0.15, 100.0]):
        np.testing.assert_allclose(np.asarray(F.percentile(x, q)), np.percentile(x, q), rtol=1e-14, atol=1e-16)
    ties = np.round(x, 1)  # many ties (the selection counts copies)
    for q in (0.15, 99.85, 100.0, 0.0):
        np.testing.assert_allclose(np.asarray(F.percentile(ties, q)), np.percentile(ties, q), rtol=1e-14)
    const = np.full(n, 2.5)
    assert float(F.percentile(const, 99.85)) == 2.5


def test_percentile_gradient_and_traced_q():
    x = jnp.asarray(RNG.normal(size=500))
    g = jax.grad(lambda v: F.percentile(v, 99.85))(x)
    gr = jax.grad(lambda v: jnp.percentile(v, 99.85))(x)
    np.testing.assert_allclose(np.asarray(g), np.asarray(gr), atol=1e-12)
    qs = jnp.array([10.0, 50.0, 90.0])
    np.testing.assert_allclose(np.asarray(jax.vmap(lambda q: F.percentile(x, q))(qs)),
                               np.percentile(np.asarray(x), [10, 50, 90]), rtol=1e-12)


def test_resampling_vs_numpy():
    t = np.linspace(0, 10, 1001)
    s = 30 * t + 2 * t ** 2  # accelerating
    x = np.sin(t)
    xs, grid = F.to_distance(x, s, 0.5)
    assert grid.shape[0] == int(np.floor((s[-1] - s[0]) / 0.5)) + 1
    np.testing.assert_allclose(np.asarray(xs), np.interp(np.asarray(grid), s, x), atol=1e-14)
    back = F.to_time(xs, grid, s[:-1])
    assert np.max(np.abs(np.asarray(back) - x[:-1])) < 1e-3
    f = jax.jit(lambda x_, s_: F.to_distance(x_, s_, 0.5, n=100)[0])
    assert f(x, s).shape == (100,)
    with pytest.raises(ValueError, match="static n"):
        jax.jit(lambda x_, s_: F.to_distance(x_, s_, 0.5)[0])(x, s)


# ----------------------------------------------------------------------------- vmap / jit
def test_vmap_1000_equals_loop():
    xs = jnp.asarray(RNG.normal(size=(1000, 256)))
    sos = F.butter_sos(4, (0.5, 10.0), FS, "bandpass")

    def one(x):
        return jnp.concatenate([F.sosfilt(sos, x)[-3:], F.sliding_rms(x, 64, 16), F.percentile(x, (0.15, 99.85)),
                                F.apply_weighting(x, 1 / FS, "Wd")[:3]])

    batched = np.asarray(jax.jit(jax.vmap(one))(xs))
    single = jax.jit(one)
    loop = np.stack([np.asarray(single(x)) for x in xs])
    # (batched and single matrix products may sum in a different order: ~1e-13)
    np.testing.assert_allclose(batched, loop, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.asarray(one(xs[0])), loop[0], rtol=1e-10, atol=1e-12)  # eager == jit
