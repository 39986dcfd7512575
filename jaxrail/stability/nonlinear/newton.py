"""Newton's method on R^N → R^N with the exact (forward-mode) Jacobian, jit- and vmap-safe.

The corrector of every nonlinear-stability solve (periodic orbits, continuation steps,
folds).  The Jacobian is built with `jax.jacfwd`, the residual comes with it from the
same forward pass, and the linear solve goes through `jaxrail._linalg` (no batched-LAPACK
dead-lock on CPU).  Convergence: every Newton step |Δu_i| ≤ atol + rtol·|u_i| and a
finite residual; the loop never raises, the outcome is a status.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from jaxrail import _linalg

__all__ = ["NewtonResult", "newton", "NEWTON_CONVERGED", "NEWTON_MAX_STEPS", "NEWTON_NONFINITE"]

NEWTON_CONVERGED, NEWTON_MAX_STEPS, NEWTON_NONFINITE = 0, 1, 2


class NewtonResult(NamedTuple):
    """u: the last iterate; residual: max |H|, jacobian: ∂H/∂u (N, N) and aux, all at the
    iterate *before* the last step (|Δu| below tolerance once converged, so the Jacobian
    is that of the solution to O(|Δu|)); iterations; status (0 converged, 1 step limit,
    2 non-finite — u is then the last finite iterate)."""

    u: Float[Array, " N"]
    residual: Float[Array, ""]
    jacobian: Float[Array, "N N"]
    aux: Any
    iterations: Int[Array, ""]
    status: Int[Array, ""]


def value_and_jacobian(H: Callable, u: Array, has_aux: bool = False):
    """(H(u), ∂H/∂u) — or (H(u), ∂H/∂u, aux) when H returns (value, aux) — from one
    `jax.jacfwd` pass."""
    if has_aux:
        def both(v):
            r, aux = H(v)
            return r, (r, aux)
        J, (r, aux) = jax.jacfwd(both, has_aux=True)(u)
        return r, J, aux

    def both(v):
        r = H(v)
        return r, r
    J, r = jax.jacfwd(both, has_aux=True)(u)
    return r, J


def newton(H: Callable[[Array], Array], u0: Float[Array, " N"], *, rtol: float = 1e-10, atol: float = 1e-12,
           max_steps: int = 12, max_step: Array | None = None, has_aux: bool = False,
           ftol: float = 1e-10) -> NewtonResult:
    """Solve H(u) = 0 from u0.

    Args:
        H: residual, R^N → R^N (pure JAX).
        u0: starting guess (N,).
        rtol, atol: step tolerances per component.
        max_steps: Newton step limit (static).
        max_step: optional per-component bound on |Δu| (N,): a longer step is scaled
            down as a whole (a damped Newton step far from the solution).
        has_aux: H returns (residual, aux); aux of the last evaluation is returned.
        ftol: also converged when max |H| ≤ ftol before a step (an ill-conditioned
            Jacobian — e.g. a cycle close to its Hopf point — leaves round-off noise in
            the step that the step test alone would never accept).

    Returns:
        `NewtonResult`.  jit- and vmap-safe; never raises.
    """
    u0 = jnp.asarray(u0)
    N = u0.shape[0]
    Ha = H if has_aux else (lambda v: (H(v), jnp.zeros((), u0.dtype)))
    aux0 = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(Ha, u0)[1])

    def cond(c):
        u, r, J, aux, k, done, status = c
        return (~done) & (k < max_steps)

    def body(c):
        u, r, J, aux, k, done, status = c
        r, J, aux = value_and_jacobian(Ha, u, True)    # the only trace of H (keeps compiles small)
        du = -_linalg.solve(J, r)
        if max_step is not None:
            ratio = jnp.max(jnp.abs(du) / max_step)
            du = du / jnp.maximum(ratio, 1.0)
        finite = jnp.all(jnp.isfinite(du)) & jnp.all(jnp.isfinite(r))
        u_new = jnp.where(finite, u + du, u)
        small = finite & (jnp.all(jnp.abs(du) <= atol + rtol * jnp.abs(u_new)) | (jnp.max(jnp.abs(r)) <= ftol))
        status = jnp.where(~finite, NEWTON_NONFINITE, jnp.where(small, NEWTON_CONVERGED, NEWTON_MAX_STEPS))
        return u_new, r, J, aux, k + 1, small | ~finite, status.astype(jnp.int32)

    init = (u0, jnp.zeros((N,), u0.dtype), jnp.zeros((N, N), u0.dtype), aux0, jnp.zeros((), jnp.int32),
            jnp.zeros((), bool), jnp.full((), NEWTON_MAX_STEPS, jnp.int32))
    u, r, J, aux, k, _, status = jax.lax.while_loop(cond, body, init)
    return NewtonResult(u=u, residual=jnp.max(jnp.abs(r)), jacobian=J, aux=aux, iterations=k, status=status)
