"""Kalker's linear creep coefficients C11, C22, C23, C33 and creep coefficients f_ij.

Table: Kalker (1967; 1990, *Three-dimensional elastic bodies in rolling
contact*, Table E.3), as held by CONTACT ``m_hertz.f90::linrol`` (REFERENCES.md
§3.1): rows g = a/b = 0.1 ... 1 and b/a = 0.9 ... 0.1, columns nu = 0, 0.25,
0.5.  ``a`` is the semi-axis along the rolling direction x, ``b`` the lateral one.

Interpolation in a/b (smooth, C2): a natural cubic spline of ln C_ij in
t = ln(a/b) through the 19 table rows of each nu column.  It reproduces the
table points exactly and has continuous first and second derivatives across
the nodes (CONTACT itself interpolates linearly in g between rows; the two
differ by < 1 % between nodes, see docs/creep.md).

Beyond the table (a/b < 0.1 or b/a < 0.1): the asymptotic forms of
REFERENCES.md §3.1 (a << b: C11 = pi^2/(4(1-nu)), ...; a >> b with
Lambda = ln(16/g^2)), times a correction exp(r(d)) that matches value and
slope of the table at its edge and decays to 1 further out::

    r(d) = (r_e + (r_e' + r_e/lambda) d) exp(-d/lambda),  lambda = 0.5,

with d the distance in ln(a/b) beyond the last row, r_e and r_e' the mismatch
of ln C and of its slope between table and asymptote at the edge.  The result
is C1 across the table edge and tends to the asymptote (within 0.1 % for
d > 5, i.e. a/b < 7e-4 or > 1500).

Interpolation in nu (REFERENCES.md §3.1 lists two schemes; pick with
``scheme``, static):

* ``"contact"`` (default; sourced, CONTACT ``linrol``): a parabola in 1/C
  through nu = 0, 0.25, 0.5::

      1/C(nu) = 8(nu-0.25)(nu-0.5)/C(0) - 16 nu(nu-0.5)/C(0.25) + 8 nu(nu-0.25)/C(0.5)

  (uses the nu = 0 column, whose C33 entries are unverified);
* ``"linear"``: linear in nu through the nu = 0.25 and 0.5 columns
  (extrapolated below 0.25), as the independent implementation that
  tabulates nu = 0.3.

At a/b = 1, nu = 0.3: "contact" gives C11 = 4.300, C22 = 3.7285, C23 = 1.5003,
C33 = 1.1848; "linear" gives 4.336, 3.732, 1.502, 1.184.

Evaluation (``method``, static)
-------------------------------
``"exact"`` evaluates the definition above directly (spline in ln(a/b) for the
12 columns, 12 exp, the nu combination, both asymptotic branches): ~0.4 us per
contact on the 2-core CPU.  ``"fast"`` (default) evaluates the same function
from a table built once at import:

* inside the table, a piecewise **quintic Hermite** interpolant on a uniform grid
  in u = a/b (a <= b), u = 2 - b/a (a > b), the variable in which the 19 table
  rows are equally spaced (u = 0.1 ... 1.9; u is C1 in a/b); 32 cells per row
  interval, each matching value, first and second derivative of the exact column
  function at both ends, so it is C2 and reproduces the table rows exactly.  The
  tabulated functions are those the nu schemes combine linearly (1/C_j for
  "contact", C_j for "linear"), so the nu combination of a cell's polynomials is
  again one polynomial: for a concrete scalar nu (the usual case, a material
  constant) the four combined polynomials are pre-built (cached per nu value)
  and each contact costs an index computation, 24 table reads, four degree-5
  Horner evaluations and four reciprocals; for a traced nu (``grad`` w.r.t. nu,
  a per-contact nu) the 12 column polynomials are combined per contact;
* beyond the table, the same asymptote x exp(r(d)) as "exact", written without
  logarithms (one log, two sqrt, five exp per contact).

Measured (tests/test_kalker.py, docs/creep.md): fast vs exact <= 2e-11 relative
(both schemes, nu in [0, 0.5], 1e-5 <= a/b <= 1e5); in float32 both methods are within
2e-6 of float64.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

__all__ = ["KALKER_TABLE", "kalker_coefficients", "creep_coefficients", "NU_SCHEMES", "KALKER_METHODS"]

NU_SCHEMES = ("contact", "linear")
KALKER_METHODS = ("fast", "exact")

# rows: a/b = 0.1..1.0, then b/a = 0.9..0.1 ; columns: C11(0, .25, .5), C22(...), C23(...), C33(...)
_TABLE_ROWS = (
    (2.51, 3.31, 4.85, 2.51, 2.52, 2.53, 0.334, 0.473, 0.731, 6.42, 8.28, 11.7),
    (2.59, 3.37, 4.81, 2.59, 2.63, 2.66, 0.483, 0.603, 0.809, 3.46, 4.27, 5.66),
    (2.68, 3.44, 4.80, 2.68, 2.75, 2.81, 0.607, 0.715, 0.889, 2.49, 2.96, 3.72),
    (2.78, 3.53, 4.82, 2.78, 2.88, 2.98, 0.720, 0.823, 0.977, 2.02, 2.32, 2.77),
    (2.88, 3.62, 4.83, 2.88, 3.01, 3.14, 0.827, 0.929, 1.07, 1.74, 1.93, 2.22),
    (2.98, 3.72, 4.91, 2.98, 3.14, 3.31, 0.930, 1.03, 1.18, 1.56, 1.68, 1.86),
    (3.09, 3.81, 4.97, 3.09, 3.28, 3.48, 1.03, 1.14, 1.29, 1.43, 1.50, 1.60),
    (3.19, 3.91, 5.05, 3.19, 3.41, 3.65, 1.13, 1.25, 1.40, 1.34, 1.37, 1.42),
    (3.29, 4.01, 5.12, 3.29, 3.54, 3.82, 1.23, 1.36, 1.51, 1.27, 1.27, 1.27),
    (3.40, 4.12, 5.20, 3.40, 3.67, 3.98, 1.33, 1.47, 1.63, 1.21, 1.19, 1.16),
    (3.51, 4.22, 5.30, 3.51, 3.81, 4.16, 1.44, 1.59, 1.77, 1.16, 1.11, 1.06),
    (3.65, 4.36, 5.42, 3.65, 3.99, 4.39, 1.58, 1.75, 1.94, 1.10, 1.04, 0.954),
    (3.82, 4.54, 5.58, 3.82, 4.21, 4.67, 1.76, 1.95, 2.18, 1.05, 0.965, 0.852),
    (4.06, 4.78, 5.80, 4.06, 4.50, 5.04, 2.01, 2.23, 2.50, 1.01, 0.892, 0.751),
    (4.37, 5.10, 6.11, 4.37, 4.90, 5.56, 2.35, 2.62, 2.96, 0.958, 0.819, 0.650),
    (4.84, 5.57, 6.57, 4.84, 5.48, 6.31, 2.88, 3.24, 3.70, 0.912, 0.747, 0.549),
    (5.57, 6.34, 7.34, 5.57, 6.40, 7.51, 3.79, 4.32, 5.01, 0.868, 0.674, 0.446),
    (6.96, 7.78, 8.82, 6.96, 8.14, 9.79, 5.72, 6.63, 7.89, 0.828, 0.601, 0.341),
    (10.7, 11.7, 12.9, 10.7, 12.8, 16.0, 12.2, 14.6, 18.0, 0.795, 0.526, 0.228),
)

KALKER_TABLE = np.asarray(_TABLE_ROWS, dtype=np.float64)
"""Kalker's table, shape (19, 12): rows a/b = 0.1..1, b/a = 0.9..0.1; columns
C11, C22, C23, C33 each at nu = 0, 0.25, 0.5 (REFERENCES.md §3.1)."""

_A_OVER_B = np.concatenate([np.arange(1, 11) / 10.0, 10.0 / np.arange(9, 0, -1)])
_KNOTS = np.log(_A_OVER_B)  # strictly increasing, ln(a/b) in [-2.303, 2.303]
_T_MIN, _T_MAX = float(_KNOTS[0]), float(_KNOTS[-1])
_LAMBDA = 0.5


def _natural_spline_m(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Knot second derivatives of the natural cubic spline (NumPy, at import)."""
    n = x.size
    h = np.diff(x)
    A = np.zeros((n, n))
    r = np.zeros((n,) + y.shape[1:])
    A[0, 0] = A[-1, -1] = 1.0
    for i in range(1, n - 1):
        A[i, i - 1], A[i, i], A[i, i + 1] = h[i - 1], 2.0 * (h[i - 1] + h[i]), h[i]
        r[i] = 6.0 * ((y[i + 1] - y[i]) / h[i] - (y[i] - y[i - 1]) / h[i - 1])
    return np.linalg.solve(A, r)


_LOGC = np.log(KALKER_TABLE)  # (19, 12)
_M2 = _natural_spline_m(_KNOTS, _LOGC)  # (19, 12)
# end slopes d lnC / dt of the natural spline (per column)
_H0, _H1 = _KNOTS[1] - _KNOTS[0], _KNOTS[-1] - _KNOTS[-2]
_SLOPE_LO = (_LOGC[1] - _LOGC[0]) / _H0 - _H0 / 6.0 * (2.0 * _M2[0] + _M2[1])
_SLOPE_HI = (_LOGC[-1] - _LOGC[-2]) / _H1 + _H1 / 6.0 * (_M2[-2] + 2.0 * _M2[-1])


def _spline_logc(t: Array) -> Array:
    """ln C of the 12 columns at t inside [t_min, t_max]; shape t.shape + (12,)."""
    dtype = t.dtype
    knots = jnp.asarray(_KNOTS, dtype)
    i = jnp.sum(t[..., None] >= knots[1:-1], axis=-1)  # 0..17, O(19) compares
    x0, x1 = knots[i], knots[i + 1]
    h = (x1 - x0)[..., None]
    tt = ((t - x0)[..., None]) / h
    y = jnp.asarray(_LOGC, dtype)
    m2 = jnp.asarray(_M2, dtype)
    y0, y1, m0, m1 = y[i], y[i + 1], m2[i], m2[i + 1]
    u = 1.0 - tt
    return u * y0 + tt * y1 + h * h / 6.0 * ((u**3 - u) * m0 + (tt**3 - tt) * m1)


def _nu_weights(nu: Array, scheme: str):
    """Weights on the nu = 0, 0.25, 0.5 columns; the scheme decides how they combine."""
    if scheme == "contact":  # parabola in 1/C (Lagrange weights on 1/C_i)
        return (8.0 * (nu - 0.25) * (nu - 0.5), -16.0 * nu * (nu - 0.5), 8.0 * nu * (nu - 0.25))
    if scheme == "linear":  # linear in C through 0.25 and 0.5
        return (jnp.zeros_like(nu), (0.5 - nu) / 0.25, (nu - 0.25) / 0.25)
    raise ValueError(f"kalker_coefficients: scheme must be one of {NU_SCHEMES}, got {scheme!r}")


def _combine_nu(logc: Array, dlogc: Array | None, nu: Array, scheme: str):
    """Combine the three nu columns (last axis 3) -> (ln C, d ln C/dt)."""
    w = _nu_weights(nu, scheme)
    c = jnp.exp(logc)
    if scheme == "contact":
        inv = w[0] * (1.0 / c[..., 0]) + w[1] * (1.0 / c[..., 1]) + w[2] * (1.0 / c[..., 2])
        out = -jnp.log(inv)
        if dlogc is None:
            return out, None
        dinv = -(w[0] * dlogc[..., 0] / c[..., 0] + w[1] * dlogc[..., 1] / c[..., 1] + w[2] * dlogc[..., 2] / c[..., 2])
        return out, -dinv / inv
    cc = w[0] * c[..., 0] + w[1] * c[..., 1] + w[2] * c[..., 2]
    out = jnp.log(cc)
    if dlogc is None:
        return out, None
    dcc = w[0] * c[..., 0] * dlogc[..., 0] + w[1] * c[..., 1] * dlogc[..., 1] + w[2] * c[..., 2] * dlogc[..., 2]
    return out, dcc / cc


def _asym_small(g, nu):
    """a << b (g = a/b -> 0): ln of (C11, C22, C23, C33)."""
    pi = jnp.pi
    c11 = pi**2 / (4.0 * (1.0 - nu)) * jnp.ones_like(g)
    c22 = pi**2 / 4.0 * jnp.ones_like(g)
    c23 = pi * jnp.sqrt(g) / (3.0 * (1.0 - nu)) * (1.0 + nu * (jnp.log(16.0 / g) - 5.0))
    c33 = pi**2 / (16.0 * (1.0 - nu) * g)
    return jnp.log(jnp.stack([c11, c22, c23, c33], axis=-1))


def _asym_large(g, nu):
    """a >> b (g = b/a -> 0), Lambda = ln(16/g^2): ln of (C11, C22, C23, C33)."""
    pi = jnp.pi
    lam = jnp.log(16.0 / (g * g))
    ln4 = math.log(4.0)
    c11 = 2.0 * pi / ((lam - 2.0 * nu) * g) * (1.0 + (3.0 - ln4) / (lam - 2.0 * nu))
    den = (1.0 - nu) * lam + 2.0 * nu
    c22 = (2.0 * pi / g) * (1.0 + (1.0 - nu) * (3.0 - ln4) / den) / den
    c23 = 2.0 * pi / (3.0 * g**1.5 * ((1.0 - nu) * lam - 2.0 + 4.0 * nu))
    c33 = pi / 4.0 * (1.0 - (nu * lam - 2.0) / ((1.0 - nu) * lam - 2.0 + 4.0 * nu))
    return jnp.log(jnp.stack([c11, c22, c23, c33], axis=-1))


def _is_concrete(*xs) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in xs)


def kalker_coefficients(a_over_b: ArrayLike, nu: ArrayLike, *, scheme: str = "contact", method: str = "fast"):
    """Kalker's linear creep coefficients (C11, C22, C23, C33) at ellipse ratio a/b and nu.

    Smooth (C2 inside the table, C1 at its edges), ``jit``/``vmap``/``grad``-safe
(both methods).

    Args:
        a_over_b: a/b > 0, a along the rolling direction (any positive value; the
            asymptotic forms take over beyond 0.1 <= a/b <= 10).
        nu: Poisson's ratio in [0, 0.5].
        scheme: nu interpolation, ``"contact"`` (parabola in 1/C, default) or
            ``"linear"`` (see the module docstring); static.
        method: ``"fast"`` (default: quintic Hermite table in u, see the module
            docstring; <= 3e-11 relative from ``"exact"``, identical at the
            table rows) or ``"exact"`` (the defining spline, evaluated
            directly; ~10x slower); static.

    Returns:
        Tuple (C11, C22, C23, C33), each broadcast to the shape of the inputs.

    Raises:
        ValueError: with concrete inputs, for a_over_b <= 0 or non-finite, or nu
            outside [0, 0.5].
    """
    if scheme not in NU_SCHEMES:
        raise ValueError(f"kalker_coefficients: scheme must be one of {NU_SCHEMES}, got {scheme!r}")
    if method not in KALKER_METHODS:
        raise ValueError(f"kalker_coefficients: method must be one of {KALKER_METHODS}, got {method!r}")
    dtype = jnp.result_type(float, a_over_b, nu)  # Python scalars weakly typed
    g = jnp.asarray(a_over_b, dtype)
    nu = jnp.asarray(nu, dtype)
    if _is_concrete(a_over_b, nu):
        gv, nv = np.asarray(g), np.asarray(nu)
        if not np.all(np.isfinite(gv)) or np.any(gv <= 0):
            raise ValueError("kalker_coefficients: a_over_b must be finite and > 0")
        if not np.all(np.isfinite(nv)) or np.any(nv < 0) or np.any(nv > 0.5):
            raise ValueError("kalker_coefficients: nu must be in [0, 0.5]")
    if method == "exact":
        return _kalker_core(g, nu, scheme=scheme)
    # a concrete scalar nu (the usual case: a material constant) selects the table
    # pre-combined in nu (4 instead of 12 column polynomials per contact)
    nu_value = float(np.asarray(nu)) if _is_concrete(nu) and np.size(nu) == 1 else None
    return _kalker_fast(g, nu, scheme=scheme, nu_value=nu_value)


def _edge_match(nu, scheme, dtype):
    """Matching of the asymptotes to the table edges: functions of nu only.

    Returns, per side (lo: a/b < 0.1, hi: a/b > 10), the mismatch r_e of ln C
    between table and asymptote at the edge and the coefficient
    r_e' + r_e/lambda of the continuation r(d) = (r_e + (r_e' + r_e/lambda) d)
    exp(-d/lambda), each of shape nu.shape + (4,)."""

    def edge(k, slopes):
        lc = jnp.broadcast_to(jnp.asarray(_LOGC[k].reshape(4, 3), dtype), nu.shape + (4, 3))
        dl = jnp.broadcast_to(jnp.asarray(slopes.reshape(4, 3), dtype), nu.shape + (4, 3))
        return _combine_nu(lc, dl, nu[..., None], scheme)

    lo_val, lo_slope = edge(0, _SLOPE_LO)
    hi_val, hi_slope = edge(-1, _SLOPE_HI)
    a_lo_e, da_lo_e = jax.jvp(lambda tt: _asym_small(jnp.exp(tt), nu),
                              (jnp.full(nu.shape, _T_MIN, dtype),), (jnp.ones(nu.shape, dtype),))
    a_hi_e, da_hi_e = jax.jvp(lambda tt: _asym_large(jnp.exp(-tt), nu),
                              (jnp.full(nu.shape, _T_MAX, dtype),), (jnp.ones(nu.shape, dtype),))
    r_lo_e = lo_val - a_lo_e
    dr_lo_e = -(lo_slope - da_lo_e)  # d/dd = -d/dt
    r_hi_e = hi_val - a_hi_e
    dr_hi_e = hi_slope - da_hi_e
    return (r_lo_e, dr_lo_e + r_lo_e / _LAMBDA), (r_hi_e, dr_hi_e + r_hi_e / _LAMBDA)


@functools.partial(jax.jit, static_argnames="scheme")
def _kalker_core(g, nu, *, scheme):
    """The exact evaluation (``method="exact"``): spline of ln C in ln(a/b), nu combination."""
    dtype = g.dtype
    # nu is NOT broadcast to g: nu-only terms (table edges, asymptote matching) stay
    # scalar when nu is (the usual case), also under vmap over contacts
    nu = jnp.clip(nu, 0.0, 0.5)
    t = jnp.log(jnp.maximum(g, jnp.finfo(dtype).tiny))
    out_shape = jnp.broadcast_shapes(t.shape, nu.shape)

    # inside the table
    # where-based clamps (jnp.clip would halve the derivative exactly at the edges)
    tin = jnp.where(t < _T_MIN, _T_MIN, jnp.where(t > _T_MAX, _T_MAX, t))
    logc = _spline_logc(tin).reshape(t.shape + (4, 3))
    log_in, _ = _combine_nu(logc, None, nu[..., None], scheme)  # (..., 4)

    (r_lo_e, c_lo), (r_hi_e, c_hi) = _edge_match(nu, scheme, dtype)

    # asymptotes, evaluated only beyond the edges (arguments clipped there)
    t_lo = jnp.where(t < _T_MIN, t, _T_MIN)
    t_hi = jnp.where(t > _T_MAX, t, _T_MAX)
    a_lo = _asym_small(jnp.exp(t_lo), nu)
    a_hi = _asym_large(jnp.exp(-t_hi), nu)

    # r(d) = (r_e + (r_e' + r_e/lambda) d) exp(-d/lambda), d >= 0 outward
    d_lo = (_T_MIN - t_lo)[..., None]
    log_lo = a_lo + (r_lo_e + c_lo * d_lo) * jnp.exp(-d_lo / _LAMBDA)
    d_hi = (t_hi - _T_MAX)[..., None]
    log_hi = a_hi + (r_hi_e + c_hi * d_hi) * jnp.exp(-d_hi / _LAMBDA)

    tt = t[..., None]
    out = jnp.where(tt < _T_MIN, log_lo, jnp.where(tt > _T_MAX, log_hi, log_in))
    c = jnp.broadcast_to(jnp.exp(out), out_shape + (4,))
    return c[..., 0], c[..., 1], c[..., 2], c[..., 3]


# ----------------------------------------------------------------------------- fast path
# Inside the table the fast path evaluates a piecewise quintic Hermite interpolant on a
# uniform grid in the table's own variable
#     u = a/b            (a <= b),      u = 2 - b/a       (a > b),
# in which the 19 table rows sit at u = 0.1, 0.2, ..., 1.9 (step 0.1; u is C1 in a/b at
# u = 1, du/dg = 1 on both sides).  _FAST_R cells per table interval, so every table row is
# a grid node; per cell and per column the quintic matches value, first and second
# derivative of the exact per-column function at both ends (C2, exact at the rows).  The
# tabulated column functions are the ones the nu schemes combine *linearly*: 1/C_j for
# "contact" (parabola in 1/C), C_j for "linear"; so the nu combination of a cell's
# polynomials is again a polynomial.  Measured error vs the exact path: docs/creep.md.
_FAST_R = 32
_FAST_CELLS = 18 * _FAST_R
_FAST_DEG = 5


def _exact_columns(j: np.ndarray, side_low: np.ndarray, sigma: float):
    """exp(sigma ln C_j) and its first two u-derivatives at grid nodes j (NumPy, float64).

    ``side_low`` selects the a <= b formulas (u = g) or the a > b ones (u = 2 - 1/g); at
    the node u = 1 both are valid and give the one-sided derivatives of the two cells."""
    R = _FAST_R
    g = np.where(side_low, (R + j) / (10.0 * R), 10.0 * R / np.maximum(19.0 * R - j, 1e-300))
    t = np.log(g)
    at_row = (j % R) == 0
    row = np.clip(j // R, 0, 18)
    t = np.where(at_row, _KNOTS[row], t)  # rows exactly at the spline knots
    iv = np.clip(np.searchsorted(_KNOTS, t, side="right") - 1, 0, 17)
    iv = np.where(at_row & (row == 18), 17, iv)
    x0, x1 = _KNOTS[iv], _KNOTS[iv + 1]
    h = (x1 - x0)[:, None]
    tt = ((t - x0) / (x1 - x0))[:, None]
    uu = 1.0 - tt
    y0, y1, m0, m1 = _LOGC[iv], _LOGC[iv + 1], _M2[iv], _M2[iv + 1]
    s = uu * y0 + tt * y1 + h * h / 6.0 * ((uu**3 - uu) * m0 + (tt**3 - tt) * m1)
    s1 = (y1 - y0) / h + h / 6.0 * (-(3.0 * uu * uu - 1.0) * m0 + (3.0 * tt * tt - 1.0) * m1)
    s2 = uu * m0 + tt * m1
    # t(u) = ln u (low side), -ln(2 - u) (high side)
    up = np.where(side_low, g, 1.0 / g)  # u (low) or 2 - u (high)
    tp = (1.0 / up)[:, None]
    tpp = np.where(side_low, -1.0, 1.0)[:, None] * tp * tp
    F = np.exp(sigma * s)
    F1 = F * sigma * s1 * tp
    F2 = F * ((sigma * s1 * tp) ** 2 + sigma * (s2 * tp * tp + s1 * tpp))
    return F, F1, F2


def _build_fast_table(sigma: float) -> np.ndarray:
    """Quintic Hermite coefficients, shape (cells, 12 columns, 6 powers of tau in [0, 1])."""
    c = np.arange(_FAST_CELLS)
    side_low = c < 9 * _FAST_R
    h = 1.0 / (10.0 * _FAST_R)
    y0, d0, e0 = _exact_columns(c, side_low, sigma)
    y1, d1, e1 = _exact_columns(c + 1, side_low, sigma)
    d0, d1, e0, e1 = d0 * h, d1 * h, e0 * h * h, e1 * h * h
    r0 = y1 - y0 - d0 - 0.5 * e0
    r1 = d1 - d0 - e0
    r2 = e1 - e0
    a3 = 10.0 * r0 - 4.0 * r1 + 0.5 * r2
    a4 = -15.0 * r0 + 7.0 * r1 - r2
    a5 = 6.0 * r0 - 3.0 * r1 + 0.5 * r2
    return np.stack([y0, d0, 0.5 * e0, a3, a4, a5], axis=-1)


_FAST_TABLE = {"contact": _build_fast_table(-1.0), "linear": _build_fast_table(1.0)}


def _nu_weights_np(nu: float, scheme: str) -> np.ndarray:
    if scheme == "contact":
        return np.array([8.0 * (nu - 0.25) * (nu - 0.5), -16.0 * nu * (nu - 0.5), 8.0 * nu * (nu - 0.25)])
    return np.array([0.0, (0.5 - nu) / 0.25, (nu - 0.25) / 0.25])


@functools.lru_cache(maxsize=32)
def _fast_table_for_nu(nu: float, scheme: str) -> np.ndarray:
    """Cell polynomials already combined in nu (concrete nu): shape (cells, 4, 6)."""
    w = _nu_weights_np(nu, scheme)
    tab = _FAST_TABLE[scheme].reshape(_FAST_CELLS, 4, 3, _FAST_DEG + 1)
    return np.einsum("ckjp,j->ckp", tab, w)


def _poly_at(columns, k, tau, dtype):
    """Horner in tau of one column's cell polynomial; ``columns`` (cells, 6) NumPy."""
    coef = [jnp.asarray(np.ascontiguousarray(columns[:, p]), dtype) for p in range(_FAST_DEG + 1)]
    acc = coef[-1][k]
    for p in range(_FAST_DEG - 1, -1, -1):
        acc = acc * tau + coef[p][k]
    return acc


def _outside_fast(g, nu, scheme, dtype):
    """C beyond the table (asymptote x exp(r(d))), evaluated directly (not in logs)."""
    pi = math.pi
    ln16, ln4 = math.log(16.0), math.log(4.0)
    (r_lo_e, c_lo), (r_hi_e, c_hi) = _edge_match(nu, scheme, dtype)
    t = jnp.log(jnp.maximum(g, jnp.finfo(dtype).tiny))
    low = t < 0.0
    # a << b: g = a/b clipped to <= 0.1
    t_lo = jnp.where(g < 0.1, t, _T_MIN)  # g-based tests, consistent with the table's
    g_lo = jnp.where(g < 0.1, g, 0.1)
    one_m = 1.0 - nu
    lo = (
        pi**2 / (4.0 * one_m) * jnp.ones_like(g_lo),
        pi**2 / 4.0 * jnp.ones_like(g_lo),
        pi * jnp.sqrt(g_lo) / (3.0 * one_m) * (1.0 + nu * (ln16 - t_lo - 5.0)),
        pi**2 / (16.0 * one_m * g_lo),
    )
    # a >> b: 1/g = b/a clipped to <= 0.1, Lambda = ln(16 (a/b)^2)
    t_hi = jnp.where(g > 10.0, t, _T_MAX)
    g_hi = jnp.where(g > 10.0, g, 10.0)
    lam = ln16 + 2.0 * t_hi
    l2 = lam - 2.0 * nu
    den = one_m * lam + 2.0 * nu
    den3 = one_m * lam - 2.0 + 4.0 * nu
    hi = (
        2.0 * pi * g_hi / l2 * (1.0 + (3.0 - ln4) / l2),
        2.0 * pi * g_hi * (1.0 + one_m * (3.0 - ln4) / den) / den,
        2.0 * pi * g_hi * jnp.sqrt(g_hi) / (3.0 * den3),
        pi / 4.0 * (1.0 - (nu * lam - 2.0) / den3),
    )
    # per coefficient, no stacking: everything per contact stays one fused elementwise loop
    d = jnp.where(low, _T_MIN - t_lo, t_hi - _T_MAX)
    decay = jnp.exp(-d / _LAMBDA)
    out = []
    for kk in range(4):
        r = jnp.where(low, r_lo_e[..., kk] + c_lo[..., kk] * d, r_hi_e[..., kk] + c_hi[..., kk] * d) * decay
        out.append(jnp.where(low, lo[kk], hi[kk]) * jnp.exp(r))
    return out


@functools.partial(jax.jit, static_argnames=("scheme", "nu_value"))
def _kalker_fast(g, nu, *, scheme, nu_value):
    """Fast evaluation (``method="fast"``); ``nu_value``: the concrete scalar nu, or None."""
    dtype = g.dtype
    nu = jnp.clip(nu, 0.0, 0.5)
    out_shape = jnp.broadcast_shapes(g.shape, nu.shape)
    # inside the table: locate the cell in u (where-based clamps keep the derivative)
    gi = jnp.where(g < 0.1, 0.1, jnp.where(g > 10.0, 10.0, g))
    u = jnp.where(gi <= 1.0, gi, 2.0 - 1.0 / gi)
    x = (10.0 * _FAST_R) * u - _FAST_R
    k = jnp.clip(jnp.floor(x), 0, _FAST_CELLS - 1)
    tau = x - k
    k = k.astype(jnp.int32)
    if nu_value is not None:  # nu combined in the table (built once per nu value, NumPy)
        tab = _fast_table_for_nu(nu_value, scheme)
        p = [_poly_at(tab[:, kk], k, tau, dtype) for kk in range(4)]
    else:  # traced nu: combine the three nu columns per contact
        tab = _FAST_TABLE[scheme]
        w = _nu_weights(nu, scheme)
        cols = (0, 1, 2) if scheme == "contact" else (1, 2)
        p = [sum(w[j] * _poly_at(tab[:, 3 * kk + j], k, tau, dtype) for j in cols) for kk in range(4)]
    if scheme == "contact":
        p = [1.0 / pk for pk in p]
    inside = (g >= 0.1) & (g <= 10.0)

    def with_asymptotes(_):
        outside = _outside_fast(g, nu, scheme, dtype)
        return tuple(jnp.broadcast_to(jnp.where(inside, p[kk], outside[kk]), out_shape) for kk in range(4))

    def table_only(_):
        return tuple(jnp.broadcast_to(p[kk], out_shape) for kk in range(4))

    # Wheel/rail contacts almost never leave 0.1 <= a/b <= 10, and the asymptotic branch
    # (six exp/log/sqrt per contact) costs about twice the table: skip it unless needed.
    # Under vmap the cond becomes a select and both branches run, as before.
    return jax.lax.cond(jnp.all(inside), table_only, with_asymptotes, None)


def creep_coefficients(a: ArrayLike, b: ArrayLike, G: ArrayLike, nu: ArrayLike, *, scheme: str = "contact",
                       method: str = "fast"):
    """Kalker's creep coefficients (f11, f22, f23, f33) for an ellipse (a, b).

    f11 = G a b C11 [N], f22 = G a b C22 [N], f23 = G (ab)^{3/2} C23 [N m],
    f33 = G (ab)^2 C33 [N m^2]; the linear creep forces on the wheel are then
    Fx = -f11 xi, Fy = -f22 eta - f23 phi, Mz = f23 eta - f33 phi.

    Args:
        a, b: semi-axes [m] (a along the rolling direction), > 0.
        G: shear modulus [Pa]; nu: Poisson's ratio; scheme, method: see
            `kalker_coefficients`.
    """
    a = jnp.asarray(a)
    b = jnp.asarray(b)
    c11, c22, c23, c33 = kalker_coefficients(a / b, nu, scheme=scheme, method=method)
    ab = a * b
    G = jnp.asarray(G)
    return G * ab * c11, G * ab * c22, G * ab * jnp.sqrt(ab) * c23, G * ab * ab * c33
