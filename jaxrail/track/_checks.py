"""Construction-time validation helpers for the track package (concrete inputs only)."""

from __future__ import annotations

import jax
import numpy as np


def is_concrete(*xs) -> bool:
    """True when no leaf of ``xs`` is a JAX tracer (checks run only then)."""
    leaves = jax.tree_util.tree_leaves(xs)
    return not any(isinstance(x, jax.core.Tracer) for x in leaves)


def check(value, name: str, *, positive: bool = False, nonnegative: bool = False, nonzero: bool = False) -> None:
    """Raise ``ValueError`` naming ``name`` if a concrete value is non-finite or violates a sign rule."""
    if value is None:
        return
    if not is_concrete(value):     # traced: the strict part becomes a status (jaxrail._validate.traced_valid)
        import jax.numpy as jnp

        from jaxrail._validate import note_traced
        x = jnp.asarray(value)
        ok = jnp.isfinite(x)
        if positive:
            ok = ok & (x > 0)
        if nonzero:
            ok = ok & (x != 0)
        note_traced(ok)
        return
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    if positive and np.any(arr <= 0):
        raise ValueError(f"{name} must be > 0, got {arr}")
    if nonnegative and np.any(arr < 0):
        raise ValueError(f"{name} must be >= 0, got {arr}")
    if nonzero and np.any(arr == 0):
        raise ValueError(f"{name} must be nonzero, got {arr}")


def check_le(a, b, name: str) -> None:
    """Raise ``ValueError`` if concrete ``a > b`` (``name`` describes the rule)."""
    if a is None or b is None or not is_concrete(a, b):
        return
    if np.any(np.asarray(a, dtype=float) > np.asarray(b, dtype=float) * (1 + 1e-12)):
        raise ValueError(f"{name}, got {np.asarray(a)} > {np.asarray(b)}")
