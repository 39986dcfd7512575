"""Newton's method on R^N → R^N with the exact (forward-mode) Jacobian, jit- and vmap-safe.

The corrector of every nonlinear-stability solve (periodic orbits, continuation steps,
folds).  The Jacobian is built with `jax.jacfwd`, the residual comes with it from the
same forward pass, and the linear solve goes through `jaxrail._linalg` (no batched-LAPACK
dead-lock on CPU).  Convergence: every Newton step |Δu_i| ≤ atol + rtol·|u_i| and a
finite residual; the loop never raises, the outcome is a status.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from jaxrail import _linalg

__all__ = ["NewtonResult", "newton", "NEWTON_CONVERGED", "NEWTON_MAX_STEPS", "NEWTON_NONFINITE"]

NEWTON_CONVERGED, NEWTON_MAX_STEPS, NEWTON_NONFINITE = 0, 1, 2


class NewtonResult(NamedTuple):
    """u: the last iterate; residual: max |H| and jacobian: ∂H/∂u (N, N), both at the
    iterate *before* the last step (|Δu| below tolerance once converged, so the Jacobian
    is that of the solution to O(|Δu|)); iterations; status (0 converged, 1 step limit,
    2 non-finite — u is then the last finite iterate)."""

    u: Float[Array, " N"]
    residual: Float[Array, ""]
    jacobian: Float[Array, "N N"]
    iterations: Int[Array, ""]
    status: Int[Array, ""]


def value_and_jacobian(H: Callable, u: Array) -> tuple[Array, Array]:
    """(H(u), ∂H/∂u) from one `jax.jacfwd` pass."""
    J, r = jax.jacfwd(lambda v: (H(v), H(v)), has_aux=True)(u)
    return r, J


def newton(H: Callable[[Array], Array], u0: Float[Array, " N"], *, rtol: float = 1e-10, atol: float = 1e-12,
           max_steps: int = 12, max_step: Array | None = None) -> NewtonResult:
    """Solve H(u) = 0 from u0.

    Args:
        H: residual, R^N → R^N (pure JAX).
        u0: starting guess (N,).
        rtol, atol: step tolerances per component.
        max_steps: Newton step limit (static).
        max_step: optional per-component bound on |Δu| (N,): a longer step is scaled
            down as a whole (a damped Newton step far from the solution).

    Returns:
        `NewtonResult`.  jit- and vmap-safe; never raises.
    """
    u0 = jnp.asarray(u0)
    N = u0.shape[0]

    def cond(c):
        u, r, J, k, done, status = c
        return (~done) & (k < max_steps)

    def body(c):
        u, r, J, k, done, status = c
        r, J = value_and_jacobian(H, u)            # the only trace of H (keeps compiles small)
        du = -_linalg.solve(J, r)
        if max_step is not None:
            ratio = jnp.max(jnp.abs(du) / max_step)
            du = du / jnp.maximum(ratio, 1.0)
        finite = jnp.all(jnp.isfinite(du)) & jnp.all(jnp.isfinite(r))
        u_new = jnp.where(finite, u + du, u)
        small = finite & jnp.all(jnp.abs(du) <= atol + rtol * jnp.abs(u_new))
        status = jnp.where(~finite, NEWTON_NONFINITE, jnp.where(small, NEWTON_CONVERGED, NEWTON_MAX_STEPS))
        return u_new, r, J, k + 1, small | ~finite, status.astype(jnp.int32)

    init = (u0, jnp.zeros((N,), u0.dtype), jnp.zeros((N, N), u0.dtype), jnp.zeros((), jnp.int32),
            jnp.zeros((), bool), jnp.full((), NEWTON_MAX_STEPS, jnp.int32))
    u, r, J, k, _, status = jax.lax.while_loop(cond, body, init)
    return NewtonResult(u=u, residual=jnp.max(jnp.abs(r)), jacobian=J, iterations=k, status=status)
