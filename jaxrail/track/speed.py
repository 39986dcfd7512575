"""Prescribed forward-speed profiles v(t) for time-domain runs.

Each profile is an `equinox.Module` whose numbers are differentiable leaves,
with ``speed(t)`` [m/s], ``distance(t)`` [m] (exact integral of the speed,
from ``s0`` at t = 0) and ``acceleration(t)`` [m/s^2].  All three are
jit-able and vmap-safe in t and over batches of profiles.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from jaxrail.track._checks import check, check_le
from jaxrail.track._ramp import ramp, ramp_integral, ramp_step


def _f(x) -> Array:
    return jnp.asarray(x, dtype=jnp.result_type(float, x))


class ConstantSpeed(eqx.Module):
    """Constant forward speed.

    Attributes:
        v: speed [m/s], > 0.
        s0: distance along the track at t = 0 [m].
    """

    v: Array
    s0: Array

    def __init__(self, v: ArrayLike, s0: ArrayLike = 0.0):
        self.v = _f(v)
        self.s0 = _f(s0)

    def __check_init__(self):
        check(self.v, "ConstantSpeed.v", positive=True)
        check(self.s0, "ConstantSpeed.s0")

    def speed(self, t: ArrayLike) -> Array:
        """v [m/s]."""
        return self.v * jnp.ones_like(_f(t))

    def distance(self, t: ArrayLike) -> Array:
        """s0 + v t [m]."""
        return self.s0 + self.v * _f(t)

    def acceleration(self, t: ArrayLike) -> Array:
        """0 [m/s^2]."""
        return jnp.zeros_like(_f(t)) * self.v


class LinearSpeed(eqx.Module):
    """Linearly changing speed, smoothly floored at ``v_min`` (decreasing-speed method).

    v(t) = v_min + ramp(v0 - v_min + a t, w), where ``ramp`` is max(., 0) with
    its corner rounded over ±w (C2, `jaxrail.track._ramp`): the speed is
    exactly v0 + a t until it comes within w of v_min, then levels off at
    exactly v_min.  The distance is the exact closed-form integral.  With
    a > 0 the speed rises without bound (the floor is then irrelevant).

    [Loco-hunting] §5.1: ``LinearSpeed(700 / 3.6, -5.56, v_min)``.

    Attributes:
        v0: speed at t = 0 [m/s], > 0.
        acceleration: a [m/s^2] (negative = deceleration), finite.
        v_min: floor speed [m/s], 0 < v_min < v0.
        smoothing: w, half-width of the rounded corner [m/s], 0 < w <= v0 - v_min.
        s0: distance at t = 0 [m].
    """

    v0: Array
    acceleration_: Array
    v_min: Array
    smoothing: Array
    s0: Array

    def __init__(self, v0: ArrayLike, acceleration: ArrayLike, v_min: ArrayLike, *,
                 smoothing: ArrayLike = 0.5, s0: ArrayLike = 0.0):
        self.v0 = _f(v0)
        self.acceleration_ = _f(acceleration)
        self.v_min = _f(v_min)
        self.smoothing = _f(smoothing)
        self.s0 = _f(s0)

    def __check_init__(self):
        check(self.v0, "LinearSpeed.v0", positive=True)
        check(self.acceleration_, "LinearSpeed.acceleration")
        check(self.v_min, "LinearSpeed.v_min", positive=True)
        check(self.smoothing, "LinearSpeed.smoothing", positive=True)
        check(self.s0, "LinearSpeed.s0")
        check_le(self.v_min, self.v0, "LinearSpeed.v_min must be < v0")
        check_le(self.smoothing, self.v0 - self.v_min, "LinearSpeed.smoothing must be <= v0 - v_min")

    def _u(self, t):
        return self.v0 - self.v_min + self.acceleration_ * _f(t)

    def speed(self, t: ArrayLike) -> Array:
        """v(t) [m/s]."""
        return self.v_min + ramp(self._u(t), self.smoothing)

    def acceleration(self, t: ArrayLike) -> Array:
        """dv/dt [m/s^2]: a until the floor, then smoothly 0."""
        return self.acceleration_ * ramp_step(self._u(t), self.smoothing)

    def distance(self, t: ArrayLike) -> Array:
        """s0 + ∫_0^t v dt [m] (exact)."""
        t = _f(t)
        a, w = self.acceleration_, self.smoothing
        u0, u = self.v0 - self.v_min, self._u(t)
        tiny = jnp.abs(a) < 1e-12
        a_safe = jnp.where(tiny, 1.0, a)
        exact = (ramp_integral(u, w) - ramp_integral(u0, w)) / a_safe
        return self.s0 + self.v_min * t + jnp.where(tiny, ramp(u0, w) * t, exact)

    def time_to_floor(self) -> Array:
        """Time [s] at which v0 + a t reaches v_min (inf if a >= 0)."""
        a = self.acceleration_
        return jnp.where(a < 0, (self.v_min - self.v0) / jnp.where(a < 0, a, -1.0), jnp.inf)
