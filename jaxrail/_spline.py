"""Natural cubic splines in pure JAX (differentiable in knots' values).

A natural cubic spline with linear extrapolation beyond the end knots is C2
everywhere (the second derivative vanishes at both end knots), which is what
contact tables and profiles need.  Two evaluation paths:

* ``CubicSpline``: arbitrary strictly increasing knots, evaluated with
  ``searchsorted`` (O(log n) per point);
* the same class built with ``uniform=True`` on equally spaced knots, evaluated
  with an O(1) index computation (the hot path of the contact search).

Second derivatives ``m`` at the knots come from the standard tridiagonal
system (e.g. de Boor, *A Practical Guide to Splines*, ch. IV):

    h[i-1] m[i-1] + 2 (h[i-1] + h[i]) m[i] + h[i] m[i+1]
        = 6 ((y[i+1] - y[i]) / h[i] - (y[i] - y[i-1]) / h[i-1]),
    m[0] = m[n-1] = 0,

solved with ``jax.lax.linalg.tridiagonal_solve`` (differentiable, vmappable).

`stepped_second_derivatives` is the variant for tabulated data with marked discontinuities
(contact-point jumps of `jaxrail.contact.ContactTable`): natural splines between the marks,
a monotone C1 cubic Hermite across each marked interval, stored as one-sided knot second
derivatives so that the same evaluation formula applies.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float


def natural_second_derivatives(x: Float[Array, " n"], y: Float[Array, " n"]) -> Float[Array, " n"]:
    """Knot second derivatives of the natural cubic spline through (x, y)."""
    h = jnp.diff(x)
    n = x.shape[0]
    slope = jnp.diff(y) / h
    rhs = 6.0 * (slope[1:] - slope[:-1])
    diag = 2.0 * (h[:-1] + h[1:])
    lower = jnp.concatenate([jnp.zeros((1,), x.dtype), h[1:-1]])
    upper = jnp.concatenate([h[1:-1], jnp.zeros((1,), x.dtype)])
    if n == 3:
        interior = rhs / diag
    else:
        interior = jax.lax.linalg.tridiagonal_solve(lower, diag, upper, rhs[:, None])[:, 0]
    zero = jnp.zeros((1,), x.dtype)
    return jnp.concatenate([zero, interior, zero])


def stepped_second_derivatives(x: Float[Array, " n"], y: Float[Array, " n"],
                               steps: Bool[Array, " n-1"]) -> Float[Array, "2 n"]:
    """One-sided knot second derivatives of a C1 cubic that steps across marked intervals.

    Where a tabulated quantity is discontinuous (a contact-point jump between two nodes),
    a natural spline through the nodes rings: it overshoots on both sides and reverses
    its slope one or two intervals away (on S1002/UIC60 1:40 a negative conicity at
    y = 0).  This interpolant avoids that:

    * the knots are split into segments at every marked interval ``steps[i]`` (between
      x[i] and x[i+1]); each segment gets its own natural cubic spline (second
      derivative 0 at its ends), by the tridiagonal system of `natural_second_derivatives`
      with identity rows at the segment ends (one solve for all segments);
    * a marked interval is the cubic Hermite through (x[i], y[i]) and (x[i+1], y[i+1])
      with the end slopes of the neighbouring segments (Fritsch & Carlson's harmonic
      mean of the two secants at a node between two marked intervals, 0 at a grid end),
      so the whole curve is C1.  For a real step (end slopes well below three times the
      step's secant slope) that Hermite is monotone (Fritsch & Carlson 1980, SIAM J.
      Numer. Anal. 17:238): no overshoot.

    Returns ``m`` of shape (2, n): ``m[0, i]`` is the second derivative at x[i] of the
    piece on [x[i], x[i+1]], ``m[1, i]`` that of the piece on [x[i-1], x[i]] (equal away
    from marked intervals).  The piece on [x[i], x[i+1]] is the cubic with the end values
    y[i], y[i+1] and end second derivatives m[0, i], m[1, i+1]: evaluate it as a spline.
    With no interval marked this is the natural spline (``m[0] = m[1]`` =
    `natural_second_derivatives`, to rounding).
    """
    n = x.shape[0]
    h = jnp.diff(x)
    s = jnp.diff(y) / h
    steps = jnp.asarray(steps, bool)
    false = jnp.zeros((1,), bool)
    left_step = jnp.concatenate([jnp.ones((1,), bool), steps])     # interval i-1 marked (or i = 0)
    right_step = jnp.concatenate([steps, jnp.ones((1,), bool)])    # interval i marked (or i = n-1)
    end = left_step | right_step
    zero1 = jnp.zeros((1,), x.dtype)
    hl = jnp.concatenate([zero1, h])           # h[i-1]
    hr = jnp.concatenate([h, zero1])           # h[i]
    sl = jnp.concatenate([zero1, s])
    sr = jnp.concatenate([s, zero1])
    diag = jnp.where(end, 1.0, 2.0 * (hl + hr))
    lower = jnp.where(end, 0.0, hl)
    upper = jnp.where(end, 0.0, hr)
    rhs = jnp.where(end, 0.0, 6.0 * (sr - sl))
    m = jax.lax.linalg.tridiagonal_solve(lower, diag, upper, rhs[:, None])[:, 0]
    # node slopes: from the smooth piece on the left, else on the right, else the harmonic
    # mean of the two secants (a node between two steps), 0 at a grid end between steps
    m_prev = jnp.concatenate([zero1, m[:-1]])
    m_next = jnp.concatenate([m[1:], zero1])
    d_from_left = sl + hl * (2.0 * m + m_prev) / 6.0
    d_from_right = sr - hr * (2.0 * m + m_next) / 6.0
    inner = jnp.concatenate([false, jnp.ones((n - 2,), bool), false])
    same_sign = inner & (sl * sr > 0)
    harmonic = jnp.where(same_sign, 2.0 * sl * sr / jnp.where(same_sign, sl + sr, 1.0), 0.0)
    d = jnp.where(~left_step, d_from_left, jnp.where(~right_step, d_from_right, harmonic))
    # Hermite pieces on the marked intervals, as end second derivatives
    d0, d1 = d[:-1], d[1:]
    m_start = jnp.where(steps, (6.0 * s - 4.0 * d0 - 2.0 * d1) / h, m[:-1])
    m_end = jnp.where(steps, (-6.0 * s + 2.0 * d0 + 4.0 * d1) / h, m[1:])
    m_plus = jnp.concatenate([m_start, m[-1:]])
    m_minus = jnp.concatenate([m[:1], m_end])
    return jnp.stack([m_plus, m_minus])


class CubicSpline(eqx.Module):
    """Natural cubic spline with linear extrapolation (C2 on the whole line).

    Attributes:
        x: knots, strictly increasing, shape (n,).
        y: values at the knots, shape (n,).
        m: second derivatives at the knots, shape (n,).
        uniform: static; knots equally spaced (O(1) evaluation).
    """

    x: Float[Array, " n"]
    y: Float[Array, " n"]
    m: Float[Array, " n"]
    uniform: bool = eqx.field(static=True, default=False)

    @classmethod
    def fit(cls, x: ArrayLike, y: ArrayLike, *, uniform: bool = False) -> "CubicSpline":
        """Natural cubic spline through the points (x, y); x strictly increasing."""
        x = jnp.asarray(x)
        y = jnp.asarray(y, dtype=jnp.result_type(x.dtype, jnp.asarray(y).dtype, float))
        x = x.astype(y.dtype)
        if x.ndim != 1 or x.shape != y.shape or x.shape[0] < 3:
            raise ValueError(f"CubicSpline.fit needs 1-D x and y of equal length >= 3, got {x.shape}, {y.shape}")
        return cls(x, y, natural_second_derivatives(x, y), uniform)

    def _locate(self, xq: Array) -> tuple[Array, Array, Array]:
        n = self.x.shape[0]
        if self.uniform:
            h0 = self.x[1] - self.x[0]
            i = jnp.floor((xq - self.x[0]) / h0).astype(jnp.int32)
        else:
            i = jnp.searchsorted(self.x, xq, side="right") - 1
        i = jnp.clip(i, 0, n - 2)
        h = self.x[i + 1] - self.x[i]
        return i, h, (xq - self.x[i]) / h

    def _eval(self, xq: Array) -> tuple[Array, Array, Array]:
        """Value, first and second derivative at points inside [x0, x_{n-1}]."""
        i, h, t = self._locate(xq)
        y0, y1, m0, m1 = self.y[i], self.y[i + 1], self.m[i], self.m[i + 1]
        u = 1.0 - t
        h26 = h * h / 6.0
        val = u * y0 + t * y1 + h26 * ((u**3 - u) * m0 + (t**3 - t) * m1)
        d1 = (y1 - y0) / h + h / 6.0 * (-(3.0 * u * u - 1.0) * m0 + (3.0 * t * t - 1.0) * m1)
        d2 = u * m0 + t * m1
        return val, d1, d2

    def evaluate(self, xq: ArrayLike) -> tuple[Array, Array, Array]:
        """(value, dy/dx, d2y/dx2) at xq, with linear extrapolation outside the knots."""
        xq = jnp.asarray(xq, dtype=self.y.dtype)
        xc = jnp.clip(xq, self.x[0], self.x[-1])
        val, d1, d2 = self._eval(xc)
        outside = xq != xc
        val = val + d1 * (xq - xc)
        d2 = jnp.where(outside, 0.0, d2)
        return val, d1, d2

    def __call__(self, xq: ArrayLike) -> Array:
        return self.evaluate(xq)[0]

    def derivative(self, xq: ArrayLike) -> Array:
        return self.evaluate(xq)[1]

    def second_derivative(self, xq: ArrayLike) -> Array:
        return self.evaluate(xq)[2]
