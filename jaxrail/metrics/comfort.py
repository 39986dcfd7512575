"""Ride comfort: the Sperling index (GB/T 5599 frequency-domain form and the
spectral B(f) form) and EN 12299 continuous and mean comfort.

Sperling index (REFERENCES.md §6.1)
-----------------------------------
``method="gbt5599"`` (default) -- the frequency-domain form of GB/T 5599 and
[EMU-wear] and [Li-yaw]: the record (or each window) is transformed by a real FFT, each
spectral line k in ``f_range`` contributes its amplitude A_k = 2|X_k|/n
[m/s^2], and

    W = 3.57 * ( sum_k A_k^3 F(f_k) / f_k )^(1/10)  =  ( sum_k W_k^10 )^(1/10),
    W_k = 3.57 (A_k^3 F(f_k)/f_k)^(1/10),

i.e. the single-harmonic formula W = 3.57 (A^3 F/f)^0.1 applied per line and
combined by the rule (sum W_i^10)^(1/10).  The correction factor F(f)
(`sperling_correction`) is, vertical: 0.325 f^2 (f < 5.9 Hz), 400/f^2
(5.9 <= f <= 20 Hz), 1 (f > 20 Hz); lateral: 0.8 f^2 (f < 5.4 Hz), 650/f^2
(5.4 <= f <= 26 Hz), 1 (f > 26 Hz).  Because A^3 is not an energy, the
value depends on the frequency resolution (record length): a random signal
gives W ~ T^(-1/20) for record length T, which is why the standard fixes the
window; a tone that is not periodic in the window leaks over neighbouring
lines and reads low.  Defaults ``f_range = (0.5, 40.0)`` Hz.

``method="spectral"`` -- the continuous form Wz = (sum_k B(f_k)^2 (100 A_k)^2)^0.15
with the amplitude-squared spectrum in cm/s^2 and the weighting B_vert(f) or
B_lat(f) = 1.25 B_vert(f) (`sperling_weighting`; ``"ride_quality"`` selects
janiex's B_RQ).  A sine of amplitude b gives Wz = (B(f) 100 b)^0.3.

Both the single-harmonic formula, F(f), the frequency range and the grade
scale are marked *unverified* in REFERENCES.md: they are defaults and
parameters here, never test oracles beyond their own closed forms.

EN 12299 (REFERENCES.md §6.2; comfort formulas unverified, defaults)
--------------------------------------------------------------------
* `continuous_comfort`: Cc = rms of the weighted acceleration (Wd for x, y;
  Wb for z, see `jaxrail.metrics.filters.weighting`) over ``window`` = 5 s
  windows started every ``step`` seconds (default: non-overlapping).
* `nmv`: standard method N_MV = 6 sqrt(a_XP95^2 + a_YP95^2 + a_ZP95^2), each
  a_P95 the 95th percentile of the 5 s rms values (EN 12299 intends 60 of
  them in a 5-minute record; a shorter record gives fewer windows).
  ``ax=None`` (no longitudinal signal) contributes 0.
* `comfort_norm`: [Bogie-GSA] eq. 9, Gamma_C = sqrt(N_F^2 + N_M^2 + N_R^2).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from jaxrail.metrics.filters import (apply_weighting, check_dt, check_signal, frames, nan_unless_finite, percentile,
                                     sliding_rms, window_samples)

__all__ = [
    "SPERLING_F_RANGE",
    "SPERLING_GRADES",
    "sperling",
    "sperling_correction",
    "sperling_weighting",
    "continuous_comfort",
    "nmv",
    "comfort_norm",
    "NMV_SCALE",
]

#: default Sperling frequency band [Hz] (unverified; a parameter everywhere).
SPERLING_F_RANGE = (0.5, 40.0)

#: GB/T 5599 passenger-car grades (unverified, REFERENCES.md §6.1): upper bounds of W.
SPERLING_GRADES = {"excellent": 2.5, "good": 2.75, "acceptable": 3.0}

#: EN 12299 reading of N_MV (unverified): upper bounds.
NMV_SCALE = {"very comfortable": 1.0, "comfortable": 2.0, "medium": 4.0, "uncomfortable": 5.0}

_DIRECTIONS = {"lateral": "lateral", "y": "lateral", "vertical": "vertical", "z": "vertical"}


def _direction(direction: str) -> str:
    try:
        return _DIRECTIONS[direction]
    except KeyError:
        raise ValueError(f"direction must be 'lateral' or 'vertical', got {direction!r}") from None


def sperling_correction(freq_hz: ArrayLike, direction: str) -> Array:
    """GB/T 5599 frequency correction factor F(f) (REFERENCES.md §6.1, unverified default).

    Piecewise, the upper piece taking the break frequency (5.9 Hz vertical, 5.4 Hz
    lateral); below 0.5 Hz the first piece is continued.
    """
    f = jnp.asarray(freq_hz, dtype=float)
    if _direction(direction) == "vertical":
        c, f1, k2, f2 = 0.325, 5.9, 400.0, 20.0
    else:
        c, f1, k2, f2 = 0.8, 5.4, 650.0, 26.0
    fsafe = jnp.where(f > 0, f, 1.0)
    return jnp.where(f < f1, c * f * f, jnp.where(f <= f2, k2 / (fsafe * fsafe), 1.0))


def sperling_weighting(freq_hz: ArrayLike, direction: str) -> Array:
    """Spectral Sperling weighting B(f): ``"vertical"``, ``"lateral"`` (1.25 B_vert) or ``"ride_quality"``."""
    f = jnp.asarray(freq_hz, dtype=float)
    f2 = f * f
    if direction == "ride_quality":
        num = (1 - 0.056 * f2) ** 2 + (0.645 * f) ** 2 * 3.55 * f2
        den = ((1 - 0.252 * f2) ** 2 + (1.547 * f - 0.00444 * f * f2) ** 2) * (1 + 3.55 * f2)
        return 1.14 * jnp.sqrt(num / den)
    d = _direction(direction)
    den = (1 - 0.277 * f2) ** 2 + (1.563 * f - 0.0368 * f * f2) ** 2
    bv = 0.588 * jnp.sqrt((1.911 * f2 + (0.25 * f2) ** 2) / den)
    return bv if d == "vertical" else 1.25 * bv


def _amplitudes(x: Array, dt: float) -> tuple[Array, Array]:
    """One-sided amplitude spectrum A_k = 2|X_k|/n (DC and Nyquist lines halved back)."""
    n = x.shape[-1]
    X = jnp.fft.rfft(x, axis=-1)
    a = 2.0 * jnp.abs(X) / n
    f = jnp.fft.rfftfreq(n, float(dt))
    scale = jnp.ones(f.shape).at[0].set(0.5)
    if n % 2 == 0:
        scale = scale.at[-1].set(0.5)
    return a * scale, f


def _sperling_block(x: Array, dt: float, direction: str, method: str, f_range, detrend: bool) -> Array:
    return nan_unless_finite(_sperling_value(x, dt, direction, method, f_range, detrend), x, axis=-1)


def _sperling_value(x: Array, dt: float, direction: str, method: str, f_range, detrend: bool) -> Array:
    if detrend:
        x = x - jnp.mean(x, axis=-1, keepdims=True)
    a, f = _amplitudes(x, dt)
    band = (f >= f_range[0]) & (f <= f_range[1])
    if method == "gbt5599":
        fsafe = jnp.where(f > 0, f, 1.0)
        terms = jnp.where(band, a ** 3 * sperling_correction(f, direction) / fsafe, 0.0)
        total = jnp.sum(terms, axis=-1)
        return 3.57 * jnp.where(total > 0, total, 1.0) ** 0.1 * (total > 0)
    if method == "spectral":
        terms = jnp.where(band, (sperling_weighting(f, direction) * 100.0 * a) ** 2, 0.0)
        total = jnp.sum(terms, axis=-1)
        return jnp.where(total > 0, total, 1.0) ** 0.15 * (total > 0)
    raise ValueError(f"method must be 'gbt5599' or 'spectral', got {method!r}")


def sperling(acc: ArrayLike, dt: float, direction: str, *, window: float | None = None,
             step: float | None = None, method: str = "gbt5599", f_range=SPERLING_F_RANGE,
             detrend: bool = True) -> Array:
    """Sperling ride index of a carbody acceleration record.

    Args:
        acc: acceleration [m/s^2], 1-D.
        dt: sample interval [s] (static).
        direction: ``"lateral"`` or ``"vertical"`` (``"ride_quality"`` too for
            ``method="spectral"``).
        window: evaluate over windows of this length [s] (e.g. 5 s as in [Loco-hunting])
            and return one value per window; ``None`` = the whole record, scalar.
        step: window start spacing [s]; default ``window`` (non-overlapping).
        method: ``"gbt5599"`` (frequency-domain A^3 F(f)/f sum, default) or
            ``"spectral"`` (B(f) form).
        f_range: ``(f_min, f_max)`` [Hz] of the spectral lines used.
        detrend: remove the mean of each record/window first.

    Returns:
        W (scalar), or ``(n_windows,)`` per-window values.
    """
    acc = check_signal(acc, "acc")
    check_dt(dt)
    if direction != "ride_quality" or method != "spectral":
        _direction(direction)
    if window is None:
        return _sperling_block(acc, dt, direction, method, f_range, detrend)
    nw = window_samples(window, dt)
    ns = window_samples(step if step is not None else window, dt)
    return _sperling_block(frames(acc, nw, ns), dt, direction, method, f_range, detrend)


# ----------------------------------------------------------------------------- EN 12299
_COMFORT_WEIGHTING = {"x": "Wd", "y": "Wd", "z": "Wb"}


def continuous_comfort(acc: ArrayLike, dt: float, direction: str, *, window: float = 5.0,
                       step: float | None = None, weighting: str | None = None, method: str = "fft") -> Array:
    """EN 12299 continuous comfort Cc: rms of the weighted acceleration over ``window`` [s].

    Args:
        acc: floor acceleration [m/s^2], 1-D.
        dt: sample interval [s].
        direction: ``"x"``, ``"y"`` (weighting Wd) or ``"z"`` (Wb).
        window, step: window length and start spacing [s] (default non-overlapping).
        weighting: override the weighting name (e.g. ``"Wb_env"`` for ENV 12299).
        method: ``"fft"`` (exact analog weighting, default) or ``"iir"``.

    Returns:
        ``(n_windows,)`` rms values [m/s^2].
    """
    if direction not in _COMFORT_WEIGHTING:
        raise ValueError(f"direction must be 'x', 'y' or 'z', got {direction!r}")
    name = weighting or _COMFORT_WEIGHTING[direction]
    acc = check_signal(acc, "acc")
    check_dt(dt)
    aw = apply_weighting(acc, dt, name, method=method)
    nw = window_samples(window, dt)
    ns = window_samples(step if step is not None else window, dt)
    return nan_unless_finite(sliding_rms(aw, nw, ns), acc)


def nmv(ax: ArrayLike | None, ay: ArrayLike, az: ArrayLike, dt: float, *, window: float = 5.0,
        q: float = 95.0, z_weighting: str = "Wb", method: str = "fft") -> Array:
    """EN 12299 mean comfort, standard method: N_MV = 6 sqrt(aXP95^2 + aYP95^2 + aZP95^2).

    Args:
        ax, ay, az: floor accelerations [m/s^2]; ``ax=None`` contributes 0.
        dt: sample interval [s].
        window: rms window [s] (5 s).
        q: percentile of the window rms values (95).
        z_weighting: ``"Wb"`` (EN 12299:2009, default) or ``"Wb_env"`` (ENV 12299).
    """
    p = lambda a, d, w=None: percentile(continuous_comfort(a, dt, d, window=window, weighting=w,  # noqa: E731
                                                           method=method), q)
    total = p(ay, "y") ** 2 + p(az, "z", z_weighting) ** 2
    if ax is not None:
        total = total + p(ax, "x") ** 2
    return nan_unless_finite(6.0 * jnp.sqrt(total), ax, ay, az)


def comfort_norm(n_front: ArrayLike, n_middle: ArrayLike, n_rear: ArrayLike) -> Array:
    """[Bogie-GSA] eq. 9: Gamma_C = sqrt(N_F^2 + N_M^2 + N_R^2)."""
    return jnp.sqrt(jnp.asarray(n_front) ** 2 + jnp.asarray(n_middle) ** 2 + jnp.asarray(n_rear) ** 2)

