"""Helpers shared by the linear-stability modules (private).

Everything here works on any model with the jaxrail model interface:
``rhs(t, x, args)``, ``inputs(speed, track=None)``, ``layout`` (a `StateLayout`),
``equilibrium_state(args)``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = []


def float_dtype():
    return jnp.result_type(float)


def check_speed(speed, name: str = "speed") -> None:
    """ValueError naming ``name`` for a concrete speed that is not finite and > 0 m/s."""
    from jaxrail._validate import concrete

    v = concrete(speed)
    if v is None:  # traced
        return
    try:
        v = v.astype(float)
    except (TypeError, ValueError):  # not a number (e.g. a speed profile): not checked here
        return
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ValueError(f"{name} must be finite and > 0 m/s, got {v}")


def check_model(model) -> None:
    for attr in ("rhs", "inputs", "layout"):
        if not hasattr(model, attr):
            raise TypeError(f"model must provide `{attr}` (the jaxrail model interface); got {type(model).__name__}")
    from jaxrail._validate import validate
    validate(model)   # eqx.tree_at changes are checked like constructors (concrete leaves only)


def state_indices(model, states) -> np.ndarray:
    """Static indices of the states to keep: ``None`` → all, ``"lateral"`` → `lateral_indices`,
    a sequence of names or ints → those."""
    n = model.layout.n_states
    if states is None or (isinstance(states, str) and states == "all"):
        return np.arange(n)
    if isinstance(states, str):
        if states == "lateral":
            from jaxrail.stability.linearize import lateral_indices

            return lateral_indices(model)
        raise ValueError(f"states must be None, 'all', 'lateral' or a sequence of names/indices, got {states!r}")
    out = []
    for s in states:
        out.append(model.layout.index(s) if isinstance(s, str) else int(s))
    idx = np.asarray(out, dtype=int)
    if idx.size == 0 or np.any(idx < 0) or np.any(idx >= n) or len(set(idx.tolist())) != idx.size:
        raise ValueError(f"states: indices must be distinct and in [0, {n}), got {idx}")
    return idx


# Typical inertias [kg or kg m^2] by (body kind, dof): the documented fallback used for
# energy shares when a model exposes no inertias of its own (docs/stability.md).
DEFAULT_INERTIA = {
    ("wheelset", "y"): 1800.0, ("wheelset", "z"): 1800.0, ("wheelset", "phi"): 1100.0,
    ("wheelset", "theta"): 100.0, ("wheelset", "psi"): 1100.0,
    ("frame", "y"): 2500.0, ("frame", "z"): 2500.0, ("frame", "phi"): 1700.0,
    ("frame", "theta"): 1500.0, ("frame", "psi"): 3000.0,
    ("carbody", "y"): 40000.0, ("carbody", "z"): 40000.0, ("carbody", "phi"): 1.0e5,
    ("carbody", "theta"): 2.0e6, ("carbody", "psi"): 2.0e6,
}


def coordinate_inertia(model) -> jax.Array:
    """Diagonal inertia [kg, kg m^2] of each generalised coordinate, in layout order.

    Uses, in order: ``model.coordinate_inertia()`` if the model has it; the ``mass`` /
    ``yaw_inertia`` leaves of the idealised models; the diagonal of
    ``model.mass_matrix()``; otherwise `DEFAULT_INERTIA` by (body kind, dof), 1 if absent.
    """
    lay = model.layout
    pos = lay.select(kind="position")
    if hasattr(model, "coordinate_inertia"):
        return jnp.asarray(model.coordinate_inertia(), dtype=float_dtype())
    if hasattr(model, "mass") and hasattr(model, "yaw_inertia") and lay.n_coordinates == 2:
        vals = []
        for i in pos:
            d = lay.dofs[i]
            vals.append(model.mass if d == "y" else model.yaw_inertia)
        return jnp.stack([jnp.asarray(v, float_dtype()) for v in vals])
    if hasattr(model, "mass_matrix"):
        return jnp.diag(jnp.asarray(model.mass_matrix(), float_dtype()))
    vals = [DEFAULT_INERTIA.get((lay.body_kind(lay.bodies[i]), lay.dofs[i]), 1.0) for i in pos]
    return jnp.asarray(vals, dtype=float_dtype())
