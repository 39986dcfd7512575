"""Pseudo-arclength continuation of the solutions of G(u, p) = 0 (N equations, N + 1 unknowns).

Points w = (u, p) are measured in scaled coordinates w̃ = w / s (``scale``, one positive
number per unknown).  From an accepted point w_k with unit tangent t_k (scaled), a step h

    predictor   w̃* = w̃_k + h t_k
    corrector   G(w) = 0,   t_k · (w̃ − w̃*) = 0            (Newton, exact Jacobian)
    tangent     [∂G/∂w̃; t_kᵀ] t_{k+1} = [0; 1],  normalised, t_k · t_{k+1} > 0

Step control: a corrector that converges in ≤ ``fast_steps`` iterations grows h by
``grow``; one that fails, or whose tangent turns by more than ``max_turn`` (cosine
below cos(max_turn)), is retried with h/2; below ``h_min`` the branch stops with status
`BRANCH_STEP_COLLAPSE`.  The whole loop is one `jax.lax.while_loop`, so a branch is
jit-able and a population of branches is one `jax.vmap`.

Folds (limit points) are where the p component of the tangent changes sign; `locate_fold`
refines one by the secant method on that component along the arclength.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from jaxrail import _linalg
from jaxrail.stability.nonlinear.newton import NEWTON_CONVERGED, newton

__all__ = ["ArclengthResult", "pseudo_arclength", "tangent", "locate_fold", "BRANCH_STATUS", "BRANCH_COMPLETE",
           "BRANCH_PARAMETER_LIMIT", "BRANCH_MONITOR_LIMIT", "BRANCH_STEP_COLLAPSE", "BRANCH_NONFINITE",
           "BRANCH_START_FAILED"]

BRANCH_COMPLETE, BRANCH_PARAMETER_LIMIT, BRANCH_MONITOR_LIMIT, BRANCH_STEP_COLLAPSE, BRANCH_NONFINITE, \
    BRANCH_START_FAILED = 0, 1, 2, 3, 4, 5
BRANCH_STATUS = {
    BRANCH_COMPLETE: "all requested points computed",
    BRANCH_PARAMETER_LIMIT: "left the parameter window (normal end)",
    BRANCH_MONITOR_LIMIT: "monitored amplitude reached its limit (e.g. flange contact; normal end)",
    BRANCH_STEP_COLLAPSE: "step size collapsed (corrector failed at h_min)",
    BRANCH_NONFINITE: "non-finite point",
    BRANCH_START_FAILED: "the starting point did not converge",
}


class ArclengthResult(NamedTuple):
    """points (n_points, N+1) unscaled (NaN past ``count``); tangents (n_points, N+1)
    scaled unit tangents; jacobians (n_points, N, N+1) ∂G/∂w (unscaled); monitor
    (n_points, m); iterations (n_points,); count (accepted points); status."""

    points: Float[Array, "K N1"]
    tangents: Float[Array, "K N1"]
    jacobians: Float[Array, "K N N1"]
    monitor: Float[Array, " K"]
    iterations: Int[Array, " K"]
    count: Int[Array, ""]
    status: Int[Array, ""]


def tangent(J: Float[Array, "N N1"], t_prev: Float[Array, " N1"], scale: Float[Array, " N1"]) -> Float[Array, " N1"]:
    """Unit tangent (scaled coordinates) of the solution curve with Jacobian J = ∂G/∂w,
    oriented along ``t_prev``."""
    Js = J * scale[None, :]
    M = jnp.concatenate([Js, t_prev[None, :]], axis=0)
    rhs = jnp.zeros((M.shape[0],), J.dtype).at[-1].set(1.0)
    t = _linalg.solve(M, rhs)
    t = t / jnp.linalg.norm(t)
    return jnp.where(jnp.dot(t, t_prev) < 0, -t, t)


def _corrector(G, w_pred, t, scale, *, rtol, atol, max_steps):
    """Newton on (G(w), t·(w̃ − w̃*)); G returns (residual, aux)."""
    def H(w):
        r, aux = G(w)
        return jnp.concatenate([r, jnp.dot(t, (w - w_pred) / scale)[None]]), aux
    return newton(H, w_pred, rtol=rtol, atol=atol, max_steps=max_steps, has_aux=True)


def pseudo_arclength(G: Callable[[Array], tuple[Array, Array]], w0: Float[Array, " N1"], t0: Float[Array, " N1"],
                     J0: Float[Array, "N N1"], m0: Float[Array, " m"], scale: Float[Array, " N1"], *, n_points: int,
                     h0: float, h_min: float, h_max: float, p_bounds: tuple[float, float], monitor_limit: float = jnp.inf, rtol: float = 1e-9, atol: float = 1e-12, max_newton: int = 8,
                     fast_steps: int = 3, grow: float = 1.5, max_turn: float = 0.5,
                     max_attempts: int | None = None) -> ArclengthResult:
    """Continue the curve G(w) = 0 from the converged point w0 (Jacobian J0 = ∂G/∂w there)
    along the scaled tangent t0.  G returns (residual, monitor): a vector per point whose
    first entry is compared with ``monitor_limit`` (m0 is its value at w0); the monitor
    vectors are kept per point (e.g. the amplitudes of a cycle).

    The parameter is the last component of w.  ``p_bounds`` is the parameter window; the
    branch ends when it leaves it, when ``monitor(w) > monitor_limit`` (the point that
    crosses is kept), after ``n_points`` points (w0 included) or on a failure (status).
    """
    dtype = w0.dtype
    N1 = w0.shape[0]
    max_attempts = 4 * n_points if max_attempts is None else max_attempts
    lo, hi = p_bounds
    cos_turn = jnp.cos(max_turn)

    t0 = tangent(J0, t0 / jnp.linalg.norm(t0), scale)
    P = jnp.full((n_points, N1), jnp.nan, dtype).at[0].set(w0)
    Tn = jnp.full((n_points, N1), jnp.nan, dtype).at[0].set(t0)
    Js = jnp.full((n_points,) + J0.shape, jnp.nan, dtype).at[0].set(J0)
    M = jnp.full((n_points,) + m0.shape, jnp.nan, dtype).at[0].set(m0)
    It = jnp.zeros((n_points,), jnp.int32)

    def cond(c):
        k, w, t, h, att, status, *_ = c
        return (status < 0) & (att < max_attempts)

    def body(c):
        k, w, t, h, att, status, P, Tn, Js, M, It = c
        w_pred = w + h * t * scale
        res = _corrector(G, w_pred, t, scale, rtol=rtol, atol=atol, max_steps=max_newton)
        w_new = res.u
        J = res.jacobian[:-1]                      # ∂G/∂w at the solution to O(|Δw|)
        t_new = tangent(J, t, scale)
        m_new = res.aux
        finite = jnp.all(jnp.isfinite(w_new)) & jnp.all(jnp.isfinite(J)) & jnp.all(jnp.isfinite(t_new))
        ok = (res.status == NEWTON_CONVERGED) & finite & (jnp.dot(t_new, t) > cos_turn)
        P2, Tn2, Js2, M2, It2 = P.at[k].set(w_new), Tn.at[k].set(t_new), Js.at[k].set(J), M.at[k].set(m_new), \
            It.at[k].set(res.iterations)
        p_new = w_new[-1]
        # status after an accepted point
        st_acc = jnp.where((p_new < lo) | (p_new > hi), BRANCH_PARAMETER_LIMIT,
                           jnp.where(m_new[0] > monitor_limit, BRANCH_MONITOR_LIMIT,
                                     jnp.where(k + 1 >= n_points, BRANCH_COMPLETE, -1)))
        h_acc = jnp.where(res.iterations <= fast_steps, jnp.minimum(h * grow, h_max), h)
        h_rej = 0.5 * h
        st_rej = jnp.where(h_rej < h_min, jnp.where(finite, BRANCH_STEP_COLLAPSE, BRANCH_STEP_COLLAPSE), -1)
        sel = lambda a, b: jax.tree.map(lambda x, y: jnp.where(ok, x, y), a, b)
        k, w, t, h, status, P, Tn, Js, M, It = sel(
            (k + 1, w_new, t_new, h_acc, st_acc, P2, Tn2, Js2, M2, It2),
            (k, w, t, h_rej, st_rej, P, Tn, Js, M, It))
        return k, w, t, h, att + 1, status.astype(jnp.int32), P, Tn, Js, M, It

    h0 = jnp.asarray(h0, dtype)
    init = (jnp.ones((), jnp.int32), w0, t0, h0, jnp.zeros((), jnp.int32), -jnp.ones((), jnp.int32), P, Tn, Js, M, It)
    k, w, t, h, att, status, P, Tn, Js, M, It = jax.lax.while_loop(cond, body, init)
    status = jnp.where(status < 0, BRANCH_STEP_COLLAPSE, status).astype(jnp.int32)
    return ArclengthResult(points=P, tangents=Tn, jacobians=Js, monitor=M, iterations=It, count=k, status=status)


def locate_fold(G: Callable[[Array], tuple[Array, Array]], w_a: Float[Array, " N1"], t_a: Float[Array, " N1"],
                w_b: Float[Array, " N1"], scale: Float[Array, " N1"], *, iterations: int = 12, rtol: float = 1e-11,
                atol: float = 1e-13, max_newton: int = 8):
    """The fold between consecutive branch points w_a (tangent t_a) and w_b whose tangents'
    p components have opposite signs: the secant method on σ ↦ t_p(w(σ)), where w(σ) is the
    corrected point at arclength σ from w_a along t_a (one corrector per iteration; the
    first evaluates σ_b, the arclength of w_b).

    Returns (w_fold, t_fold, J_fold, aux, ok): the point, its scaled tangent (t_p ≈ 0),
    the Jacobian ∂G/∂w and G's aux there, and whether the last corrector converged with
    |t_p| < 1e-8."""
    sigma_b = jnp.dot(t_a, (w_b - w_a) / scale)
    N1 = w_a.shape[0]

    def body(i, c):
        s0, f0, s1, f1, w, t, J, aux, conv = c
        sec = s1 - f1 * (s1 - s0) / jnp.where(f1 == f0, 1e-300, f1 - f0)
        sec = jnp.where(jnp.isfinite(sec), sec, 0.5 * (s0 + s1))
        s2 = jnp.where(i == 0, sigma_b, sec)
        res = _corrector(G, w_a + s2 * t_a * scale, t_a, scale, rtol=rtol, atol=atol, max_steps=max_newton)
        J2 = res.jacobian[:-1]
        t2 = tangent(J2, t_a, scale)
        ok2 = res.status == NEWTON_CONVERGED
        done = (i > 0) & (jnp.abs(f1) < 1e-13)
        first = i == 0
        s0n = jnp.where(done, s0, jnp.where(first, s0, s1))
        f0n = jnp.where(done, f0, jnp.where(first, f0, f1))
        keep = lambda old, new: jnp.where(done, old, new)
        return (s0n, f0n, keep(s1, s2), keep(f1, t2[-1]), keep(w, res.u), keep(t, t2), keep(J, J2),
                jax.tree.map(keep, aux, res.aux), keep(conv, ok2))

    z = jnp.zeros_like(sigma_b)
    aux0 = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(G, w_a)[1])
    init = (z, t_a[-1], z, t_a[-1], w_a, t_a, jnp.zeros((N1 - 1, N1), w_a.dtype), aux0, jnp.zeros((), bool))
    s0, f0, s1, f1, w, t, J, aux, conv = jax.lax.fori_loop(0, iterations, body, init)
    return w, t, J, aux, conv & (jnp.abs(t[-1]) < 1e-8)
