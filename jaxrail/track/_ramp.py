"""Compact-support C2 ramps and steps used for transitions, windows and speed floors.

``ramp(x, w)`` is max(x, 0) with the corner replaced, on |x| < w, by the
antiderivative of the cubic smoothstep: it is exactly 0 for x <= -w, exactly x
for x >= w, and C2 everywhere (the second derivative is continuous and
piecewise linear).  ``ramp_step`` is its derivative (0 -> 1 on [-w, w]) and
``ramp_integral`` its antiderivative (exact closed forms, so a speed floored
with ``ramp`` integrates to an exact distance).
"""

from __future__ import annotations

import jax.numpy as jnp


def _t(x, w):
    return jnp.clip((x + w) / (2.0 * w), 0.0, 1.0)


def ramp_step(x, w):
    """d ramp/dx: 3t^2 - 2t^3 with t = (x + w) / 2w clipped to [0, 1]."""
    t = _t(x, w)
    return t * t * (3.0 - 2.0 * t)


def ramp(x, w):
    """Smoothed max(x, 0): 0 for x <= -w, x for x >= w, 2w (t^3 - t^4/2) between."""
    t = _t(x, w)
    inner = 2.0 * w * t**3 * (1.0 - 0.5 * t)
    return jnp.where(x >= w, x, inner)


def ramp_curvature(x, w):
    """d2 ramp/dx2: 6t(1 - t) / 2w on |x| < w, else 0."""
    t = _t(x, w)
    return 3.0 * t * (1.0 - t) / w


def ramp_integral(x, w):
    """Antiderivative of ``ramp`` that is 0 for x <= -w: x^2/2 + w^2/10 for x >= w."""
    t = _t(x, w)
    inner = 4.0 * w * w * (0.25 * t**4 - 0.1 * t**5)
    return jnp.where(x >= w, 0.5 * x * x + 0.1 * w * w, inner)


def smoothstep5(x):
    """Quintic smoothstep 10x^3 - 15x^4 + 6x^5 on x in [0, 1], clipped (C2): (value, derivative)."""
    t = jnp.clip(x, 0.0, 1.0)
    val = t**3 * (10.0 + t * (-15.0 + 6.0 * t))
    der = 30.0 * t * t * (1.0 - t) ** 2
    return val, der
