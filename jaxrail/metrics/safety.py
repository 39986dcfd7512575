"""Running safety and stability criteria: EN 14363 running stability, track
shift force, derailment coefficient, wheel unloading and wheelset lateral
force; GB/T 5599 six-peak stability with [Loco-hunting]'s AP(t); [EMU-wear]'s A_high.

Each criterion returns a small ``equinox.Module`` with ``value``, ``limit``
and ``passed`` (plus the processed series the value was taken from), all
arrays, so results can be ``vmap``-ed over a population.  Forces are in N,
masses in kg, accelerations in m/s^2 (SI inside; the standards' kN and t
formulas are converted).

What is sourced and what is a default (REFERENCES.md §6.3)
----------------------------------------------------------
Sourced (GENSYS documentation): the EN 14363 processing -- ΣY band-pass
f0 ± 2 Hz then a moving rms; (ΣY)2m and (Y/Q)2m low-pass at 20 Hz, a 2 m
moving mean every 0.5 m, judged by the 0.15 % / 99.85 % percentiles.
**Unverified, defaults and parameters here:** every numeric limit --
ΣY_rms,lim = ½(10 + 2Q0/3) kN, ÿ+_rms,lim = ½(12 − m_b/5) m/s² (100 m
window, ≤ 10 m step), (ΣY)2m,lim = α(10 + 2Q0/3) kN, Y/Q ≤ 0.8, ΔQ/Q ≤ 0.8
(0.65 quasi-static), H ≤ 10 + P0/3 kN ([Li-yaw] uses 15 + P0/3), and the
whole GB/T 5599 criterion (0.5–10 Hz band-pass, six consecutive peaks ≥ 8
m/s²).  The Butterworth order (``order=4``, SciPy's N; a band-pass then has 8
poles) and causal filtering (``zero_phase=False``) are this library's choices.

Peaks (GB/T 5599, [Loco-hunting])
---------------------------
The filtered acceleration is cut into half-waves at its sign changes (a
sample >= 0 counts as positive); the peak of a half-wave is its largest
|a|.  The signal is unstable when ``n_peaks`` (6) consecutive half-wave peaks
reach or exceed the limit (8 m/s²).  AP over a run of six consecutive peaks
is their minimum; AP(t) takes the six peaks centred on the half-wave
containing t (two before, three after; clipped to the record), and the
criterion value is max_t AP(t): unstable iff max AP >= limit.  Half-waves
cut by the record ends are counted as they are (``drop_edges=True`` ignores
them).

Distance windows
----------------
The EN 14363 windows are lengths along the track: with a constant ``speed``
[m/s] a window of L metres is round(L / (speed dt)) samples, and the step is
floor(step / (speed dt)) samples (so it never exceeds the requested step).
These criteria assume a constant speed over the record (the test condition
of both standards).  For a record with varying speed, evaluate it in pieces
of near-constant speed, or resample to distance (`jaxrail.metrics.filters.to_distance`)
and filter in wavelength instead; the Hz-defined filters are then only approximate.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from jaxrail.metrics.filters import (butter_filter, check_dt, check_signal, nan_unless_finite, percentile,
                                     sliding_mean, sliding_rms, window_samples)

__all__ = [
    "Assessment",
    "PeakStability",
    "half_wave_peaks",
    "six_peak_criterion",
    "gbt5599_stability",
    "a_high",
    "en14363_stability",
    "en14363_force_limit",
    "en14363_acceleration_limit",
    "track_shift_force",
    "derailment_coefficient",
    "wheel_unloading",
    "wheelset_lateral_force",
    "GBT5599_LIMIT",
]

#: GB/T 5599 frame-acceleration peak limit [m/s^2] (unverified default).
GBT5599_LIMIT = 8.0


class Assessment(eqx.Module):
    """Result of a criterion: ``value`` against ``limit``; ``passed = value <= limit``.

    ``series`` is the processed signal the value was taken from (e.g. the
    sliding rms of EN 14363, the 2 m sliding mean of (ΣY)2m).
    """

    value: Array
    limit: Array
    passed: Array
    series: Array

    @property
    def ratio(self) -> Array:
        """value / limit (< 1 passes)."""
        return self.value / self.limit


class PeakStability(eqx.Module):
    """GB/T 5599 six-peak result (see the module docstring).

    Attributes:
        value: max_t AP(t) [m/s^2].
        limit: the peak limit [m/s^2].
        passed: ``value < limit`` (unstable when n_peaks consecutive peaks reach the limit).
        ap: AP(t), one value per sample [m/s^2] (None with ``series=False``).
        peaks: half-wave peak magnitudes in order, zero-padded to the signal length
            (None with ``series=False``).
        n_half_waves: number of half-waves (valid entries of ``peaks``).
        longest_run: longest run of consecutive peaks >= limit.
    """

    value: Array
    limit: Array
    passed: Array
    ap: Array | None
    peaks: Array | None
    n_half_waves: Array
    longest_run: Array


def _assess(value, limit, series, strict=False) -> Assessment:
    value = jnp.asarray(value)
    limit = jnp.asarray(limit, dtype=value.dtype)
    passed = value < limit if strict else value <= limit
    return Assessment(value=value, limit=limit, passed=passed, series=series)


def _lowpass(x, dt, fc, order, zero_phase):
    return x if fc is None else butter_filter(x, dt, fc, "lowpass", order=order, zero_phase=zero_phase)


def _two_sided(series, q):
    lo, hi = q
    return jnp.maximum(jnp.abs(percentile(series, hi)), jnp.abs(percentile(series, lo)))


def _check_1d(x, name):
    return check_signal(x, name)


def _distance_windows(speed, dt, window, step):
    check_dt(dt)
    try:
        ds = float(speed) * float(dt)
    except (TypeError, jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        raise ValueError("speed and dt must be static numbers (they fix the window sizes)") from None
    if ds <= 0:
        raise ValueError(f"speed * dt must be > 0, got {ds}")
    nw = window_samples(window, ds)
    ns = max(1, int(math.floor(step / ds + 1e-9)))
    return nw, ns


# ----------------------------------------------------------------------------- GB/T 5599
def half_wave_peaks(a: ArrayLike, *, drop_edges: bool = False) -> tuple[Array, Array, Array]:
    """Half-wave peaks of a signal.

    Returns:
        ``(peaks, n, index)``: peak |a| of each half-wave in order, zero-padded to
        ``len(a)``; the number of half-waves; the half-wave index of every sample.
        With ``drop_edges`` the first and last (record-truncated) half-waves are
        removed (``peaks`` shifted by one, ``n`` reduced by two, ``index`` shifted).
    """
    a = _check_1d(a, "a")
    n = a.shape[0]
    pos = a >= 0
    idx = jnp.concatenate([jnp.zeros((1,), jnp.int32), jnp.cumsum(pos[1:] != pos[:-1]).astype(jnp.int32)])
    count = idx[-1] + 1
    peaks = jax.ops.segment_max(jnp.abs(a), idx, num_segments=n, indices_are_sorted=True)
    valid = jnp.arange(n) < count
    peaks = jnp.where(valid, peaks, 0.0)
    if drop_edges:
        count = jnp.maximum(count - 2, 0)
        peaks = jnp.concatenate([peaks[1:], jnp.zeros((1,), peaks.dtype)])
        peaks = jnp.where(jnp.arange(n) < count, peaks, 0.0)
        idx = idx - 1
    return peaks, count, idx


def _peak_scan(a: Array, limit: Array, m: int, drop_edges: bool):
    """One pass over the samples: (max AP, longest run >= limit, number of half-waves)."""
    absa = jnp.abs(a)
    pos = a >= 0
    zero_i = jnp.zeros((), jnp.int32)

    def complete(state):
        started, cur, ring, count, best, run, longest = state
        window_min = jnp.minimum(jnp.min(ring), cur) if m > 1 else cur
        full = count + 1 >= m
        best = jnp.where(started & full, jnp.maximum(best, window_min), best)
        ring = jnp.where(started, jnp.concatenate([ring[1:], cur[None]]), ring) if m > 1 else ring
        run = jnp.where(started, jnp.where(cur >= limit, run + 1, 0), run)
        longest = jnp.maximum(longest, run)
        count = count + started.astype(jnp.int32)
        return ring, count, best, run, longest

    def step(carry, inp):
        p_prev, started, cur, ring, count, best, run, longest = carry
        p, v = inp
        change = p != p_prev
        ring_c, count_c, best_c, run_c, longest_c = complete((started, cur, ring, count, best, run, longest))
        ring = jnp.where(change, ring_c, ring)
        count = jnp.where(change, count_c, count)
        best = jnp.where(change, best_c, best)
        run = jnp.where(change, run_c, run)
        longest = jnp.where(change, longest_c, longest)
        started = started | change
        cur = jnp.where(change, v, jnp.maximum(cur, v))
        return (p, started, cur, ring, count, best, run, longest), None

    init = (pos[0], jnp.asarray(not drop_edges), absa[0], jnp.zeros((max(m - 1, 1),), a.dtype), zero_i,
            jnp.zeros((), a.dtype), zero_i, zero_i)
    (_, started, cur, ring, count, best, run, longest), _ = jax.lax.scan(step, init, (pos[1:], absa[1:]), unroll=4)
    if not drop_edges:
        _, count, best, run, longest = complete((started, cur, ring, count, best, run, longest))
    return best, longest, count


def six_peak_criterion(a: ArrayLike, *, limit: float = GBT5599_LIMIT, n_peaks: int = 6,
                       drop_edges: bool = False, series: bool = True) -> PeakStability:
    """The consecutive-peak rule and AP(t) on an already filtered signal ``a`` [m/s^2].

    ``series=False`` skips AP(t) and the peak list (``ap = peaks = None``) and
    computes value, longest run and half-wave count in one sequential pass,
    several times faster for large batches (same numbers, tested).
    """
    a = _check_1d(a, "a")
    n = a.shape[0]
    m = int(n_peaks)
    if m < 1:
        raise ValueError(f"n_peaks must be >= 1, got {n_peaks}")
    limit_a = jnp.asarray(limit, dtype=a.dtype)
    if not series:
        value, longest, count = _peak_scan(a, limit_a, m, drop_edges)
        value = nan_unless_finite(value, a)
        return PeakStability(value=value, limit=limit_a, passed=value < limit_a, ap=None, peaks=None,
                             n_half_waves=count, longest_run=longest)
    peaks, count, idx = half_wave_peaks(a, drop_edges=drop_edges)
    padded = jnp.concatenate([peaks, jnp.zeros((m - 1,), peaks.dtype)])
    run_min = padded[:n]
    for k in range(1, m):
        run_min = jnp.minimum(run_min, padded[k:k + n])  # zero once the run leaves the valid peaks
    value = nan_unless_finite(jnp.max(run_min), a)
    j = jnp.clip(idx - (m - 1) // 2, 0, jnp.maximum(count - m, 0))
    ap = jnp.where(count >= m, run_min[j], 0.0)
    exceed = (peaks >= limit_a) & (jnp.arange(n) < count)
    c = jnp.cumsum(exceed.astype(jnp.int32))
    run = c - jax.lax.cummax(jnp.where(exceed, 0, c))
    return PeakStability(value=value, limit=limit_a, passed=value < limit_a, ap=ap, peaks=peaks,
                         n_half_waves=count, longest_run=jnp.max(run))


def gbt5599_stability(acc: ArrayLike, dt: float, *, band=(0.5, 10.0), order: int = 4,
                      zero_phase: bool = False, limit: float = GBT5599_LIMIT, n_peaks: int = 6,
                      drop_edges: bool = False, prefiltered: bool = False, series: bool = True) -> PeakStability:
    """GB/T 5599 lateral stability from bogie-frame lateral acceleration above the axlebox.

    Band-pass ``band`` (0.5–10 Hz, Butterworth of prototype order ``order``),
    then the six-peak rule: unstable when ``n_peaks`` consecutive half-wave
    peaks reach ``limit`` (8 m/s^2).  ``value`` is [Loco-hunting]'s max AP(t).
    All numbers are unverified defaults (REFERENCES.md §6.3).

    Args:
        acc: frame lateral acceleration [m/s^2], 1-D.
        dt: sample interval [s] (400 Hz in GB/T practice).
        prefiltered: skip the band-pass (``acc`` already filtered).
        series: also return AP(t) and the peak list (see `six_peak_criterion`).
    """
    acc = _check_1d(acc, "acc")
    check_dt(dt)
    a = acc if prefiltered else butter_filter(acc, dt, band, "bandpass", order=order, zero_phase=zero_phase)
    # a non-finite raw sample makes the whole record invalid (value NaN, passed False)
    a = jnp.where(jnp.all(jnp.isfinite(acc)), a, jnp.nan)
    return six_peak_criterion(a, limit=limit, n_peaks=n_peaks, drop_edges=drop_edges, series=series)


def a_high(acc: ArrayLike, dt: float, *, band=(0.5, 10.0), order: int = 4, zero_phase: bool = False,
           q: float = 99.85, prefiltered: bool = False) -> Array:
    """[EMU-wear]'s stability index A_high: maximum band-passed frame acceleration after outlier removal.

    The paper does not define its outlier removal; here the maximum is the
    ``q``-th percentile of |a| (99.85 %, the EN 14363 convention; ``q=100`` is
    the plain maximum).  ``band`` 0.5–10 Hz as in GB/T 5599; ``prefiltered``
    skips the band-pass (e.g. to share it with `gbt5599_stability`).
    """
    acc = _check_1d(acc, "acc")
    check_dt(dt)
    a = acc if prefiltered else butter_filter(acc, dt, band, "bandpass", order=order, zero_phase=zero_phase)
    return nan_unless_finite(percentile(jnp.abs(a), q), acc)


# ----------------------------------------------------------------------------- EN 14363
def en14363_force_limit(static_wheel_load: ArrayLike, k1: float = 1.0) -> Array:
    """ΣY_rms,lim = ½ k1 (10 kN + 2 Q0/3) [N], Q0 the static wheel load [N] (unverified)."""
    return 0.5 * k1 * (10e3 + 2.0 * jnp.asarray(static_wheel_load) / 3.0)


def en14363_acceleration_limit(bogie_mass: ArrayLike) -> Array:
    """ÿ+_rms,lim = ½ (12 − m_b/5) [m/s^2], m_b the bogie mass in t (here kg) (unverified)."""
    return 0.5 * (12.0 - jnp.asarray(bogie_mass) / 5000.0)


def en14363_stability(signal: ArrayLike, dt: float, *, speed: float, f0, quantity: str = "force",
                      static_wheel_load: ArrayLike | None = None, bogie_mass: ArrayLike | None = None,
                      limit: ArrayLike | None = None, window: float = 100.0, step: float = 10.0,
                      halfwidth: float = 2.0, order: int = 4, zero_phase: bool = False) -> Assessment:
    """EN 14363 running stability: band-pass f0 ± 2 Hz, sliding rms over 100 m every <= 10 m.

    Args:
        signal: ΣY of a wheelset [N] (``quantity="force"``, normal method) or the
            bogie-frame lateral acceleration above an axle [m/s^2]
            (``quantity="acceleration"``, simplified method).
        dt: sample interval [s]; speed: running speed [m/s] (both static: they fix
            the window sizes).
        f0: dominant frequency of unstable running [Hz] (> ``halfwidth``; may be traced).
        static_wheel_load: Q0 [N], for the force limit ½(10 kN + 2Q0/3).
        bogie_mass: m_b [kg], for the acceleration limit ½(12 − m_b/5 t).
        limit: explicit limit (overrides the formulas).
        window, step: window length and largest step [m].

    Returns:
        `Assessment` with value = max sliding rms, series = the sliding rms.
    """
    signal = _check_1d(signal, "signal")
    if quantity not in ("force", "acceleration"):
        raise ValueError(f"quantity must be 'force' or 'acceleration', got {quantity!r}")
    try:
        if float(f0) <= halfwidth:
            raise ValueError(f"f0 must exceed the half band width {halfwidth} Hz, got {float(f0)}")
    except (TypeError, jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        pass
    if limit is None:
        if quantity == "force":
            if static_wheel_load is None:
                raise ValueError("en14363_stability(quantity='force') needs static_wheel_load (or limit)")
            limit = en14363_force_limit(static_wheel_load)
        else:
            if bogie_mass is None:
                raise ValueError("en14363_stability(quantity='acceleration') needs bogie_mass (or limit)")
            limit = en14363_acceleration_limit(bogie_mass)
    nw, ns = _distance_windows(speed, dt, window, step)
    f0 = jnp.asarray(f0, dtype=float)
    x = butter_filter(signal, dt, (f0 - halfwidth, f0 + halfwidth), "bandpass", order=order, zero_phase=zero_phase)
    rms = sliding_rms(x, nw, ns)
    return _assess(nan_unless_finite(jnp.max(rms), signal), limit, rms)


# ----------------------------------------------------------------------------- quasi-static forces
def track_shift_force(sum_y: ArrayLike, dt: float, *, speed: float, static_wheel_load: ArrayLike | None = None,
                      alpha: float = 1.0, limit: ArrayLike | None = None, lowpass: float | None = 20.0,
                      order: int = 4, zero_phase: bool = False, window: float = 2.0, step: float = 0.5,
                      q=(0.15, 99.85)) -> Assessment:
    """Track shift force (ΣY)2m (EN 14363, Prud'homme), [Bogie-GSA] eq. 1/3.

    20 Hz low-pass, 2 m sliding mean every 0.5 m, value = max(|P99.85|, |P0.15|)
    [N]; limit α(10 kN + 2Q0/3) with α = 1 (passenger) or 0.85 (freight),
    Q0 the static wheel load [N] (unverified default).
    """
    sum_y = _check_1d(sum_y, "sum_y")
    if limit is None:
        if static_wheel_load is None:
            raise ValueError("track_shift_force needs static_wheel_load (or limit)")
        limit = alpha * (10e3 + 2.0 * jnp.asarray(static_wheel_load) / 3.0)
    nw, ns = _distance_windows(speed, dt, window, step)
    series = sliding_mean(_lowpass(sum_y, dt, lowpass, order, zero_phase), nw, ns)
    return _assess(nan_unless_finite(_two_sided(series, q), sum_y), limit, series)


def derailment_coefficient(Y: ArrayLike, Q: ArrayLike, dt: float, *, speed: float, limit: float = 0.8,
                           lowpass: float | None = 20.0, order: int = 4, zero_phase: bool = False,
                           window: float = 2.0, step: float = 0.5, q=(0.15, 99.85),
                           q_floor: float = 100.0) -> Assessment:
    """Derailment coefficient (Y/Q)2m of one wheel (EN 14363 processing; [Bogie-GSA] eq. 6/7).

    Y/Q with Q floored at ``q_floor`` [N] (wheel lift), 20 Hz low-pass, 2 m
    sliding mean every 0.5 m, value = max(|P99.85|, |P0.15|) (both signs, so
    the sign convention of Y does not matter); limit 0.8 (unverified default;
    [Li-yaw] uses 0.9 in 250–400 m curves).
    """
    Y, Q = _check_1d(Y, "Y"), _check_1d(Q, "Q")
    ratio = Y / jnp.maximum(Q, q_floor)
    nw, ns = _distance_windows(speed, dt, window, step)
    series = sliding_mean(_lowpass(ratio, dt, lowpass, order, zero_phase), nw, ns)
    return _assess(nan_unless_finite(_two_sided(series, q), Y, Q), limit, series)


def wheel_unloading(Q: ArrayLike, dt: float, *, static_load: ArrayLike | None = None, limit: float = 0.8,
                    lowpass: float | None = 20.0, order: int = 4, zero_phase: bool = False,
                    q: float = 100.0) -> Assessment:
    """Wheel-unloading ratio ΔQ/Q0 = (Q0 − Q)/Q0 of one wheel.

    Q0 = ``static_load`` [N] (default: the record mean of Q).  Value = the
    ``q``-th percentile (100 = maximum) of the low-passed ratio; limit 0.8
    (GB/T dynamic; 0.65 quasi-static; unverified defaults).
    """
    Q = _check_1d(Q, "Q")
    check_dt(dt)
    q0 = jnp.mean(Q) if static_load is None else jnp.asarray(static_load, dtype=Q.dtype)
    series = (q0 - _lowpass(Q, dt, lowpass, order, zero_phase)) / q0
    return _assess(nan_unless_finite(percentile(series, q), Q, q0), limit, series)


def wheelset_lateral_force(sum_y: ArrayLike, dt: float, *, axle_load: ArrayLike | None = None,
                           a: float = 10e3, b: float = 1.0 / 3.0, limit: ArrayLike | None = None,
                           lowpass: float | None = None, order: int = 4, zero_phase: bool = False,
                           q: float = 100.0) -> Assessment:
    """Wheelset lateral force H = |ΣY| against H_lim = a + b P0 (GB/T: 10 kN + P0/3).

    P0 = ``axle_load`` [N] (static axle load); [Li-yaw] uses a = 15 kN.  Value
    = the ``q``-th percentile of |H| (100 = maximum), optionally low-passed
    (unverified defaults).
    """
    sum_y = _check_1d(sum_y, "sum_y")
    check_dt(dt)
    if limit is None:
        if axle_load is None:
            raise ValueError("wheelset_lateral_force needs axle_load (or limit)")
        limit = a + b * jnp.asarray(axle_load)
    series = jnp.abs(_lowpass(sum_y, dt, lowpass, order, zero_phase))
    return _assess(nan_unless_finite(percentile(series, q), sum_y), limit, series)
