"""Steady states x* with rhs(0, x*, args) = 0 (Newton, optimistix), with a status.

On ideal straight track with a symmetric vehicle the equilibrium is trivial
(``model.equilibrium_state(args)``, all zeros); asymmetric cases — a failed yaw damper,
asymmetric wheels, a steady curve — need the Newton solve.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jaxrail._validate import has_tracer
from jaxrail.stability._common import check_model, check_speed, traced_inputs_ok

__all__ = ["Equilibrium", "equilibrium", "EQ_CONVERGED", "EQ_MAX_STEPS", "EQ_NONFINITE", "EQ_INVALID_INPUT"]

#: Statuses: converged, step limit reached, non-finite, invalid input (a traced parameter
#: fails its construction check or the speed is not finite and > 0; x and residual NaN).
EQ_CONVERGED, EQ_MAX_STEPS, EQ_NONFINITE, EQ_INVALID_INPUT = 0, 1, 2, 3


class Equilibrium(eqx.Module):
    """Result of `equilibrium`.

    Attributes:
        x: the steady state (state order of ``model.layout``; SI, internal states in the
            model's units).
        residual: max |rhs(0, x, args)| at the returned state (units of dx/dt).
        steps: Newton steps taken.
        status: 0 converged, 1 not converged within ``max_steps``, 2 non-finite
            state or residual (x is then the starting guess), 3 invalid input under
            jit/vmap (a traced parameter fails its construction check or the speed is not
            finite and > 0; x and residual are NaN).
        converged: ``status == 0``.
    """

    x: Float[Array, " n"]
    residual: Float[Array, ""]
    steps: Int[Array, ""]
    status: Int[Array, ""]

    @property
    def converged(self) -> Bool[Array, ""]:
        return self.status == EQ_CONVERGED


def _residual(x, model_args):
    model, args = model_args
    return model.rhs(jnp.zeros((), x.dtype), x, args)


def equilibrium(model, speed=None, *, args=None, x0=None, rtol: float = 1e-10, atol: float = 1e-12,
                max_steps: int = 64) -> Equilibrium:
    """Solve rhs(0, x, args) = 0 by Newton's method (``optimistix.Newton``, exact Jacobian).

    Args:
        model: any jaxrail model (``rhs``, ``inputs``, ``equilibrium_state``).
        speed: forward speed V [m/s] (> 0); ignored when ``args`` is given.
        args: running conditions (``model.inputs(speed, track)``), e.g. for a steady curve.
        x0: starting guess (default ``model.equilibrium_state(args)``).
        rtol, atol: optimistix Newton tolerances on the state.
        max_steps: Newton step limit.

    Returns:
        `Equilibrium` with a per-call status (never raises inside jit; vmap-safe).
        Models whose Jacobian is singular at the steady state (e.g. the forward speed kept
        as a state) need that state removed before solving.
    """
    import optimistix as optx

    check_model(model)
    if args is None:
        if speed is None:
            raise ValueError("equilibrium: give speed [m/s] or args")
        check_speed(speed)
        args = model.inputs(speed)
    if x0 is None:
        x0 = model.equilibrium_state(args)
    x0 = jnp.asarray(x0)

    # the model rides in the root-finder's args (traced), with a module-level residual: a
    # closure made here would be a new function each call, and optimistix's jit would compile
    # again for every call (every speed)
    sol = optx.root_find(_residual, optx.Newton(rtol=rtol, atol=atol), x0, (model, args), max_steps=max_steps,
                         throw=False)
    x = sol.value
    # a diverged Newton iterate is never evaluated (eagerly, the model's input checks would
    # raise on it): the residual is taken at the starting guess and the status says why
    finite_x = jnp.all(jnp.isfinite(x))
    res = jnp.max(jnp.abs(_residual(jnp.where(finite_x, x, x0), (model, args))))
    finite = finite_x & jnp.isfinite(res)
    ok = sol.result == optx.RESULTS.successful
    status = jnp.where(~finite, EQ_NONFINITE, jnp.where(ok, EQ_CONVERGED, EQ_MAX_STEPS)).astype(jnp.int32)
    x = jnp.where(finite, x, x0)
    res = jnp.where(finite, res, jnp.inf)
    if has_tracer((model, args)):      # concrete inputs were checked eagerly above
        valid = traced_inputs_ok(model, args)
        status = jnp.where(valid, status, EQ_INVALID_INPUT).astype(jnp.int32)
        x = jnp.where(valid, x, jnp.asarray(jnp.nan, x.dtype))
        res = jnp.where(valid, res, jnp.asarray(jnp.nan, res.dtype))
    return Equilibrium(x=x, residual=res, steps=jnp.asarray(sol.stats["num_steps"]), status=status)
