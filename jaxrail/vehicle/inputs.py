"""Running conditions passed to ``rhs(t, x, args)``: forward speed and track."""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxrail._validate import concrete

__all__ = ["RunInputs"]


def _as_array(v):
    """A plain number (Python or NumPy) becomes a float array: a pytree leaf that jit traces.
    Left as a Python float it would be static, and every new speed would compile every
    jitted program again (e.g. one `simulate` per speed of a sweep).  Speed profiles and
    arrays (traced ones included) are kept as they are."""
    if isinstance(v, (int, float, np.number)) or (isinstance(v, np.ndarray) and v.dtype != object):
        return jnp.asarray(v, dtype=jnp.result_type(float))
    return v


class RunInputs(eqx.Module):
    """The ``args`` of every model's ``rhs(t, x, args)``.

    Attributes:
        speed: forward speed V [m/s] — a scalar (constant speed) or a speed profile
            with methods ``speed(t)``, ``distance(t)`` and ``acceleration(t)``
            (``jaxrail.track.ConstantSpeed``, ``LinearSpeed``).  When the model has the
            forward speed as a state (``speed_state=True``) this only sets the start.
        track: ``None`` for ideal straight track, or a track with ``__call__(s)``
            returning a ``TrackState`` (``jaxrail.track.straight``, ``curve``).
        s0: distance [m] of the carbody centre along the track at t = 0.
    """

    speed: Any = eqx.field(converter=_as_array)
    track: Any = None
    s0: Array = eqx.field(default_factory=lambda: jnp.zeros(()))

    def __check_init__(self):
        if isinstance(self.speed, (int, float, np.ndarray)) or (hasattr(self.speed, "shape")
                                                               and not hasattr(self.speed, "speed")):
            v = concrete(self.speed)
            if v is None:  # traced
                return
            if v.dtype != object and (not np.all(np.isfinite(v)) or np.any(v <= 0)):
                raise ValueError(f"RunInputs.speed must be finite and > 0 m/s, got {v}")

    def speed_at(self, t: ArrayLike) -> Array:
        """Forward speed [m/s] at time t."""
        if hasattr(self.speed, "speed"):
            return self.speed.speed(t)
        return jnp.asarray(self.speed, dtype=jnp.result_type(float))

    def distance_at(self, t: ArrayLike) -> Array:
        """Distance [m] of the carbody centre along the track at time t."""
        if hasattr(self.speed, "distance"):
            return self.s0 + self.speed.distance(t)
        return self.s0 + jnp.asarray(self.speed, dtype=jnp.result_type(float)) * t

    def acceleration_at(self, t: ArrayLike) -> Array:
        """Forward acceleration [m/s^2] at time t (0 for a constant speed)."""
        if hasattr(self.speed, "acceleration"):
            return self.speed.acceleration(t)
        return jnp.zeros((), dtype=jnp.result_type(float))
