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

Folds (limit points) are where the p component of the tangent changes sign; each is
refined by the secant method on that component along the arclength.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from jaxrail import _linalg
from jaxrail.stability.nonlinear.newton import NEWTON_CONVERGED, newton

__all__ = ["ArclengthResult", "pseudo_arclength", "tangent", "BRANCH_STATUS", "BRANCH_COMPLETE",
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
    (n_points, m); iterations (n_points,); count (accepted points); status; and the
    refined folds: fold_points (F, N+1), fold_tangents (F, N+1) scaled, fold_jacobians
    (F, N, N+1), fold_monitor (F, m), fold_ok (F,), fold_count."""

    points: Float[Array, "K N1"]
    tangents: Float[Array, "K N1"]
    jacobians: Float[Array, "K N N1"]
    monitor: Float[Array, "K m"]
    iterations: Int[Array, " K"]
    count: Int[Array, ""]
    status: Int[Array, ""]
    fold_points: Float[Array, "F N1"]
    fold_tangents: Float[Array, "F N1"]
    fold_jacobians: Float[Array, "F N N1"]
    fold_monitor: Float[Array, "F m"]
    fold_ok: Array
    fold_count: Int[Array, ""]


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


_START, _CONTINUE, _FOLD = 0, 1, 2


def pseudo_arclength(G: Callable[[Array], tuple[Array, Array]], w_guess: Float[Array, " N1"],
                     t_start: Float[Array, " N1"], scale: Float[Array, " N1"], *, n_points: int, h0, h_min, h_max,
                     p_bounds, monitor_limit=jnp.inf, monitor_floor=-jnp.inf, max_folds: int = 4,
                     fold_iterations: int = 10,
                     rtol: float = 1e-9, atol: float = 1e-12, max_newton: int = 12, fast_steps: int = 3,
                     grow: float = 1.5, max_turn: float = 0.5, max_attempts: int | None = None) -> ArclengthResult:
    """Start, continue and refine the folds of the curve G(w) = 0, with one corrector.

    G returns (residual (N,), monitor (m,)); the monitor's first entry is compared with
    ``monitor_limit`` (e.g. an amplitude), and the monitor vectors are kept per point.
    A corrected point whose first monitor entry is below ``monitor_floor`` counts as a
    failed corrector (the step is halved): a cycle branch must not jump onto the
    equilibrium, which solves the shooting equations at every parameter.
    The parameter is the last component of w.

    1. **Start**: the corrector with the linear condition t_start·(w̃ − w̃_guess) = 0 (e.g.
       a fixed amplitude of the first cycle, or a fixed parameter), from ``w_guess``; the
       first tangent is the null vector of [∂G/∂w̃; t_startᵀ], along t_start.
    2. **Continue** (module docstring), until ``n_points`` points, the parameter window
       ``p_bounds``, the monitor limit, or a failure (status).
    3. **Folds**: when the tangent's p component changes sign between two accepted points,
       the next ``fold_iterations`` corrector solves are secant iterations on t_p along
       the arclength from the first of them (one corrector each, the first at the
       arclength of the second point; every iterate clipped to the bracketing interval);
       the fold stored is the corrected iterate with the smallest |t_p| (``fold_ok``:
       below 1e-8); then the continuation resumes.  At most ``max_folds`` folds are refined.

    The three phases share one corrector call inside one `jax.lax.while_loop`, so the
    model's rhs (and its forward-mode Jacobian through the flow) is traced and compiled
    once.  jit-able and vmap-safe.
    """
    dtype = w_guess.dtype
    N1 = w_guess.shape[0]
    max_attempts = 4 * n_points + (fold_iterations + 1) * max_folds + 1 if max_attempts is None else max_attempts
    lo, hi = p_bounds
    cos_turn = jnp.cos(max_turn)
    m0 = jax.eval_shape(G, w_guess)[1]
    t_start = t_start / jnp.linalg.norm(t_start)
    nanv = lambda shape: jnp.full(shape, jnp.nan, dtype)
    buf = dict(P=nanv((n_points, N1)), Tn=nanv((n_points, N1)), Js=nanv((n_points, N1 - 1, N1)),
               M=nanv((n_points,) + m0.shape), It=jnp.zeros((n_points,), jnp.int32),
               FP=nanv((max_folds, N1)), FT=nanv((max_folds, N1)), FJ=nanv((max_folds, N1 - 1, N1)),
               FM=nanv((max_folds,) + m0.shape), Fok=jnp.zeros((max_folds,), bool))
    # fold-refinement state: w_a, t_a (start of the interval), sigma_b, secant pairs, iteration, fold count
    fold = dict(wa=w_guess, ta=t_start, sb=jnp.zeros((), dtype), s0=jnp.zeros((), dtype), f0=jnp.zeros((), dtype),
                s1=jnp.zeros((), dtype), f1=jnp.zeros((), dtype), it=jnp.zeros((), jnp.int32),
                nf=jnp.zeros((), jnp.int32), bw=w_guess, bt=t_start, bJ=nanv((N1 - 1, N1)), bm=nanv(m0.shape),
                bf=jnp.full((), jnp.inf, dtype))
    init = dict(mode=jnp.asarray(_START, jnp.int32), k=jnp.zeros((), jnp.int32), w=w_guess, t=t_start,
                h=jnp.asarray(h0, dtype), att=jnp.zeros((), jnp.int32), status=-jnp.ones((), jnp.int32),
                buf=buf, fold=fold)

    def cond(c):
        return (c["status"] < 0) & (c["att"] < max_attempts)

    def body(c):
        mode, w, t, h, fd = c["mode"], c["w"], c["t"], c["h"], c["fold"]
        secant = fd["s1"] - fd["f1"] * (fd["s1"] - fd["s0"]) / jnp.where(fd["f1"] == fd["f0"], 1e-300,
                                                                         fd["f1"] - fd["f0"])
        sigma = jnp.where(fd["it"] == 0, fd["sb"], jnp.where(jnp.isfinite(secant), secant, 0.5 * (fd["s0"] + fd["s1"])))
        # the fold lies between the two points that bracket it: a secant step outside is clipped
        sigma = jnp.clip(sigma, jnp.minimum(0.0, fd["sb"]), jnp.maximum(0.0, fd["sb"]))
        w_pred = jnp.where(mode == _START, w, jnp.where(mode == _CONTINUE, w + h * t * scale,
                                                        fd["wa"] + sigma * fd["ta"] * scale))
        t_c = jnp.where(mode == _FOLD, fd["ta"], t)
        res = _corrector(G, w_pred, t_c, scale, rtol=rtol, atol=atol, max_steps=max_newton)   # the one trace
        J = res.jacobian[:-1]                      # ∂G/∂w at the solution to O(|Δw|)
        t_new = tangent(J, t_c, scale)
        w_new, m_new = res.u, res.aux
        finite = jnp.all(jnp.isfinite(w_new)) & jnp.all(jnp.isfinite(J)) & jnp.all(jnp.isfinite(t_new))
        conv = (res.status == NEWTON_CONVERGED) & finite
        return jax.lax.switch(mode, [_after_start, _after_continue, _after_fold],
                              c, w_new, t_new, J, m_new, res.iterations, conv, sigma)

    def store(b, k, w, t, J, m, it):
        b = dict(b)
        b["P"], b["Tn"], b["Js"], b["M"], b["It"] = (b["P"].at[k].set(w), b["Tn"].at[k].set(t), b["Js"].at[k].set(J),
                                                    b["M"].at[k].set(m), b["It"].at[k].set(it))
        return b

    def _after_start(c, w_new, t_new, J, m_new, iters, conv, sigma):
        c = dict(c)
        c["buf"] = jax.tree.map(lambda a, b: jnp.where(conv, a, b), store(c["buf"], 0, w_new, t_new, J, m_new, iters),
                                c["buf"])
        c["w"], c["t"] = jnp.where(conv, w_new, c["w"]), jnp.where(conv, t_new, c["t"])
        c["k"] = jnp.where(conv, 1, 0).astype(jnp.int32)
        c["mode"] = jnp.asarray(_CONTINUE, jnp.int32)
        c["status"] = jnp.where(conv, jnp.where(n_points <= 1, BRANCH_COMPLETE, -1),
                                BRANCH_START_FAILED).astype(jnp.int32)
        c["att"] = c["att"] + 1
        return c

    def _after_continue(c, w_new, t_new, J, m_new, iters, conv, sigma):
        c = dict(c)
        k, w, t, h = c["k"], c["w"], c["t"], c["h"]
        ok = conv & (jnp.dot(t_new, t) > cos_turn) & (m_new[0] >= monitor_floor)
        p_new = w_new[-1]
        st_acc = jnp.where((p_new < lo) | (p_new > hi), BRANCH_PARAMETER_LIMIT,
                           jnp.where(m_new[0] > monitor_limit, BRANCH_MONITOR_LIMIT,
                                     jnp.where(k + 1 >= n_points, BRANCH_COMPLETE, -1)))
        h_acc = jnp.where(iters <= fast_steps, jnp.minimum(h * grow, h_max), h)
        h_rej = 0.5 * h
        st_rej = jnp.where(h_rej < h_min, BRANCH_STEP_COLLAPSE, -1)
        is_fold = ok & (jnp.sign(t_new[-1]) != jnp.sign(t[-1])) & (c["fold"]["nf"] < max_folds)
        sel = lambda a, b: jax.tree.map(lambda x, y: jnp.where(ok, x, y), a, b)
        c["buf"] = sel(store(c["buf"], k, w_new, t_new, J, m_new, iters), c["buf"])
        c["k"], c["w"], c["t"], c["h"] = sel((k + 1, w_new, t_new, h_acc), (k, w, t, h_rej))
        c["status"] = jnp.where(ok, st_acc, st_rej).astype(jnp.int32)
        # a fold inside (w, w_new): refine it before going on (also when the branch ends here)
        fd = dict(c["fold"])
        sb = jnp.dot(t, (w_new - w) / scale)
        fd.update(wa=jnp.where(is_fold, w, fd["wa"]), ta=jnp.where(is_fold, t, fd["ta"]),
                  sb=jnp.where(is_fold, sb, fd["sb"]), s0=jnp.where(is_fold, 0.0, fd["s0"]),
                  f0=jnp.where(is_fold, t[-1], fd["f0"]), it=jnp.where(is_fold, 0, fd["it"]).astype(jnp.int32))
        # the best corrected point so far (smallest |t_p|): the second bracketing point
        fd.update({key: jnp.where(is_fold, val, fd[key]) for key, val in
                   (("bw", w_new), ("bt", t_new), ("bJ", J), ("bm", m_new), ("bf", jnp.abs(t_new[-1])))})
        c["fold"] = fd
        c["pending"] = jnp.where(is_fold, c["status"], -1).astype(jnp.int32)
        c["status"] = jnp.where(is_fold, -1, c["status"]).astype(jnp.int32)
        c["mode"] = jnp.where(is_fold, _FOLD, _CONTINUE).astype(jnp.int32)
        c["att"] = c["att"] + 1
        return c

    def _after_fold(c, w_new, t_new, J, m_new, iters, conv, sigma):
        c = dict(c)
        fd = dict(c["fold"])
        fd["s0"], fd["f0"] = jnp.where(fd["it"] == 0, fd["s0"], fd["s1"]), jnp.where(fd["it"] == 0, fd["f0"], fd["f1"])
        fd["s1"], fd["f1"] = sigma, t_new[-1]
        fd["it"] = fd["it"] + 1
        done = (fd["it"] >= fold_iterations) | ((fd["it"] > 1) & (jnp.abs(t_new[-1]) < 1e-13)) | ~conv
        j = fd["nf"]
        b = dict(c["buf"])
        better = conv & (jnp.abs(t_new[-1]) < fd["bf"])
        fd.update({key: jnp.where(better, val, fd[key]) for key, val in
                   (("bw", w_new), ("bt", t_new), ("bJ", J), ("bm", m_new), ("bf", jnp.abs(t_new[-1])))})
        ok = fd["bf"] < 1e-8
        wr = lambda arr, v: jnp.where(done, arr.at[j].set(v), arr)
        b["FP"], b["FT"], b["FJ"], b["FM"], b["Fok"] = (wr(b["FP"], fd["bw"]), wr(b["FT"], fd["bt"]),
                                                        wr(b["FJ"], fd["bJ"]), wr(b["FM"], fd["bm"]),
                                                        wr(b["Fok"], ok))
        c["buf"] = b
        fd["nf"] = jnp.where(done, j + 1, j).astype(jnp.int32)
        c["fold"] = fd
        c["mode"] = jnp.where(done, _CONTINUE, _FOLD).astype(jnp.int32)
        c["status"] = jnp.where(done, c["pending"], -1).astype(jnp.int32)
        c["att"] = c["att"] + 1
        return c

    init["pending"] = -jnp.ones((), jnp.int32)
    c = jax.lax.while_loop(cond, body, init)
    status = jnp.where(c["status"] < 0, BRANCH_STEP_COLLAPSE, c["status"]).astype(jnp.int32)
    b = c["buf"]
    return ArclengthResult(points=b["P"], tangents=b["Tn"], jacobians=b["Js"], monitor=b["M"], iterations=b["It"],
                           count=c["k"], status=status, fold_points=b["FP"], fold_tangents=b["FT"],
                           fold_jacobians=b["FJ"], fold_monitor=b["FM"], fold_ok=b["Fok"],
                           fold_count=c["fold"]["nf"])
