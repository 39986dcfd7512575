"""Construction-time checks of parameter leaves (concrete values only)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxrail._validate import concrete  # noqa: F401  (re-exported: vehicle modules import it from here)


def as_leaf(value: ArrayLike) -> Array:
    """A float array leaf in the default float dtype."""
    if hasattr(value, "dtype") and jnp.issubdtype(value.dtype, jnp.floating):
        return jnp.asarray(value)
    return jnp.asarray(value, dtype=jnp.result_type(float))


def check(owner: str, name: str, value, *, positive: bool = False, nonnegative: bool = False,
          finite: bool = True, low: float | None = None, high: float | None = None) -> None:
    """Raise ValueError naming ``owner.name`` when a concrete value violates a bound."""
    v = concrete(value)
    if v is None:
        if finite or positive:      # traced: the strict part of the check becomes a status
            from jaxrail._validate import note_traced
            x = jnp.asarray(value)
            note_traced(jnp.isfinite(x) & (x > 0) if positive else jnp.isfinite(x))
        return
    if v.dtype == object:
        return
    if finite and not np.all(np.isfinite(v)):
        raise ValueError(f"{owner}.{name} must be finite, got {v}")
    if positive and np.any(v <= 0):
        raise ValueError(f"{owner}.{name} must be > 0, got {v}")
    if nonnegative and np.any(v < 0):
        raise ValueError(f"{owner}.{name} must be >= 0, got {v}")
    if low is not None and np.any(v < low):
        raise ValueError(f"{owner}.{name} must be >= {low}, got {v}")
    if high is not None and np.any(v > high):
        raise ValueError(f"{owner}.{name} must be <= {high}, got {v}")
