"""Equivalent conicity of a rolling-radius-difference function Δr(y).

Pure JAX: every function here is ``jit``-able, ``vmap``-safe (batches of
Δr functions or of amplitudes) and differentiable with respect to the Δr
values and the amplitude, so that ``d(conicity)/d(profile)`` follows by the
chain rule through `contact.geometry`.  Equations, validation (EN 15302
Annex E cases E1–E9) and accuracy: ``docs/conicity.md``.

Input
-----
The first argument of every function is either an object with array
attributes ``.y`` and ``.delta_r`` (a `ContactTable`; only these two are
read) or a pair ``(y, delta_r)`` of 1-D arrays.  SI units: metres for both.

Sign convention (jaxrail, DESIGN.md): ``y`` is the lateral shift of the
wheelset to the **left**, ``delta_r = r_left - r_right``, which **increases**
with ``y`` for any wheelset that centres itself.  EN 15302 data (and many
tools) use ``y`` toward the right and ``Δr = r_right - r_left``; they map to
jaxrail by ``y_lib = -y_file``, ``Δr_lib(y_lib) = -Δr_file(-y_lib)``.  That
map mirrors the potential S(y) = ∫Δr dy (S_lib(y) = S_file(-y) + const), so
the turning points are mirrored and **every conicity defined here is
invariant under it** (tested).  A Δr that decreases with y (wrong convention)
is rejected with a ``ValueError`` when the arrays are concrete; under tracing
it yields ``valid = False`` from `conicity_details`.

Δr between the table points is a piecewise cubic Hermite interpolant:
``interpolation="pchip"`` (default; Fritsch–Butland shape-preserving slopes,
C¹, no overshoot at contact-point jumps or in dead zones) or
``interpolation="cubic"`` (natural cubic spline, C², but it rings around
steps: on EN 15302 E2/E3 it misses the reference by up to 0.025 next to the
jumps).  Beyond the table Δr is continued linearly (C¹) with the end slope of
the interpolant, or with ``end_slope`` [m/m] if given, so amplitudes that
reach past the table still give finite numbers (`conicity_details` flags
them ``extrapolated``).  S(y) = ∫Δr dy is the exact antiderivative.

Methods (amplitude ``A`` in metres)
-----------------------------------
``"en15302"`` (default)
    EN 15302 Annex B: the kinematic (Klingel) oscillation in the potential
    S(y) = ∫Δr dy between turning points y_min < y_max with
    S(y_min) = S(y_max) and A = (y_max - y_min)/2.  Its half wavelength
    ``∫ dy/ψ`` with ψ² = 2(S(y_max) - S(y))/(e r0) gives Klingel's
    tanγe = 2π² e r0 / L², in which e and r0 cancel:

        tanγe = (π / I)²,   I = ∫_{y_min}^{y_max} dy / sqrt(S(y_max) - S(y)).

    Asymmetric Δr (Δr(0) ≠ 0, E5–E9) is handled exactly: the centre
    c = (y_min + y_max)/2 solves g(c) = S(c + A) - S(c - A) = 0 (sign change on
    the knots, safeguarded Newton, then one Newton step for implicit gradients).
    I is evaluated with y = c ± A sinθ on each half, θ ∈ [0, π/2], where the
    1/sqrt singularity at the turning points cancels analytically:
    the integrand is sqrt(A (1 + sinθ) / M(θ)), M = mean of ±Δr between y
    and the nearer turning point (computed from the exact spline
    antiderivative, or, within 10 % of the half-amplitude of a turning
    point, by an 8-point Gauss rule so that nothing cancels in float32).
    Gauss–Legendre with ``n_quad`` nodes per half (default 96).

``"harmonic"``
    Harmonic linearisation (describing function) about y = 0:

        λ_h(A) = 1/(2π A) ∫_0^{2π} Δr(A sinθ) sinθ dθ,

    evaluated with the Gauss–Chebyshev (midpoint-in-θ) rule, ``2 n_quad``
    nodes.  A constant offset Δr(0) drops out.

``"regression"``
    Continuous least-squares slope of Δr/2 against y over |y| ≤ A
    (intercept free; the limit of a regression on densely, uniformly
    sampled points):

        λ_r(A) = 3/(4 A³) ∫_{-A}^{A} y Δr(y) dy,

    Gauss–Legendre with ``2 n_quad`` nodes.

All three return λ exactly for a pure cone Δr = 2λy.

NaN policy
----------
For finite inputs the returned conicity is always finite, and so are its
gradients.  Amplitudes ≤ 1e-9 m are evaluated at 1e-9 m.  Where no
oscillation exists (no sign change of g on the table range, a Δr that does
not increase, amplitude ≤ 0) the value is meaningless but finite; use
`conicity_details` (``valid`` and ``extrapolated`` masks) to screen.  In a
dead zone (Δr ≡ 0 over the whole oscillation, EN 15302 case E4 at
A ≤ 1.7 mm) the wavelength is infinite and the result is 0 (to ~1e-12).

Precision: float64 reproduces the quadrature to ~1e-10; float32 runs the
same code (nothing cancels catastrophically), with errors ~1e-5 in λ.
"""

from __future__ import annotations

from functools import partial
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxrail._spline import CubicSpline

__all__ = [
    "CONICITY_CLASSES",
    "CLASS_INVALID",
    "ConicityCharacteristics",
    "ConicityDetails",
    "characterise",
    "conicity_class",
    "conicity_details",
    "conicity_function",
    "conicity_slope",
    "equivalent_conicity",
    "negative_slope",
    "nominal_conicity",
]

METHODS = ("en15302", "harmonic", "regression")
INTERPOLATIONS = ("cubic", "pchip")
#: [Loco-hunting] Table 2 classes, in the order of `ConicityCharacteristics.class_code`.
CONICITY_CLASSES = ("HH", "HL", "MH", "ML", "LH", "LL")
#: `ConicityCharacteristics.class_code` of a characterisation that failed (a non-finite
#: C3, Cs3 or Cg3, e.g. from an unconverged contact table under ``jit``); its
#: ``class_name`` is ``"invalid"``, never one of `CONICITY_CLASSES`.
CLASS_INVALID = -1

_A_MIN = 1e-9  # m; smaller amplitudes are evaluated at this one
_M_TINY = 1e-20  # m; floor of the mean Δr in the Klingel integrand (dead zones)
_NEAR = 0.1  # relative distance (1 - sinθ) below which the inner Gauss rule is used
_N_INNER = 8
_N_NEWTON = 4


# --------------------------------------------------------------------------- input


def _as_arrays(table_or_delta_r: Any) -> tuple[Array, Array]:
    """(y, delta_r) from a ContactTable-like object or a pair; validated."""
    if hasattr(table_or_delta_r, "y") and hasattr(table_or_delta_r, "delta_r"):
        y, dr = table_or_delta_r.y, table_or_delta_r.delta_r
    elif isinstance(table_or_delta_r, (tuple, list)) and len(table_or_delta_r) == 2:
        y, dr = table_or_delta_r
    else:
        raise TypeError(
            "table_or_delta_r must have attributes .y and .delta_r (a ContactTable) "
            f"or be a (y, delta_r) pair of arrays, got {type(table_or_delta_r).__name__}"
        )
    y = jnp.asarray(y)
    dr = jnp.asarray(dr)
    dtype = jnp.result_type(y.dtype, dr.dtype, float)
    y, dr = y.astype(dtype), dr.astype(dtype)
    if y.ndim != 1 or dr.shape != y.shape:
        raise ValueError(
            f"y and delta_r must be 1-D arrays of equal length (unbatched; use jax.vmap "
            f"for batches), got shapes {y.shape} and {dr.shape}"
        )
    if y.shape[0] < 4:
        raise ValueError(f"y needs at least 4 points, got {y.shape[0]}")
    if not isinstance(y, jax.core.Tracer) and not isinstance(dr, jax.core.Tracer):
        yn, dn = np.asarray(y), np.asarray(dr)
        if not (np.all(np.isfinite(yn)) and np.all(np.isfinite(dn))):
            raise ValueError("y and delta_r must be finite")
        if not np.all(np.diff(yn) > 0):
            raise ValueError("y must be strictly increasing")
        if dn[-1] <= dn[0]:
            raise ValueError(
                "delta_r must increase with y (jaxrail convention: y to the left, "
                "delta_r = r_left - r_right; for data with y to the right and "
                "r_right - r_left use y_lib = -y_file[::-1], delta_r_lib = -delta_r_file[::-1])"
            )
    return y, dr


def _table_ok(table_or_delta_r: Any, owner: str):
    """None for a (y, delta_r) pair; for a table, raise if concretely unconverged, else its
    traced all-converged flag (an invalid table gives NaN and ``valid=False``)."""
    conv = getattr(table_or_delta_r, "converged", None)
    if conv is None:
        return None
    from jaxrail.contact.table import check_table_converged
    check_table_converged(table_or_delta_r, owner)
    return jnp.all(jnp.asarray(conv))


def _refuse(res: _Res, ok) -> _Res:
    if ok is None:
        return res
    nan = lambda x: jnp.where(ok, x, jnp.asarray(jnp.nan, x.dtype))  # noqa: E731
    return _Res(nan(res.lam), nan(res.centre), nan(res.y_min), nan(res.y_max), res.valid & ok, res.extrapolated)


def _check(method: str, interpolation: str) -> None:
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"interpolation must be one of {INTERPOLATIONS}, got {interpolation!r}")


# ------------------------------------------------------------------ Δr and S(y)


def _pchip_slopes(x: Array, v: Array) -> Array:
    """Fritsch–Butland shape-preserving knot slopes (monotone, no overshoot).

    Interior: weighted harmonic mean of the neighbouring secants where they
    have the same sign, 0 otherwise (local extrema, flat dead zones); ends:
    the one-sided three-point formula, limited to keep the shape.
    """
    h = jnp.diff(x)
    dl = jnp.diff(v) / h
    d0, d1 = dl[:-1], dl[1:]
    h0, h1 = h[:-1], h[1:]
    w1, w2 = 2 * h1 + h0, h1 + 2 * h0
    same = d0 * d1 > 0
    den = w1 * d1 + w2 * d0
    inner = jnp.where(same, (w1 + w2) * d0 * d1 / jnp.where(same, den, 1.0), 0.0)

    def end(hA, hB, dA, dB):
        e = ((2 * hA + hB) * dA - hA * dB) / (hA + hB)
        e = jnp.where(e * dA <= 0, 0.0, e)
        return jnp.where((dA * dB < 0) & (jnp.abs(e) > 3 * jnp.abs(dA)), 3 * dA, e)

    first = end(h[0], h[1], dl[0], dl[1])
    last = end(h[-1], h[-2], dl[-1], dl[-2])
    return jnp.concatenate([first[None], inner, last[None]])


class _DeltaR(eqx.Module):
    """Δr(y) as a piecewise cubic Hermite interpolant, linear beyond the table,
    with its exact antiderivative S(y)."""

    x: Array
    v: Array
    d: Array  # knot slopes
    cum: Array  # S at the knots, origin at the knot where |Δr| is smallest
    lo_slope: Array
    hi_slope: Array

    @classmethod
    def build(cls, y: Array, dr: Array, interpolation: str, end_slope=None) -> "_DeltaR":
        if interpolation == "cubic":
            d = CubicSpline.fit(y, dr).evaluate(y)[1]  # natural spline = Hermite with these slopes
        else:
            d = _pchip_slopes(y, dr)
        h = jnp.diff(y)
        piece = h * (dr[:-1] + dr[1:]) / 2 + h * h * (d[:-1] - d[1:]) / 12
        # cumulative integral measured from the knot nearest Δr = 0 (keeps |S| small
        # near the oscillation, which matters in float32)
        ref = jnp.argmin(jnp.abs(dr))
        j = jnp.arange(piece.shape[0])
        zero = jnp.zeros((1,), dr.dtype)
        right = jnp.concatenate([zero, jnp.cumsum(jnp.where(j >= ref, piece, 0.0))])
        left_p = jnp.where(j < ref, piece, 0.0)
        left = jnp.concatenate([jnp.cumsum(left_p[::-1])[::-1], zero])
        if end_slope is None:
            lo_s, hi_s = d[0], d[-1]
        else:  # NaN: the interpolant's own end slopes (one compiled program for both cases)
            es = jnp.asarray(end_slope, dr.dtype)
            lo_s = jnp.where(jnp.isnan(es), d[0], es)
            hi_s = jnp.where(jnp.isnan(es), d[-1], es)
        return cls(y, dr, d, right - left, lo_s, hi_s)

    def _piece(self, yq: Array):
        x = self.x
        n = x.shape[0]
        xc = jnp.clip(yq, x[0], x[-1])
        i = jnp.clip(jnp.searchsorted(x, xc, side="right", method="scan_unrolled") - 1, 0, n - 2)
        h = x[i + 1] - x[i]
        t = (xc - x[i]) / h
        return i, h, t

    def __call__(self, yq: Array) -> Array:
        i, h, t = self._piece(yq)
        t2, t3 = t * t, t * t * t
        val = (
            (2 * t3 - 3 * t2 + 1) * self.v[i]
            + (t3 - 2 * t2 + t) * h * self.d[i]
            + (-2 * t3 + 3 * t2) * self.v[i + 1]
            + (t3 - t2) * h * self.d[i + 1]
        )
        dl = jnp.minimum(yq - self.x[0], 0.0)
        dh = jnp.maximum(yq - self.x[-1], 0.0)
        return val + self.lo_slope * dl + self.hi_slope * dh

    def integral(self, yq: Array) -> Array:
        """S(yq) = ∫ Δr dy (exact for the interpolant and its linear continuation)."""
        i, h, t = self._piece(yq)
        t2, t3, t4 = t * t, t**3, t**4
        inner = h * (
            (t4 / 2 - t3 + t) * self.v[i]
            + (t4 / 4 - 2 * t3 / 3 + t2 / 2) * h * self.d[i]
            + (-t4 / 2 + t3) * self.v[i + 1]
            + (t4 / 4 - t3 / 3) * h * self.d[i + 1]
        )
        s = self.cum[i] + inner
        dl = jnp.minimum(yq - self.x[0], 0.0)
        dh = jnp.maximum(yq - self.x[-1], 0.0)
        return s + self.v[0] * dl + self.lo_slope * dl * dl / 2 + self.v[-1] * dh + self.hi_slope * dh * dh / 2


# ------------------------------------------------------------------- quadrature


def _gauss(n: int, a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(n)
    return (a + b) / 2 + (b - a) / 2 * x, (b - a) / 2 * w


def _klingel_nodes(n: int):
    theta, w = _gauss(n, 0.0, np.pi / 2)
    s = np.sin(theta)
    oms = np.cos(theta) ** 2 / (1.0 + s)  # 1 - sinθ without cancellation
    near = oms <= _NEAR
    sig, v = _gauss(_N_INNER, 0.0, 1.0)
    return s, oms, w, near, sig, v


class _Res(NamedTuple):
    lam: Array
    centre: Array
    y_min: Array
    y_max: Array
    valid: Array
    extrapolated: Array


def _en15302_one(f: _DeltaR, a_in: Array, n_quad: int) -> _Res:
    dt = f.v.dtype
    x0, xn = f.x[0], f.x[-1]
    a = jnp.where(a_in > _A_MIN, a_in, _A_MIN)

    # root of g(c) on constants (no derivative through the search): sign change of g
    # on the knots, regula falsi start, then safeguarded Newton steps (no loops).
    f_c, a_c = jax.lax.stop_gradient((f, a))
    xk = f_c.x
    sk = f_c.integral(jnp.concatenate([xk + a_c, xk - a_c]))
    gk = sk[: xk.shape[0]] - sk[xk.shape[0] :]
    bracketed = (gk[0] <= 0) & (gk[-1] >= 0)
    j = jnp.clip(jnp.sum(gk < 0) - 1, 0, xk.shape[0] - 2)  # g(x_j) < 0 <= g(x_j+1) for increasing g
    lo, hi, glo, ghi = xk[j], xk[j + 1], gk[j], gk[j + 1]
    den = ghi - glo
    c0 = jnp.where(den > 0, lo - glo * (hi - lo) / jnp.where(den > 0, den, 1.0), 0.5 * (lo + hi))
    c0 = jnp.clip(c0, lo, hi)
    for _ in range(_N_NEWTON):
        pts = jnp.stack([c0 + a_c, c0 - a_c])
        sv, vv = f_c.integral(pts), f_c(pts)
        gp0 = vv[0] - vv[1]
        step = jnp.where(gp0 > _M_TINY, (sv[0] - sv[1]) / jnp.where(gp0 > _M_TINY, gp0, 1.0), 0.0)
        c0 = jnp.clip(c0 - step, lo, hi)
    # one Newton step: exact value is c0, derivative is the implicit one -g_θ/g_c
    ends = jnp.stack([c0 + a, c0 - a])
    s_end, v_end = f.integral(ends), f(ends)
    gp = v_end[0] - v_end[1]
    ok = gp > _M_TINY
    c = c0 - jnp.where(ok, (s_end[0] - s_end[1]) / jnp.where(ok, gp, 1.0), 0.0)

    s, oms, w, near, sig, v = _klingel_nodes(n_quad)
    s_f, oms_f, w_f = (jnp.asarray(q[~near], dt) for q in (s, oms, w))
    s_n, oms_n, w_n = (jnp.asarray(q[near], dt) for q in (s, oms, w))
    sig, v = jnp.asarray(sig, dt), jnp.asarray(v, dt)
    nf, nn = s_f.shape[0], s_n.shape[0]

    # all antiderivative evaluations in one call: both turning points, far nodes of both halves
    s_all = f.integral(jnp.concatenate([jnp.stack([c + a, c - a]), c + a * s_f, c - a * s_f]))
    st_up, st_lo = s_all[0], s_all[1]
    m_far_up = (st_up - s_all[2 : 2 + nf]) / (a * oms_f)
    m_far_lo = (st_lo - s_all[2 + nf :]) / (a * oms_f)
    # near the turning points: mean of ±Δr on [y_k, y_t] by Gauss (no cancellation)
    off = (a * s_n)[:, None] + (a * oms_n)[:, None] * sig[None, :]  # distance from c, shape (nn, 8)
    v_all = f(jnp.concatenate([(c + off).reshape(-1), (c - off).reshape(-1)]))
    m_near_up = v_all[: nn * _N_INNER].reshape(nn, _N_INNER) @ v
    m_near_lo = -(v_all[nn * _N_INNER :].reshape(nn, _N_INNER) @ v)

    total = jnp.zeros((), dt)
    for mk, sk, wk in ((m_far_up, s_f, w_f), (m_far_lo, s_f, w_f), (m_near_up, s_n, w_n), (m_near_lo, s_n, w_n)):
        mk_safe = jnp.where(mk > _M_TINY, mk, _M_TINY)
        total = total + jnp.sum(wk * jnp.sqrt(a * (1.0 + sk) / mk_safe))
    lam = (jnp.pi / total) ** 2
    y_min, y_max = c - a, c + a
    valid = bracketed & (a_in > 0)
    extrap = (y_min < x0) | (y_max > xn)
    return _Res(lam, c, y_min, y_max, valid, extrap)


def _harmonic_one(f: _DeltaR, a_in: Array, n_quad: int) -> _Res:
    dt = f.v.dtype
    a = jnp.where(a_in > _A_MIN, a_in, _A_MIN)
    n = 2 * n_quad
    u = jnp.asarray(np.cos((2 * np.arange(1, n + 1) - 1) * np.pi / (2 * n)), dt)
    lam = jnp.sum(f(a * u) * u) / (n * a)
    zero = jnp.zeros((), dt)
    extrap = (-a < f.x[0]) | (a > f.x[-1])
    return _Res(lam, zero, -a, a, a_in > 0, extrap)


def _regression_one(f: _DeltaR, a_in: Array, n_quad: int) -> _Res:
    dt = f.v.dtype
    a = jnp.where(a_in > _A_MIN, a_in, _A_MIN)
    x, w = (jnp.asarray(q, dt) for q in _gauss(2 * n_quad, -1.0, 1.0))
    # 3/(4A^3) ∫_{-A}^{A} y Δr dy  with y = A x:  3/(4A) ∫_{-1}^{1} x Δr(Ax) dx
    lam = 0.75 * jnp.sum(w * x * f(a * x)) / a
    zero = jnp.zeros((), dt)
    extrap = (-a < f.x[0]) | (a > f.x[-1])
    return _Res(lam, zero, -a, a, a_in > 0, extrap)


_KERNELS = {"en15302": _en15302_one, "harmonic": _harmonic_one, "regression": _regression_one}


@partial(jax.jit, static_argnames=("method", "interpolation", "n_quad"))
def _core(y, dr, amplitude, end_slope, method: str, interpolation: str, n_quad: int) -> _Res:
    f = _DeltaR.build(y, dr, interpolation, end_slope)
    amp = jnp.asarray(amplitude, y.dtype)
    flat = amp.reshape(-1)
    res = jax.vmap(lambda a: _KERNELS[method](f, a, n_quad))(flat)
    return _Res(*(r.reshape(amp.shape) for r in res))


def _run(table_or_delta_r, amplitude, method, interpolation, n_quad, end_slope) -> _Res:
    _check(method, interpolation)
    if n_quad < 8:
        raise ValueError(f"n_quad must be >= 8, got {n_quad}")
    ok = _table_ok(table_or_delta_r, "conicity")
    y, dr = _as_arrays(table_or_delta_r)
    end_slope = jnp.asarray(jnp.nan if end_slope is None else end_slope, y.dtype)
    return _refuse(_core(y, dr, jnp.asarray(amplitude, y.dtype), end_slope, method, interpolation, int(n_quad)),
                   ok)


# ---------------------------------------------------------------- public API


def equivalent_conicity(
    table_or_delta_r: Any,
    amplitude: ArrayLike,
    method: str = "en15302",
    *,
    interpolation: str = "pchip",
    n_quad: int = 96,
    end_slope: ArrayLike | None = None,
) -> Array:
    """Equivalent conicity λ(A) (tanγe, dimensionless) of Δr(y).

    Args:
        table_or_delta_r: object with ``.y`` and ``.delta_r`` (ContactTable) or
            a ``(y, delta_r)`` pair; metres; jaxrail sign convention (module doc).
        amplitude: lateral amplitude A [m], scalar or any-shape array.  For
            ``"en15302"`` it is half the peak-to-peak excursion,
            (y_max - y_min)/2, of the kinematic oscillation; for
            ``"harmonic"``/``"regression"`` the amplitude about y = 0.
        method: ``"en15302"`` (default), ``"harmonic"`` or ``"regression"``.
        interpolation: ``"pchip"`` (shape-preserving Fritsch–Butland Hermite
            cubic, C¹, default: no overshoot at contact jumps or dead zones) or
            ``"cubic"`` (natural cubic spline, C²).
        n_quad: quadrature nodes per half oscillation (static).
        end_slope: dΔr/dy [m/m] with which Δr is continued linearly beyond
            both table ends; default ``None``: the interpolant's own end slope.

    Returns:
        Array of the shape of ``amplitude``; finite for finite inputs (see the
        module's NaN policy and `conicity_details` for the ``valid`` mask).
    """
    return _run(table_or_delta_r, amplitude, method, interpolation, n_quad, end_slope).lam


def conicity_function(
    table_or_delta_r: Any,
    amplitudes: ArrayLike,
    method: str = "en15302",
    *,
    interpolation: str = "pchip",
    n_quad: int = 96,
    end_slope: ArrayLike | None = None,
) -> Array:
    """The conicity function λ(A) on an array of amplitudes [m] (vectorised)."""
    return equivalent_conicity(
        table_or_delta_r, amplitudes, method, interpolation=interpolation, n_quad=n_quad, end_slope=end_slope
    )


def nominal_conicity(table_or_delta_r: Any, method: str = "en15302", **kw) -> Array:
    """Nominal conicity C3 = λ(3 mm) (EN 15302 / TSI reference amplitude)."""
    return equivalent_conicity(table_or_delta_r, 3e-3, method, **kw)


class ConicityDetails(eqx.Module):
    """Conicity with the oscillation it belongs to and validity masks.

    Attributes (all of the amplitude's shape):
        conicity: λ(A), as `equivalent_conicity`.
        amplitude: A [m].
        centre: oscillation centre c = (y_min + y_max)/2 [m] (``en15302``; 0 otherwise).
        y_min, y_max: turning points [m] (``c ∓ A``).
        valid: an oscillation of this amplitude exists: A > 0 and, for
            ``en15302``, S(c+A) - S(c-A) changes sign for c on the table range.
        extrapolated: a turning point (or the interval |y| ≤ A) lies beyond the
            table, where Δr is the linear continuation of the end slope.
    """

    conicity: Array
    amplitude: Array
    centre: Array
    y_min: Array
    y_max: Array
    valid: Array
    extrapolated: Array


def conicity_details(
    table_or_delta_r: Any,
    amplitude: ArrayLike,
    method: str = "en15302",
    *,
    interpolation: str = "pchip",
    n_quad: int = 96,
    end_slope: ArrayLike | None = None,
) -> ConicityDetails:
    """`equivalent_conicity` plus centre, turning points and ``valid``/``extrapolated`` masks."""
    r = _run(table_or_delta_r, amplitude, method, interpolation, n_quad, end_slope)
    amp = jnp.broadcast_to(jnp.asarray(amplitude, r.lam.dtype), r.lam.shape)
    return ConicityDetails(r.lam, amp, r.centre, r.y_min, r.y_max, r.valid, r.extrapolated)


def conicity_slope(
    table_or_delta_r: Any,
    amplitudes: ArrayLike,
    method: str = "en15302",
    **kw,
) -> Array:
    """dλ/dA [1/m] at each amplitude (exact derivative of the smooth λ(A), by forward mode)."""
    y, dr = _as_arrays(table_or_delta_r)
    amps = jnp.asarray(amplitudes, y.dtype)
    _, tangent = jax.jvp(
        lambda a: equivalent_conicity((y, dr), a, method, **kw), (amps,), (jnp.ones_like(amps),)
    )
    return tangent


def negative_slope(
    table_or_delta_r: Any,
    amplitudes: ArrayLike | None = None,
    method: str = "en15302",
    *,
    tol: float = 0.0,
    **kw,
) -> Array:
    """Mask of amplitudes where λ(A) decreases, dλ/dA < -tol [1/m] ([Zhang2025], Fig. 7).

    A negative slope of the conicity function (typical of hollow-worn treads)
    goes with supercritical Hopf bifurcations in [Zhang2025].  Default amplitudes:
    1 … 6 mm in steps of 0.25 mm.
    """
    if amplitudes is None:
        amplitudes = np.arange(1.0, 6.0 + 1e-9, 0.25) * 1e-3
    return conicity_slope(table_or_delta_r, amplitudes, method, **kw) < -tol


# ------------------------------------------------------------ characterisation


def conicity_class(c3: ArrayLike, cs3: ArrayLike, cg3: ArrayLike) -> Array:
    """[Loco-hunting] Table 2 class code (index into `CONICITY_CLASSES`).

    First letter from Cs3: H if Cs3 > 1.05·C3, M if 0.95·C3 ≤ Cs3 ≤ 1.05·C3,
    L if Cs3 < 0.95·C3.  Second letter from Cg3: H if Cg3 ≥ C3, else L.
    Code = 2·(H,M,L → 0,1,2) + (H,L → 0,1): HH=0, HL=1, MH=2, ML=3, LH=4, LL=5;
    `CLASS_INVALID` (-1) when C3, Cs3 or Cg3 is not finite (NaN compares false, which
    would otherwise read as the plausible class "ML").
    """
    c3, cs3, cg3 = jnp.asarray(c3), jnp.asarray(cs3), jnp.asarray(cg3)
    s_idx = jnp.where(cs3 > 1.05 * c3, 0, jnp.where(cs3 < 0.95 * c3, 2, 1))
    g_idx = jnp.where(cg3 >= c3, 0, 1)
    finite = jnp.isfinite(c3) & jnp.isfinite(cs3) & jnp.isfinite(cg3)
    return jnp.where(finite, 2 * s_idx + g_idx, CLASS_INVALID).astype(jnp.int32)


class ConicityCharacteristics(eqx.Module):
    """Scalar characteristics of a conicity function (one Δr; batched under vmap).

    Attributes:
        c3: nominal conicity λ(3 mm).
        cs3: mean of λ(A) for A = 0.5, 0.6, …, 3.0 mm ([Loco-hunting] "below 3 mm").
        cg3: mean of λ(A) for A = 3.0, 3.1, …, 7.0 mm ([Loco-hunting] "3 to 7 mm").
        class_code: [Loco-hunting] Table 2 class, index into `CONICITY_CLASSES`
            (`class_name` gives the string); `CLASS_INVALID` (-1, name ``"invalid"``)
            for an invalid table or non-finite characteristics.
        lambdas_1to6: λ at A = 1, 2, …, 6 mm (shape (..., 6)).
        polach_per_mm: Polach's UIC 518 nonlinear parameter
            (λ(4 mm) - λ(2 mm))/2, the change of conicity per 1 mm of amplitude
            around 3 mm (unit: 1/mm; ×1000 for 1/m).
        k_std: [Zhang2025] eq. (2), population standard deviation of λ(1..6 mm).
        delta_lambda_n: [Zhang2025] nonlinear factor ΔλN = sign(λ4 - λ2)·K.
        lambda_g: [Zhang2025] revised conicity λG = λ3 - ΔλN.
        min_slope: min of dλ/dA over A = 1 … 6 mm (0.25 mm steps) [1/m].
        has_negative_slope: ``min_slope < 0`` ([Zhang2025], Fig. 7).
        valid: every amplitude used gave a valid oscillation (`conicity_details`).
    """

    c3: Array
    cs3: Array
    cg3: Array
    class_code: Array
    lambdas_1to6: Array
    polach_per_mm: Array
    k_std: Array
    delta_lambda_n: Array
    lambda_g: Array
    min_slope: Array
    has_negative_slope: Array
    valid: Array

    @property
    def class_name(self):
        """Class string(s) ``"HH"`` … ``"LL"``, ``"invalid"`` for `CLASS_INVALID` (needs
        concrete values)."""
        code = np.asarray(self.class_code)
        names = np.asarray(CONICITY_CLASSES + ("invalid",))[np.where(code < 0, len(CONICITY_CLASSES), code)]
        return str(names) if names.ndim == 0 else names


_CS3_GRID = np.round(np.arange(0.5, 3.0 + 1e-9, 0.1), 10) * 1e-3
_CG3_GRID = np.round(np.arange(3.0, 7.0 + 1e-9, 0.1), 10) * 1e-3
_K_GRID = np.arange(1.0, 7.0) * 1e-3
_SLOPE_GRID = np.arange(1.0, 6.0 + 1e-9, 0.25) * 1e-3


def characterise(
    table_or_delta_r: Any,
    method: str = "en15302",
    *,
    interpolation: str = "pchip",
    n_quad: int = 96,
    end_slope: ArrayLike | None = None,
) -> ConicityCharacteristics:
    """C3, Cs3, Cg3, [Loco-hunting] class, Polach parameter, K, ΔλN, λG and slope flag.

    Definitions in `ConicityCharacteristics`.  Differentiable (except the
    class code and the flags) and vmappable over Δr batches.
    """
    ok = _table_ok(table_or_delta_r, "characterise")
    y, dr = _as_arrays(table_or_delta_r)
    grids = [_CS3_GRID, _CG3_GRID, _K_GRID, _SLOPE_GRID]
    amps = jnp.asarray(np.concatenate(grids), y.dtype)
    # one forward-mode pass gives λ and dλ/dA at every amplitude (the amplitudes are independent)
    res, tangent = jax.jvp(
        lambda a: _run((y, dr), a, method, interpolation, n_quad, end_slope), (amps,), (jnp.ones_like(amps),)
    )
    lam = res.lam
    slope = tangent.lam[-len(_SLOPE_GRID) :]
    n1, n2, n3 = len(_CS3_GRID), len(_CG3_GRID), len(_K_GRID)
    cs3 = jnp.mean(lam[:n1])
    cg3 = jnp.mean(lam[n1 : n1 + n2])
    l16 = lam[n1 + n2 : n1 + n2 + n3]
    c3 = l16[2]
    l2, l4 = l16[1], l16[3]
    k = jnp.sqrt(jnp.mean((l16 - jnp.mean(l16)) ** 2))
    dln = jnp.sign(l4 - l2) * k
    min_slope = jnp.min(slope)
    if ok is not None:   # an unconverged (traced) table: every characteristic NaN, valid False
        nan = lambda x: jnp.where(ok, x, jnp.asarray(jnp.nan, x.dtype))  # noqa: E731
        c3, cs3, cg3, l16, k, dln, min_slope = map(nan, (c3, cs3, cg3, l16, k, dln, min_slope))
        l2, l4 = nan(l2), nan(l4)
    return ConicityCharacteristics(
        c3=c3,
        cs3=cs3,
        cg3=cg3,
        class_code=conicity_class(c3, cs3, cg3) if ok is None else jnp.where(
            ok, conicity_class(c3, cs3, cg3), CLASS_INVALID).astype(jnp.int32),
        lambdas_1to6=l16,
        polach_per_mm=(l4 - l2) / 2,
        k_std=k,
        delta_lambda_n=dln,
        lambda_g=c3 - dln,
        min_slope=min_slope,
        has_negative_slope=min_slope < 0,
        valid=jnp.all(res.valid) & (True if ok is None else ok),
    )
