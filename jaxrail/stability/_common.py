"""Helpers shared by the linear-stability modules (private).

Nothing here imports another stability module (they all import this one).
Everything here works on any model with the jaxrail model interface:
``rhs(t, x, args)``, ``inputs(speed, track=None)``, ``layout`` (a `StateLayout`),
``equilibrium_state(args)``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxrail._validate import concrete, has_tracer, traced_valid, validate

__all__ = []


def float_dtype():
    return jnp.result_type(float)


def check_speed(speed, name: str = "speed") -> None:
    """ValueError naming ``name`` for a concrete speed that is not finite and > 0 m/s."""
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
    validate(model)   # eqx.tree_at changes are checked like constructors (concrete leaves only)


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


def traced_inputs_ok(model, args):
    """Traced flag: the model's construction checks hold on its traced leaves
    (`jaxrail._validate.traced_valid`) and the speed is finite and > 0 (the eager
    ``check_model``/``check_speed`` raise on concrete values instead)."""
    ok = traced_valid(model)
    speed_at = getattr(args, "speed_at", None)
    if callable(speed_at):
        v = jnp.asarray(speed_at(0.0))
        ok = ok & jnp.all(jnp.isfinite(v) & (v > 0))
    return ok


def _gate(model, args, out):
    """``out`` (an array or a pytree of arrays) with every float leaf NaN where the traced
    inputs fail `traced_inputs_ok`; unchanged, without any added operation, when the
    inputs are concrete (checked eagerly), so the programs of valid calls stay the same."""
    if not has_tracer((model, args)):
        return out
    ok = traced_inputs_ok(model, args)
    return jax.tree_util.tree_map(
        lambda x: jnp.where(ok, x, jnp.asarray(jnp.nan, x.dtype)) if eqx.is_inexact_array(x) else x, out)
