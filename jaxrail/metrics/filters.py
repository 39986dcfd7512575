"""Signal processing for the indices: Butterworth IIR filters, frequency-domain
filtering, the EN 12299 / ISO 2631 weightings, sliding windows, percentiles
and resampling between time and distance.

Every function takes plain, unbatched arrays (last axis = samples) and is
``jit``- and ``vmap``-safe.  Quantities that fix array shapes -- sample
interval ``dt``/``ds``, window lengths, filter orders, band edges used to
*design* a filter -- are Python numbers (static); the signals are traced.
Filter design also accepts traced cut-off frequencies (it is written in
``jax.numpy``), so a population with different ``f0`` can be ``vmap``-ed.

Butterworth filters
-------------------
`butter_sos` designs the digital Butterworth low-, high- or band-pass of
prototype order ``order`` (SciPy's ``N``; a band-pass has 2N poles) by the
bilinear transform with pre-warped edges, as second-order sections (rows
``[b0, b1, b2, 1, a1, a2]``), the same filter as
``scipy.signal.butter(order, Wn, btype, output="sos", fs=fs)`` (tested:
responses agree to ~1e-12).  `sosfilt` runs the cascade (transposed
direct form II); by default ``block`` = 64 samples at a time (`_sos_block`:
two matrix products for all blocks plus a short state recursion over the
blocks; exact in exact arithmetic, ~1e-13 from the per-sample recursion),
or sample by sample with ``lax.scan`` (``method="scan"``, the default for
float32 signals, where the block form loses accuracy).  `sosfiltfilt` is
forward-backward (zero-phase) filtering with SciPy's default odd-extension
padding and steady-state initial conditions, reproducing
``scipy.signal.sosfiltfilt``.  `butter_filter` is the one-call convenience;
by default its causal filter starts in the steady state of the first sample
(no start-up transient).

Frequency-domain filtering
--------------------------
`fft_filter` multiplies the real FFT of a signal by a complex frequency
response H(f) and transforms back.  It is exact for the analog response (no
bilinear warping) but circular: the end of the record leaks into its start
over the filter's memory (pad with ``pad`` samples of zeros to suppress it).

EN 12299 / ISO 2631 weightings (REFERENCES.md §6.2)
----------------------------------------------------
`weighting(name, freq_hz)` returns the complex analog response
W = H_h H_l H_t H_s at s = j 2 pi f of

* ``"Wb"``  -- ISO 2631-4 / ISO 8041-1 Wb, which EN 12299:2009 Annex A uses
  for vertical floor acceleration (f3 = f4 = 16 Hz, Q4 = 0.55, f5 = 2.5 Hz,
  Q5 = 0.9, f6 = 4 Hz, Q6 = 0.95, K = 1.024).  **This is the library's
  EN 12299 vertical weighting.**
* ``"Wb_env"`` -- the prestandard ENV 12299:1999 Wb (Q4 = 0.63, Q5 = Q6 = 0.8,
  the factor 0.4 on the numerator of the upward step in place of
  (f5/f6)^2, no K on the transition), as in comfpy ``Wb`` and janiex
  ``env12299.m``.  The two differ by up to ~13 % in magnitude.
* ``"Wc"`` (seat back x), ``"Wd"`` (horizontal x, y), ``"Wk"`` (ISO 2631-1
  vertical).

All include the band limiting (0.4 Hz high-pass, 100 Hz low-pass, Q = 1/sqrt 2).
`weighting_sos` gives the same cascade as a digital filter by the bilinear
transform without pre-warping (as comfpy and janiex do); `apply_weighting`
filters a signal with either (``method="fft"``, default, exact analog
response; ``"iir"``, causal digital filter).

Sliding windows, percentiles, resampling
----------------------------------------
`sliding_mean` / `sliding_rms` evaluate windows of ``window`` samples started
every ``step`` samples (windows that would run past the end are dropped: the
k-th window covers samples ``[k*step, k*step + window)``), from sums over
blocks of gcd(window, step) samples (strided adds, or a cumulative sum for
long windows).  `percentile` is NumPy's default (linear) percentile; near
either end it selects the order statistics without a full sort.  `to_distance` / `to_time` resample between time
and distance with linear interpolation.
"""

from __future__ import annotations

import math
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

__all__ = [
    "butter_sos",
    "sosfilt",
    "sosfiltfilt",
    "sosfilt_zi",
    "sos_response",
    "butter_filter",
    "fft_filter",
    "weighting",
    "weighting_sos",
    "apply_weighting",
    "WEIGHTINGS",
    "window_samples",
    "n_windows",
    "frames",
    "sliding_mean",
    "sliding_rms",
    "percentile",
    "to_distance",
    "to_time",
]


# ----------------------------------------------------------------------------- Butterworth design
_BTYPES = {"lowpass": "lowpass", "low": "lowpass", "lp": "lowpass",
           "highpass": "highpass", "high": "highpass", "hp": "highpass",
           "bandpass": "bandpass", "band": "bandpass", "bp": "bandpass"}


def _btype(btype: str) -> str:
    try:
        return _BTYPES[btype]
    except KeyError:
        raise ValueError(f"btype must be 'lowpass', 'highpass' or 'bandpass', got {btype!r}") from None


def _check_order(order) -> int:
    if not isinstance(order, (int, np.integer)) or order < 1:
        raise ValueError(f"order must be a positive integer, got {order!r}")
    return int(order)


def _check_cutoff(cutoff, fs, btype):
    """Concrete cut-offs are checked (0 < f < fs/2, low < high); traced ones pass through."""
    if fs <= 0:
        raise ValueError(f"fs must be > 0, got {fs}")
    vals = cutoff if btype == "bandpass" else (cutoff,)
    if btype == "bandpass" and len(vals) != 2:
        raise ValueError("a band-pass needs cutoff=(low, high)")
    try:
        conc = [float(v) for v in vals]
    except (TypeError, jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        return
    for v in conc:
        if not 0.0 < v < fs / 2:
            raise ValueError(f"cutoff frequencies must lie in (0, fs/2) = (0, {fs / 2}), got {v}")
    if btype == "bandpass" and not conc[0] < conc[1]:
        raise ValueError(f"band-pass cutoff must satisfy low < high, got {tuple(conc)}")


def butter_sos(order: int, cutoff, fs: float, btype: str = "lowpass") -> Array:
    """Digital Butterworth filter as second-order sections.

    Args:
        order: prototype order N (static); low/high-pass have N poles, a
            band-pass 2N poles (SciPy's convention).
        cutoff: -3 dB frequency [Hz], or ``(low, high)`` for a band-pass.
            May be traced.
        fs: sampling frequency [Hz] (static).
        btype: ``"lowpass"``, ``"highpass"`` or ``"bandpass"``.

    Returns:
        ``(n_sections, 6)`` array of rows ``[b0, b1, b2, 1, a1, a2]``.  Each
        section is scaled to unit gain at the pass-band reference point (DC,
        Nyquist, or the digital centre frequency); the cascade equals
        ``scipy.signal.butter(order, cutoff, btype, fs=fs, output="sos")`` up to
        the distribution of the gain over the sections.
    """
    order = _check_order(order)
    btype = _btype(btype)
    _check_cutoff(cutoff, fs, btype)
    fs = float(fs)
    K = 2.0 * fs  # bilinear s = K (z - 1)/(z + 1)

    def warp(f):
        return K * jnp.tan(jnp.pi * jnp.asarray(f, dtype=float) / fs)

    # analog prototype poles (SciPy buttap order): -exp(i pi m / 2N), m = -N+1, ..., N-1 step 2
    ms = [m for m in range(-order + 1, order, 2) if m > 0]  # one of each conjugate pair
    proto_pairs = [-np.exp(1j * np.pi * m / (2 * order)) for m in ms]
    has_real = order % 2 == 1  # prototype pole at -1

    def bilinear(s):
        return (K + s) / (K - s)

    def biquad_den(z1, z2):
        # (1 - z1 q)(1 - z2 q), q = z^-1; real for conjugate or real pairs
        return jnp.real(-(z1 + z2)), jnp.real(z1 * z2)

    dens = []  # (a1, a2)
    if btype in ("lowpass", "highpass"):
        wc = warp(cutoff)
        for p in proto_pairs:
            s = wc * p if btype == "lowpass" else wc / p
            z = bilinear(s)
            dens.append(biquad_den(z, jnp.conj(z)))
        first = None
        if has_real:
            s = -wc if btype == "lowpass" else -wc  # wc/(-1) = -wc
            zr = jnp.real(bilinear(s + 0j))
            first = (-zr, jnp.zeros_like(zr))
        num = (1.0, 2.0, 1.0) if btype == "lowpass" else (1.0, -2.0, 1.0)
        num1 = (1.0, 1.0, 0.0) if btype == "lowpass" else (1.0, -1.0, 0.0)
        rows_num = [num] * len(dens)
        if first is not None:
            dens = [first] + dens
            rows_num = [num1] + rows_num
        z0 = 1.0 if btype == "lowpass" else -1.0
        z0 = jnp.asarray(z0 + 0j)
    else:
        w1, w2 = warp(cutoff[0]), warp(cutoff[1])
        bw = w2 - w1
        w0sq = w1 * w2
        for p in proto_pairs:
            h = p * bw / 2
            r = jnp.sqrt(h * h - w0sq + 0j)
            for s in (h + r, h - r):
                z = bilinear(s)
                dens.append(biquad_den(z, jnp.conj(z)))
        if has_real:
            h = -bw / 2 + 0j
            r = jnp.sqrt(h * h - w0sq + 0j)
            dens.append(biquad_den(bilinear(h + r), bilinear(h - r)))
        rows_num = [(1.0, 0.0, -1.0)] * len(dens)
        # digital centre: the analog centre sqrt(w1 w2) maps to 2 atan(w0 / K)
        z0 = jnp.exp(1j * 2.0 * jnp.arctan(jnp.sqrt(w0sq) / K))

    # gain: total response at z0 must be exactly 1 (Butterworth pass-band reference)
    q = 1.0 / z0
    resp = []
    for (b0, b1, b2), (a1, a2) in zip(rows_num, dens):
        resp.append((b0 + b1 * q + b2 * q * q) / (1.0 + a1 * q + a2 * q * q))
    total = resp[0]
    for r_ in resp[1:]:
        total = total * r_
    k = jnp.real(1.0 / total)
    nsec = len(dens)
    g = jnp.abs(k) ** (1.0 / nsec)
    rows = []
    for i, ((b0, b1, b2), (a1, a2)) in enumerate(zip(rows_num, dens)):
        gi = g * jnp.sign(k) if i == 0 else g
        one = jnp.ones_like(a1)
        rows.append(jnp.stack([gi * b0, gi * b1, gi * b2, one, a1, a2]))
    return jnp.stack(rows)


def _first_order_sections(order: int, btype: str) -> int:
    return 1 if (order % 2 == 1 and _btype(btype) != "bandpass") else 0


# ----------------------------------------------------------------------------- running SOS filters
def _sos_scan(sos: Array, x: Array, zi: Array, unroll: int) -> tuple[Array, Array]:
    """Transposed direct form II cascade along the last axis of 1-D ``x``."""
    nsec = sos.shape[0]
    b0, b1, b2 = sos[:, 0], sos[:, 1], sos[:, 2]
    a1, a2 = sos[:, 4], sos[:, 5]

    def step(z, xn):
        z1, z2 = z[:, 0], z[:, 1]
        v = xn
        new1, new2 = [], []
        for i in range(nsec):
            y = b0[i] * v + z1[i]
            new1.append(b1[i] * v - a1[i] * y + z2[i])
            new2.append(b2[i] * v - a2[i] * y)
            v = y
        return jnp.stack([jnp.stack(new1), jnp.stack(new2)], axis=1), v

    zf, y = jax.lax.scan(step, zi, x, unroll=unroll)
    return y, zf


def _sos_state_space(sos: Array) -> tuple[Array, Array, Array, Array]:
    """(A, B, C, D) of the cascade; state = the sections' TDF-II states, in order."""
    nsec = sos.shape[0]
    p = 2 * nsec
    dtype = sos.dtype
    A = jnp.zeros((p, p), dtype)
    Bv = jnp.zeros((p,), dtype)
    G = jnp.zeros((p,), dtype)  # section input = G . state + H . x
    H = jnp.ones((), dtype)
    for i in range(nsec):
        b0, b1, b2, _, a1, a2 = (sos[i, j] for j in range(6))
        Ai = jnp.stack([jnp.stack([-a1, jnp.ones_like(a1)]), jnp.stack([-a2, jnp.zeros_like(a2)])])
        Bi = jnp.stack([b1 - a1 * b0, b2 - a2 * b0])
        sl = slice(2 * i, 2 * i + 2)
        A = A.at[sl, :].add(jnp.outer(Bi, G))
        A = A.at[sl, sl].add(Ai)
        Bv = Bv.at[sl].set(Bi * H)
        G = jnp.zeros((p,), dtype).at[2 * i].set(1.0) + b0 * G
        H = b0 * H
    return A, Bv, G, H


def _sos_block(sos: Array, x: Array, zi: Array, block: int) -> tuple[Array, Array]:
    """The same recursion evaluated ``block`` = L samples at a time.

    For block k with input x_k and entry state z_k: y_k = T x_k + O z_k and
    z_{k+1} = A^L z_k + R x_k, with T the L x L Toeplitz matrix of the impulse
    response, O the rows C A^r and R the columns A^(L-1-c) B of the cascade's
    state space.  The zero-state responses T x_k and inputs R x_k of all
    blocks are two matrix products, only the short state recursion over the
    n/L blocks is sequential, and O z_k is a third product.  Exact in exact
    arithmetic (~1e-13 from the per-sample recursion).
    """
    A, Bv, C, D = _sos_state_space(sos)
    L = int(block)

    def powers(carry, _):
        ca, ab = carry
        return (ca @ A, A @ ab), (ca, ab)

    _, (CA, AB) = jax.lax.scan(powers, (C, Bv), None, length=L)  # C A^r, A^r B for r < L
    h = jnp.concatenate([D[None], CA[: L - 1] @ Bv])
    r, c = np.arange(L)[:, None], np.arange(L)[None, :]
    T = jnp.where(r >= c, h[np.clip(r - c, 0, L - 1)], 0.0)
    R = AB[::-1].T                     # column c = A^(L-1-c) B
    AL = A @ jnp.linalg.matrix_power(A, L - 1) if L > 1 else A
    n = x.shape[0]
    nb = -(-n // L)
    xb = jnp.pad(x, (0, nb * L - n)).reshape(nb, L)
    y0 = xb @ T.T
    u = xb @ R.T

    def states(z, uk):
        return AL @ z + uk, z

    zf, Z = jax.lax.scan(states, zi.reshape(-1), u)
    y = y0 + Z @ CA.T
    return y.reshape(-1)[:n], zf.reshape(-1, 2)


def _run_sos(sos, x, zi, method, unroll, block):
    if method == "auto":
        # the block form accumulates rounding through A^L: fine in float64 (~1e-13), but in
        # float32 ~1e-3 for a 0.5 Hz edge at 400 Hz, where the plain recursion gives ~1e-4
        method = "block" if x.dtype.itemsize >= 8 else "scan"
    if method == "block":
        # (with a zero-padded last block the returned state is past the end of x)
        return _sos_block(sos, x, zi, block)
    if method == "scan":
        return _sos_scan(sos, x, zi, unroll)
    raise ValueError(f"method must be 'block' or 'scan', got {method!r}")


def sosfilt(sos: ArrayLike, x: ArrayLike, zi: ArrayLike | None = None, *, method: str = "auto",
            block: int = 64, unroll: int = 8, return_state: bool = False):
    """Filter 1-D ``x`` with second-order sections ``sos`` (as ``scipy.signal.sosfilt``).

    Args:
        sos: ``(n_sections, 6)`` coefficients (rows ``[b0, b1, b2, a0=1, a1, a2]``).
        x: signal, shape ``(n,)``.
        zi: optional initial state ``(n_sections, 2)`` (transposed direct form II);
            zeros when omitted.
        method: ``"block"`` (``block`` samples per step as matrix products,
            faster for batches), ``"scan"`` (the plain per-sample recursion) or
            ``"auto"`` (default: block in float64, scan in float32, where the
            block form loses ~1e-3 near a 0.5 Hz edge).  In float64 both agree
            with SciPy to ~1e-12 relative.
        block, unroll: block length / ``lax.scan`` unroll factor (performance only).
        return_state: also return the final state (``method="scan"`` only, or
            signals whose length is a multiple of ``block``).
    """
    sos = jnp.asarray(sos)
    x = jnp.asarray(x)
    if sos.ndim != 2 or sos.shape[1] != 6:
        raise ValueError(f"sos must have shape (n_sections, 6), got {sos.shape}")
    if x.ndim != 1:
        raise ValueError(f"x must be 1-D (use jax.vmap for batches), got shape {x.shape}")
    dtype = jnp.result_type(sos.dtype, x.dtype)
    sos, x = sos.astype(dtype), x.astype(dtype)
    z = jnp.zeros((sos.shape[0], 2), dtype) if zi is None else jnp.asarray(zi, dtype)
    if return_state and method != "scan" and x.shape[0] % block:
        method = "scan"
    y, zf = _run_sos(sos, x, z, method, unroll, block)
    return (y, zf) if return_state else y


def sosfilt_zi(sos: ArrayLike) -> Array:
    """Steady-state initial conditions for a unit step (``scipy.signal.sosfilt_zi``)."""
    sos = jnp.asarray(sos)
    out = []
    scale = jnp.ones((), sos.dtype)
    for i in range(sos.shape[0]):
        b0, b1, b2, _, a1, a2 = (sos[i, j] for j in range(6))
        # solve [[1 + a1, -1], [a2, 1]] zi = [b1 - a1 b0, b2 - a2 b0]
        r1, r2 = b1 - a1 * b0, b2 - a2 * b0
        det = (1.0 + a1) + a2
        z1 = (r1 + r2) / det
        z2 = r2 - a2 * z1
        out.append(scale * jnp.stack([z1, z2]))
        scale = scale * (b0 + b1 + b2) / (1.0 + a1 + a2)
    return jnp.stack(out)


def sosfiltfilt(sos: ArrayLike, x: ArrayLike, *, padlen: int | None = None, n_first_order: int = 0,
                method: str = "auto", block: int = 64, unroll: int = 8) -> Array:
    """Zero-phase forward-backward filtering (``scipy.signal.sosfiltfilt``, padtype "odd").

    Args:
        sos: second-order sections.
        x: 1-D signal; must be longer than the padding.
        padlen: odd-extension length; default SciPy's ``3 * (2 n_sections + 1 - n_first_order)``.
        n_first_order: number of first-order sections in ``sos`` (rows with b2 = a2 = 0),
            which SciPy subtracts from the default pad length (1 for an odd-order
            Butterworth low/high-pass from `butter_sos`).
    """
    sos = jnp.asarray(sos)
    x = jnp.asarray(x)
    if x.ndim != 1:
        raise ValueError(f"x must be 1-D (use jax.vmap for batches), got shape {x.shape}")
    dtype = jnp.result_type(sos.dtype, x.dtype)
    sos, x = sos.astype(dtype), x.astype(dtype)
    ntaps = 2 * sos.shape[0] + 1 - n_first_order
    edge = 3 * ntaps if padlen is None else int(padlen)
    n = x.shape[0]
    if edge >= n:
        raise ValueError(f"signal of {n} samples too short for zero-phase padding of {edge}")
    if edge > 0:
        left = 2 * x[0] - x[edge:0:-1]
        right = 2 * x[-1] - x[-2:-(edge + 2):-1]
        ext = jnp.concatenate([left, x, right])
    else:
        ext = x
    zi = sosfilt_zi(sos)
    y, _ = _run_sos(sos, ext, zi * ext[0], method, unroll, block)
    y = y[::-1]
    y, _ = _run_sos(sos, y, zi * y[0], method, unroll, block)
    y = y[::-1]
    return y[edge:n + edge] if edge > 0 else y


def sos_response(sos: ArrayLike, freq_hz: ArrayLike, fs: float) -> Array:
    """Complex frequency response of a digital SOS cascade at ``freq_hz`` (as ``sosfreqz``)."""
    sos = jnp.asarray(sos)
    q = jnp.exp(-1j * 2 * jnp.pi * jnp.asarray(freq_hz) / fs)
    h = jnp.ones_like(q)
    for i in range(sos.shape[0]):
        b0, b1, b2, a0, a1, a2 = (sos[i, j] for j in range(6))
        h = h * (b0 + b1 * q + b2 * q * q) / (a0 + a1 * q + a2 * q * q)
    return h


def butter_filter(x: ArrayLike, dt: float, cutoff, btype: str = "lowpass", *, order: int = 4,
                  zero_phase: bool = False, init: str = "steady") -> Array:
    """Butterworth-filter 1-D ``x`` sampled at interval ``dt`` [s].

    ``zero_phase=True`` runs `sosfiltfilt` (the magnitude response is squared:
    -6 dB at the cut-off), otherwise the causal `sosfilt`.  ``init`` sets the
    causal filter's initial state: ``"steady"`` (default) -- the steady state
    for a constant input equal to ``x[0]`` (``sosfilt_zi(sos) * x[0]``, so a
    signal with a large mean, like a wheel load, starts without a step
    transient), or ``"zero"`` (rest, SciPy's ``sosfilt`` default).
    """
    fs = 1.0 / float(dt)
    sos = butter_sos(order, cutoff, fs, btype)
    if zero_phase:
        return sosfiltfilt(sos, x, n_first_order=_first_order_sections(order, btype))
    if init == "steady":
        x = jnp.asarray(x)
        return sosfilt(sos, x, sosfilt_zi(sos) * x[0])
    if init == "zero":
        return sosfilt(sos, x)
    raise ValueError(f"init must be 'steady' or 'zero', got {init!r}")


# ----------------------------------------------------------------------------- FFT filtering
def fft_filter(x: ArrayLike, dt: float, response: Callable[[Array], Array] | ArrayLike, *,
               pad: int = 0) -> Array:
    """Filter 1-D ``x`` in the frequency domain: irfft(rfft(x) * H(f)).

    Args:
        x: signal ``(n,)``.
        dt: sample interval [s] (static).
        response: callable ``H(freq_hz)`` returning the complex response at the
            ``rfft`` frequencies, or an array of those values.
        pad: zeros appended before the transform (and removed after) to reduce
            circular wrap-around.
    """
    x = jnp.asarray(x)
    if x.ndim != 1:
        raise ValueError(f"x must be 1-D (use jax.vmap for batches), got shape {x.shape}")
    n = x.shape[0]
    m = n + int(pad)
    xp = jnp.pad(x, (0, int(pad))) if pad else x
    f = jnp.fft.rfftfreq(m, float(dt))
    h = response(f) if callable(response) else jnp.asarray(response)
    y = jnp.fft.irfft(jnp.fft.rfft(xp) * h, m)
    return y[:n].astype(x.dtype)


# ----------------------------------------------------------------------------- EN 12299 weightings
#: Parameters (REFERENCES.md §6.2) of the weighting cascade; f in Hz.
#: "step" is None (no upward step) or (f5, Q5, f6, Q6, numerator factor).
WEIGHTINGS = {
    "Wb": dict(f1=0.4, f2=100.0, f3=16.0, f4=16.0, Q4=0.55, K=1.024, step=(2.5, 0.9, 4.0, 0.95, None)),
    "Wb_env": dict(f1=0.4, f2=100.0, f3=16.0, f4=16.0, Q4=0.63, K=1.0, step=(2.5, 0.8, 4.0, 0.8, 0.4)),
    "Wc": dict(f1=0.4, f2=100.0, f3=8.0, f4=8.0, Q4=0.63, K=1.0, step=None),
    "Wd": dict(f1=0.4, f2=100.0, f3=2.0, f4=2.0, Q4=0.63, K=1.0, step=None),
    "Wk": dict(f1=0.4, f2=100.0, f3=12.5, f4=12.5, Q4=0.63, K=1.0, step=(2.37, 0.91, 3.35, 0.91, None)),
}
_Q12 = 1.0 / math.sqrt(2.0)


def _weighting_params(name: str) -> dict:
    try:
        return WEIGHTINGS[name]
    except KeyError:
        raise ValueError(f"unknown weighting {name!r}; choose from {sorted(WEIGHTINGS)}") from None


def _analog_biquads(name: str) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """The cascade as analog biquads ((b0, b1, b2), (a0, a1, a2)) in powers of s (ascending)."""
    p = _weighting_params(name)
    w1, w2, w3, w4 = (2 * math.pi * p[k] for k in ("f1", "f2", "f3", "f4"))
    quads = [
        # H_h = 1/(1 + w1/(Q1 s) + (w1/s)^2) = s^2 / (s^2 + (w1/Q1) s + w1^2)
        ((0.0, 0.0, 1.0), (w1 * w1, w1 / _Q12, 1.0)),
        # H_l = 1/(1 + s/(Q2 w2) + (s/w2)^2)
        ((1.0, 0.0, 0.0), (1.0, 1.0 / (_Q12 * w2), 1.0 / (w2 * w2))),
        # H_t = K (1 + s/w3) / (1 + s/(Q4 w4) + (s/w4)^2)
        ((p["K"], p["K"] / w3, 0.0), (1.0, 1.0 / (p["Q4"] * w4), 1.0 / (w4 * w4))),
    ]
    if p["step"] is not None:
        f5, Q5, f6, Q6, c = p["step"]
        w5, w6 = 2 * math.pi * f5, 2 * math.pi * f6
        c = (w5 / w6) ** 2 if c is None else c
        quads.append(((c, c / (Q5 * w5), c / (w5 * w5)), (1.0, 1.0 / (Q6 * w6), 1.0 / (w6 * w6))))
    return quads


def weighting(name: str, freq_hz: ArrayLike) -> Array:
    """Complex analog frequency response of an EN 12299 / ISO 2631 weighting.

    Args:
        name: ``"Wb"`` (ISO 2631-4 / EN 12299:2009, the default vertical
            weighting), ``"Wb_env"`` (ENV 12299:1999), ``"Wc"``, ``"Wd"``, ``"Wk"``.
        freq_hz: frequencies [Hz] (any shape; f = 0 gives 0).

    Returns:
        W(j 2 pi f), complex, same shape as ``freq_hz``.
    """
    f = jnp.asarray(freq_hz, dtype=float)
    s = 1j * 2 * jnp.pi * f
    h = jnp.ones_like(s)
    for (b0, b1, b2), (a0, a1, a2) in _analog_biquads(name):
        h = h * (b0 + b1 * s + b2 * s * s) / (a0 + a1 * s + a2 * s * s)
    return h


def weighting_sos(name: str, fs: float) -> Array:
    """The weighting as digital second-order sections (bilinear transform, no pre-warping)."""
    K = 2.0 * float(fs)
    rows = []
    for (b0, b1, b2), (a0, a1, a2) in _analog_biquads(name):
        # s = K (1 - q)/(1 + q), multiply through by (1 + q)^2
        num = (b0 + b1 * K + b2 * K * K, 2 * b0 - 2 * b2 * K * K, b0 - b1 * K + b2 * K * K)
        den = (a0 + a1 * K + a2 * K * K, 2 * a0 - 2 * a2 * K * K, a0 - a1 * K + a2 * K * K)
        rows.append([num[0] / den[0], num[1] / den[0], num[2] / den[0], 1.0, den[1] / den[0], den[2] / den[0]])
    return jnp.asarray(np.array(rows))


def apply_weighting(acc: ArrayLike, dt: float, name: str, *, method: str = "fft", pad: int = 0) -> Array:
    """Frequency-weight an acceleration signal.

    ``method="fft"`` (default) applies the exact analog response in the
    frequency domain (`fft_filter`, circular); ``"iir"`` runs the causal
    digital filter `weighting_sos` (bilinear, warped near Nyquist).
    """
    _weighting_params(name)
    if method == "fft":
        return fft_filter(acc, dt, lambda f: weighting(name, f), pad=pad)
    if method == "iir":
        return sosfilt(weighting_sos(name, 1.0 / float(dt)), acc)
    raise ValueError(f"method must be 'fft' or 'iir', got {method!r}")


# ----------------------------------------------------------------------------- sliding windows
def window_samples(length: float, spacing: float) -> int:
    """Number of samples in a window of ``length`` (s or m) at sample ``spacing`` (rounded, >= 1)."""
    if length <= 0 or spacing <= 0:
        raise ValueError(f"window length and sample spacing must be > 0, got {length}, {spacing}")
    return max(1, int(round(float(length) / float(spacing))))


def check_dt(dt, name: str = "dt") -> None:
    """A concrete sample interval must be a finite number > 0 (``ValueError`` naming it); traced ones pass."""
    try:
        v = float(dt)
    except (TypeError, jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        return
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0 [s], got {dt!r}")


def check_signal(x: ArrayLike, name: str, min_samples: int = 2) -> Array:
    """1-D signal with at least ``min_samples`` samples, else ``ValueError`` naming it."""
    x = jnp.asarray(x)
    if x.ndim != 1:
        raise ValueError(f"{name} must be 1-D (use jax.vmap for batches), got shape {x.shape}")
    if x.shape[0] < min_samples:
        what = "is empty" if x.shape[0] == 0 else f"has {x.shape[0]} sample(s)"
        raise ValueError(f"{name} {what}; it needs at least {min_samples} samples")
    return x


def nan_unless_finite(value: ArrayLike, *signals, axis=None) -> Array:
    """``value`` where every sample of ``signals`` is finite, NaN otherwise (a fault never reads as a pass)."""
    value = jnp.asarray(value)
    ok = jnp.asarray(True)
    for x in signals:
        if x is not None:
            ok = ok & jnp.all(jnp.isfinite(jnp.asarray(x)), axis=axis)
    return jnp.where(ok, value, jnp.asarray(jnp.nan, value.dtype))


def n_windows(n: int, window: int, step: int) -> int:
    """How many complete windows of ``window`` samples, started every ``step``, fit in ``n`` samples."""
    if window < 1 or step < 1:
        raise ValueError(f"window and step must be >= 1 sample, got {window}, {step}")
    if window > n:
        raise ValueError(f"window of {window} samples longer than the signal ({n} samples)")
    return (n - window) // step + 1


def frames(x: ArrayLike, window: int, step: int) -> Array:
    """``(n_windows, window)`` view of 1-D ``x``: row k = x[k*step : k*step + window]."""
    x = jnp.asarray(x)
    nw = n_windows(x.shape[-1], window, step)
    idx = np.arange(nw)[:, None] * step + np.arange(window)[None, :]
    return x[..., idx]


def _window_sums(x: Array, window: int, step: int) -> Array:
    n = x.shape[-1]
    nw = n_windows(n, window, step)
    g = math.gcd(window, step)
    nb = n // g
    blocks = x[..., : nb * g].reshape(x.shape[:-1] + (nb, g)).sum(-1) if g > 1 else x
    m, s = window // g, step // g
    if m <= 64:  # a few strided adds beat a prefix sum (and round better)
        stop = s * (nw - 1) + 1
        out = blocks[..., 0:stop:s]
        for j in range(1, m):
            out = out + blocks[..., j:j + stop:s]
        return out
    c = jnp.concatenate([jnp.zeros(x.shape[:-1] + (1,), x.dtype), jnp.cumsum(blocks, axis=-1)], axis=-1)
    starts = np.arange(nw) * s
    return c[..., starts + m] - c[..., starts]


def sliding_mean(x: ArrayLike, window: int, step: int = 1) -> Array:
    """Mean over windows of ``window`` samples started every ``step`` samples (last axis)."""
    x = jnp.asarray(x)
    return _window_sums(x, int(window), int(step)) / window


def sliding_rms(x: ArrayLike, window: int, step: int = 1, *, eps: float = 0.0) -> Array:
    """Root mean square over windows of ``window`` samples started every ``step`` samples.

    ``eps > 0`` returns sqrt(mean(x^2) + eps^2) (smooth at zero signal).
    """
    x = jnp.asarray(x)
    ms = jnp.maximum(_window_sums(x * x, int(window), int(step)) / window, 0.0)
    if eps > 0:
        return jnp.sqrt(ms + eps * eps)
    safe = jnp.where(ms > 0, ms, 1.0)
    return jnp.where(ms > 0, jnp.sqrt(safe), jnp.where(jnp.isnan(ms), jnp.nan, 0.0))  # NaN stays NaN


#: order statistics up to this rank from either end are found by repeated arg-max
#: extraction (O(k n)) instead of a full sort (XLA's CPU sort is slow).
_SELECT_MAX_RANK = 32


def _lerp(a, b, t):
    """NumPy's percentile interpolation (exact at both ends)."""
    d = b - a
    return jnp.where(t >= 0.5, b - d * (1.0 - t), a + d * t)


def _distinct_passes(v: Array, k: int):
    """r-th largest (0-based, r < k) of 1-D v by k passes over distinct values (ties counted)."""

    def one(carry, _):
        prev, cum = carry
        m = jnp.max(jnp.where(v < prev, v, -jnp.inf))
        cum = cum + jnp.sum(v == m).astype(jnp.int32)
        return (m, cum), (m, cum)

    init = (jnp.asarray(jnp.inf, v.dtype), jnp.zeros((), jnp.int32))
    _, (vals, cums) = jax.lax.scan(one, init, None, length=k)
    return lambda r: vals[jnp.argmax(r < cums)]  # the first pass whose copies reach rank r


def _extreme_values(x: Array, k: int, largest: bool):
    """The k most extreme order statistics of 1-D x, without a full sort.

    The top k values lie in the k groups (of any partition) with the largest
    group maxima (if an element of the top k sat in another group, the k
    chosen groups would hold k larger elements), so one pass for the group
    maxima, k arg-max steps over the groups and k passes over the k gathered
    groups suffice.  Returns
    ``stat(r)``, the r-th largest (smallest), 0-based, for r < k.
    """
    sign = 1.0 if largest else -1.0
    v = sign * x
    n = v.shape[0]
    b = max(k, int(math.sqrt(n / k)))  # elements per group
    ng = -(-n // b)                      # groups
    if ng <= 2 * k:
        stat = _distinct_passes(v, k)
    else:
        # group g = elements g, g + ng, g + 2 ng, ... (any partition works; this one reduces
        # along the major axis, which vectorises)
        groups = jnp.pad(v, (0, ng * b - n), constant_values=-jnp.inf).reshape(b, ng)

        def pick(work, _):
            i = jnp.argmax(work)
            return work.at[i].set(-jnp.inf), i

        _, chosen = jax.lax.scan(pick, jnp.max(groups, axis=0), None, length=k)
        stat = _distinct_passes(groups[:, chosen].reshape(-1), k)
    return lambda r: sign * stat(r)


def percentile(x: ArrayLike, q, axis: int | None = -1) -> Array:
    """NumPy's default (linear-interpolation) percentile; ``q`` in percent (0..100).

    For a static ``q`` near either end (the 0.15 % / 99.85 % of EN 14363, the
    maximum) the needed order statistics are selected without sorting, other
    static ``q`` sort; both give ``numpy.percentile``'s values to the last bit.
    A traced ``q`` uses ``jnp.percentile``.  No NaN handling.
    """
    x = jnp.asarray(x)
    if axis is None:
        x, axis = x.reshape(-1), -1
    if x.ndim != 1 or axis not in (-1, 0):
        return jnp.percentile(x, jnp.asarray(q), axis=axis, method="linear")
    try:
        qs = np.asarray(q, dtype=float)
    except (TypeError, jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        return jnp.percentile(x, jnp.asarray(q), axis=axis, method="linear")
    n = x.shape[0]
    if np.any(qs < 0) or np.any(qs > 100):
        raise ValueError(f"percentiles must lie in [0, 100], got {q}")
    pos = qs / 100.0 * (n - 1)
    i0 = np.floor(pos).astype(int)
    i1 = np.minimum(i0 + 1, n - 1)
    near_top = (n - i0) <= _SELECT_MAX_RANK  # i0 is the (n-1-i0)-th largest
    near_bot = (i1 + 1) <= _SELECT_MAX_RANK
    t = pos - i0
    if not np.all(near_top | near_bot):
        xs = jnp.sort(x)
        return _lerp(xs[i0], xs[i1], jnp.asarray(t, x.dtype))
    top_need = int(np.max(np.where(near_top, n - i0, 0)))
    bot_need = int(np.max(np.where(near_top, 0, i1 + 1)))
    top = _extreme_values(x, top_need, largest=True) if top_need > 0 else None
    bot = _extreme_values(x, bot_need, largest=False) if bot_need > 0 else None
    vals = []
    for a, b, tt in zip(i0.ravel(), i1.ravel(), t.ravel()):
        if top is not None and n - a <= _SELECT_MAX_RANK:  # the q near the top
            va, vb = top(n - 1 - a), top(n - 1 - b)
        else:
            va, vb = bot(a), bot(b)
        vals.append(_lerp(va, vb, tt))
    return jnp.stack(vals).reshape(qs.shape)


# ----------------------------------------------------------------------------- resampling
def to_distance(x: ArrayLike, position: ArrayLike, ds: float, n: int | None = None) -> tuple[Array, Array]:
    """Resample a time series onto a uniform distance grid.

    Args:
        x: signal sampled in time, ``(n_t,)``.
        position: distance travelled at the same instants, ``(n_t,)``,
            non-decreasing [m].
        ds: distance step [m] (static).
        n: number of distance samples (static); default from a concrete
            ``position``: floor((s_end - s_0)/ds) + 1.  Required under ``jit``/``vmap``.

    Returns:
        ``(x_s, s)``: the signal on the grid s_k = s_0 + k ds, and the grid.
    """
    position = jnp.asarray(position)
    if n is None:
        try:
            span = float(position[-1] - position[0])
        except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
            raise ValueError("to_distance needs a static n under jit/vmap") from None
        n = int(math.floor(span / ds + 1e-9)) + 1
    s = position[0] + ds * jnp.arange(n, dtype=position.dtype)
    return jnp.interp(s, position, jnp.asarray(x)), s


def to_time(x_s: ArrayLike, s: ArrayLike, position: ArrayLike) -> Array:
    """Resample a distance series ``x_s`` (on grid ``s``) back to the instants with distance ``position``."""
    return jnp.interp(jnp.asarray(position), jnp.asarray(s), jnp.asarray(x_s))
