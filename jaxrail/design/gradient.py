"""Gradient-based design optimisation on the unit cube with optax: many starts (or many
scalarisations of several objectives) in one compiled, vmapped call.

    res = minimize(lambda u: loss(space.apply(model, u)), u0)          # u0 (d,) or (N, d)
    res.u, res.loss, res.status                                         # per start

    front = pareto_front(lambda u: objectives(space.apply(model, u)), u0, weights)

`minimize` runs projected first-order steps: u ← Π(u + optax update(∇loss)), Π the clip to
[0, 1]ᵈ, and returns the best finite iterate.  It stops a member (freezes it; the other members go on) when the projected
gradient ‖u − Π(u − ∇loss)‖∞ falls below ``gtol`` or (optionally) the loss has not improved
by more than ``ftol`` (relative) for ``patience`` steps; a member whose loss or gradient is not
finite is rolled back to its last finite iterate and flagged — it never poisons the batch.

`pareto_front` is the gradient counterpart of `nsga2`/`mopso` for differentiable
objectives: each weight vector wₖ (on the simplex) defines the smoothed Chebyshev
scalarisation (Miettinen 1999, §3.4; log-sum-exp smoothing)

    s(u; w) = (1/ρ) log Σₘ exp(ρ wₘ (fₘ(u) − zₘ)/σₘ) + ε Σₘ wₘ (fₘ(u) − zₘ)/σₘ,

whose minimisers are (weakly) Pareto optimal and, unlike a weighted sum, reach the
non-convex parts of a front too; z is the ideal point and σ the objective ranges, from the
payoff table of the single-objective minima.  All scalarisations are minimised at once under `jax.vmap`.
"""

from __future__ import annotations

from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float, Int

__all__ = ["minimize", "OptimizeResult", "pareto_front", "ParetoFront", "simplex_weights", "STATUS_OPT",
           "OPT_CONVERGED", "OPT_STALLED", "OPT_MAX_STEPS", "OPT_NONFINITE"]

#: `OptimizeResult.status` codes.
OPT_CONVERGED, OPT_STALLED, OPT_MAX_STEPS, OPT_NONFINITE = range(4)
STATUS_OPT = ("converged (projected gradient below gtol)", "stalled (no relative improvement above ftol)",
              "maximum steps reached", "non-finite loss or gradient (rolled back to the last finite iterate)")


class OptimizeResult(eqx.Module):
    """Result of `minimize` (JAX arrays; a leading start axis when u0 was (N, d)).

    Attributes:
        u: the best finite design reached (unit cube).
        loss: its loss.
        gradient_norm: ‖u − Π(u − ∇loss)‖∞ at u.
        steps: steps taken until the member stopped.
        status: index into `STATUS_OPT`.
        history: best loss after every step (steps × …; frozen members repeat it).
    """

    u: Float[Array, "... d"]
    loss: Float[Array, "..."]
    gradient_norm: Float[Array, "..."]
    steps: Int[Array, "..."]
    status: Int[Array, "..."]
    history: Float[Array, "... steps"]


def _projected_gradient_norm(u, g):
    return jnp.max(jnp.abs(u - jnp.clip(u - g, 0.0, 1.0)))


def _value_and_grad(loss, mode, d):
    """``u -> (loss, ∇loss)`` by reverse mode, or by forward mode (d tangents: cheaper to
    compile and often to run for a few parameters through models that are themselves
    Jacobians, such as the eigen-analysis of a linearisation)."""
    if mode == "auto":
        mode = "forward" if d <= _FORWARD_MAX_D else "reverse"
    if mode == "reverse":
        return jax.value_and_grad(loss)
    if mode != "forward":
        raise ValueError(f"minimize: mode must be 'auto', 'forward' or 'reverse', got {mode!r}")

    def f(v):
        y = loss(v)
        return y, y

    def vg(u):
        g, val = jax.jacfwd(f, has_aux=True)(u)
        return val, g
    return vg


#: `mode="auto"` differentiates forward up to this many design variables.
_FORWARD_MAX_D = 16


def _minimize_one(loss, u0, optimizer, steps, gtol, ftol, patience, mode="auto"):
    vg = _value_and_grad(loss, mode, u0.shape[-1])
    f0, g0 = vg(u0)
    bad0 = ~(jnp.isfinite(f0) & jnp.all(jnp.isfinite(g0)))
    conv0 = ~bad0 & (_projected_gradient_norm(u0, g0) < gtol)
    state0 = dict(u=u0, f=f0, g=g0, opt=optimizer.init(u0), best_u=u0, best_f=f0, best_g=g0, since=jnp.int32(0),
                  k=jnp.int32(0),
                  status=jnp.where(bad0, OPT_NONFINITE,
                                   jnp.where(conv0, OPT_CONVERGED, OPT_MAX_STEPS)).astype(jnp.int32),
                  done=bad0 | conv0)
    clipped = lambda v: loss(jnp.clip(v, 0.0, 1.0))                           # noqa: E731

    def step(s, _):
        # value/grad/value_fn serve optax's line-search methods (e.g. optax.lbfgs()); the
        # line search sees the loss of the projected point
        upd, opt = optimizer.update(s["g"], s["opt"], s["u"], value=s["f"], grad=s["g"], value_fn=clipped)
        u = jnp.clip(optax.apply_updates(s["u"], upd), 0.0, 1.0)
        f, g = vg(u)
        finite = jnp.isfinite(f) & jnp.all(jnp.isfinite(g))
        live = ~s["done"]
        take = live & finite
        improved = take & (f < s["best_f"] - ftol * jnp.maximum(jnp.abs(s["best_f"]), 1e-30))
        better = take & (f < s["best_f"])
        since = jnp.where(improved, 0, s["since"] + 1)
        conv = take & (_projected_gradient_norm(u, g) < gtol)
        stall = take & (since >= patience)
        status = jnp.where(live & ~finite, OPT_NONFINITE,
                           jnp.where(conv, OPT_CONVERGED, jnp.where(stall, OPT_STALLED, s["status"])))
        pick = lambda a, b: jnp.where(better, a, b)                           # noqa: E731
        new = dict(u=jnp.where(take, u, s["u"]), f=jnp.where(take, f, s["f"]), g=jnp.where(take, g, s["g"]),
                   opt=jax.tree.map(lambda a, b: jnp.where(take, a, b), opt, s["opt"]),
                   best_u=pick(u, s["best_u"]), best_f=pick(f, s["best_f"]), best_g=pick(g, s["best_g"]),
                   since=jnp.where(take, since, s["since"]), k=s["k"] + live.astype(jnp.int32), status=status,
                   done=s["done"] | (live & ~finite) | conv | stall)
        return new, new["best_f"]

    s, hist = jax.lax.scan(step, state0, None, length=steps)
    return OptimizeResult(u=s["best_u"], loss=s["best_f"], steps=s["k"], status=s["status"], history=hist,
                          gradient_norm=_projected_gradient_norm(s["best_u"], s["best_g"]))


def minimize(loss: Callable[[Array], Array], u0: Float[Array, "... d"], *,
             optimizer: optax.GradientTransformation | None = None, steps: int = 300, gtol: float = 1e-6,
             ftol: float = 1e-9, patience: int | None = None, mode: str = "auto") -> OptimizeResult:
    """Minimise a differentiable scalar ``loss(u)`` over the unit cube from one start
    (u0 (d,)) or many (u0 (N, d), vmapped, one compilation).

    Args:
        loss: u (d,) → scalar; pure JAX (e.g. a study of ``space.apply(model, u)``).
        u0: starting design(s) in [0, 1]ᵈ.
        optimizer: an optax transformation (default: Adam with a cosine-decaying step,
            from 2 % of each parameter's range to 0.02 % at ``steps``); line-search methods
            such as ``optax.lbfgs()`` work too (they receive the loss as ``value_fn``).
        steps: maximum steps (the scan length).
        gtol: stop when the projected-gradient norm is below it.
        ftol, patience: stop when the best loss has not improved by ftol (relative) in
            ``patience`` consecutive steps (default None: never; Adam is not monotone).
        mode: gradient by ``"forward"`` mode (d Jacobian-vector products), ``"reverse"``
            mode, or ``"auto"``: forward for d ≤ 16.  Forward mode avoids reverse-over-
            forward differentiation of studies that are themselves Jacobians (measured:
            the reverse-mode gradient of the Bo-Bo locomotive's least damping ratio did
            not finish compiling in 13 min on the 2-core machine; forward mode: see
            docs/design.md).

    Returns:
        `OptimizeResult` (with the start axis of u0).
    """
    u0 = _check_start(u0, "minimize")
    run = _runner(loss, optimizer, steps, gtol, ftol, patience, mode)
    if u0.ndim == 2:
        run = jax.vmap(run)
    return eqx.filter_jit(run)(u0)


def _concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _check_start(u0, owner):
    u0 = jnp.asarray(u0, jnp.result_type(float))
    if u0.ndim not in (1, 2) or u0.shape[-1] < 1:
        raise ValueError(f"{owner}: u0 must be (d,) or (N, d), got shape {u0.shape}")
    if _concrete(u0) and not bool(jnp.all((u0 >= 0) & (u0 <= 1))):
        raise ValueError(f"{owner}: u0 must lie in the unit cube [0, 1]^d")
    return u0


def _runner(loss, optimizer=None, steps=300, gtol=1e-6, ftol=1e-9, patience=None, mode="auto"):
    if int(steps) < 1:
        raise ValueError(f"minimize: steps must be >= 1, got {steps}")
    patience = int(steps) + 1 if patience is None else patience
    if int(patience) < 1:
        raise ValueError(f"minimize: patience must be >= 1, got {patience}")
    if optimizer is None:               # Adam, step 2 % of the range decaying to 0.02 % (cosine)
        optimizer = optax.adam(optax.cosine_decay_schedule(0.02, int(steps), alpha=0.01))
    opt = optax.with_extra_args_support(optimizer)
    if mode not in ("auto", "forward", "reverse"):
        raise ValueError(f"minimize: mode must be 'auto', 'forward' or 'reverse', got {mode!r}")
    return lambda u: _minimize_one(loss, u, opt, int(steps), float(gtol), float(ftol), int(patience), mode)


def simplex_weights(n: int, m: int = 2) -> np.ndarray:
    """``n`` weight vectors on the unit simplex in m objectives: evenly spaced for m = 2
    (w₁ = 0 … 1); for m ≥ 3 the simplex-lattice points (Das & Dennis) of the largest
    order with at most n points."""
    if m < 2 or n < 2:
        raise ValueError(f"simplex_weights: need n >= 2 and m >= 2, got n = {n}, m = {m}")
    if m == 2:
        w = np.linspace(0.0, 1.0, n)
        return np.stack([w, 1.0 - w], 1)
    h = 1
    from math import comb
    while comb(h + 1 + m - 1, m - 1) <= n:
        h += 1
    pts = []

    def rec(prefix, left, k):
        if k == m - 1:
            pts.append(prefix + [left])
            return
        for i in range(left + 1):
            rec(prefix + [i], left - i, k + 1)

    rec([], h, 0)
    return np.asarray(pts, float) / h


class ParetoFront(eqx.Module):
    """Result of `pareto_front` (JAX arrays, one row per weight vector).

    Attributes:
        u: the minimiser of each scalarisation (K, d).
        objectives: their objectives (K, M).
        weights: the weight vectors (K, M).
        ideal, scale: z and σ of the scalarisation (M,).
        optimization: the `OptimizeResult` of the K scalarised problems (status per row).
    """

    u: Float[Array, "K d"]
    objectives: Float[Array, "K M"]
    weights: Float[Array, "K M"]
    ideal: Float[Array, " M"]
    scale: Float[Array, " M"]
    optimization: OptimizeResult


def pareto_front(objective: Callable[[Array], Array], u0: Float[Array, "K d"], weights: Float[Array, "K M"], *,
                 rho: float = 20.0, epsilon: float = 1e-3, ideal=None, scale=None, **minimize_kw) -> ParetoFront:
    """Points of the Pareto front of differentiable objectives by smoothed Chebyshev
    scalarisation, all weights at once (see the module docstring).

    Args:
        objective: u (d,) → objectives (M,), all minimised; pure JAX and differentiable.
        u0: one start per weight (K, d), or one start (d,) shared by all.
        weights: (K, M), non-negative (e.g. `simplex_weights`).
        rho: smoothing of the max (larger: closer to the exact Chebyshev norm).
        epsilon: weight of the augmenting weighted sum (removes weakly optimal points).
        ideal, scale: z and σ (M,).  Default from the *payoff table*: every objective is
            first minimised alone from every start (K·M extra runs, one vmapped call); z
            is the best value of each objective minus 1 % of its range σ = (worst value
            of that objective at the other objectives' minimisers) − (best).
        **minimize_kw: passed to `minimize` (optimizer, steps, gtol, ftol, patience, mode).

    Returns:
        `ParetoFront`; check ``optimization.status`` per point.
    """
    W = jnp.asarray(weights, jnp.result_type(float))
    if W.ndim != 2 or (_concrete(W) and bool(jnp.any(W < 0))):
        raise ValueError(f"pareto_front: weights must be (K, M) and non-negative, got shape {W.shape}")
    u0 = _check_start(u0, "pareto_front")
    K, M = W.shape
    if u0.ndim == 1:
        u0 = jnp.broadcast_to(u0, (K, u0.shape[0]))
    if u0.shape[0] != K:
        raise ValueError(f"pareto_front: u0 must be (d,) or (K, d) with K = {K}, got {u0.shape}")
    F0 = jax.vmap(objective)(u0)
    if F0.ndim != 2 or F0.shape[1] != M:
        raise ValueError(f"pareto_front: objective must return (M,) = ({M},) per design, got {F0.shape[1:]}")
    if ideal is None or scale is None:
        def alone(u, m):
            return _runner(lambda v: objective(v)[m], **minimize_kw)(u)

        ms = jnp.repeat(jnp.arange(M), K)
        anchors = eqx.filter_jit(jax.vmap(alone))(jnp.tile(u0, (M, 1)), ms).u
        FA = jax.vmap(objective)(anchors).reshape(M, K, M)                    # [minimised m, start, objective]
        ok = jnp.all(jnp.isfinite(FA), axis=-1, keepdims=True)
        best = jnp.min(jnp.where(ok, FA, jnp.inf), axis=(0, 1))
        worst = jnp.max(jnp.where(ok, FA, -jnp.inf), axis=(0, 1))
        rng = jnp.where(jnp.isfinite(worst - best) & (worst > best), worst - best, 1.0)
        sigma = rng if scale is None else jnp.asarray(scale, W.dtype)
        z = best - 0.01 * rng if ideal is None else jnp.asarray(ideal, W.dtype)
    else:
        sigma, z = jnp.asarray(scale, W.dtype), jnp.asarray(ideal, W.dtype)

    def run(u, w):
        def s(v):
            t = w * (objective(v) - z) / sigma
            return jax.nn.logsumexp(rho * t) / rho + epsilon * jnp.sum(t)
        return _runner(s, **minimize_kw)(u)

    res = eqx.filter_jit(jax.vmap(run))(u0, W)
    return ParetoFront(u=res.u, objectives=jax.vmap(objective)(res.u), weights=W, ideal=z, scale=sigma,
                       optimization=res)
