"""Nonlinear critical speed: the lowest parameter value at which a hunting cycle exists.

The nonlinear critical speed is the lowest-speed fold of the cycle branch born at the
Hopf point (a subcritical bifurcation: the branch leaves towards lower speeds, turns at
a fold and grows into the large, stable hunting cycle), or the Hopf speed itself when
the branch never reaches below it (supercritical) — in short the minimum of the Hopf
speed and every fold speed on the branch.

Gradients (implicit function theorem, exact, with respect to every array leaf θ of the
model or field):

* at a fold (w* = (X*, T*, p*), G(w*; θ) = 0 with ∂G/∂u singular and left null vector ψ),
  dp*/dθ = −ψᵀ ∂G/∂θ / ψᵀ ∂G/∂p.  ψ solves the transposed bordered system
  [∂G/∂u ∂G/∂p; tᵀ]ᵀ (ψ, β) = (0, 1) with the fold tangent t (β = 0 at the fold);
  ψᵀ ∂G/∂θ is one reverse-mode pass through the flow (a `lax.scan` of Tsit5 steps).
* at a Hopf point, dp*/dθ = −∂_θ Re λ / ∂_p Re λ, with ∂ Re λ = Re(pᴴ ∂A q)/Re(pᴴ q) from
  the left and right eigenvectors (first-order eigenvalue perturbation); x_eq fixed.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxrail import _linalg
from jaxrail.stability.nonlinear.continuation import (EVENT_FOLD, Branch, _cycle_branch_at, _orbit_branch,
                                                      _state_index, dynamic_options, orbit_branch)
from jaxrail.stability.nonlinear.field import Field, SpeedField, as_field
from jaxrail.stability.nonlinear.hopf import _critical_eigen, _hopf_point, first_lyapunov_coefficient
from jaxrail.stability.nonlinear.shooting import flow

__all__ = ["NonlinearCriticalSpeed", "nonlinear_critical_speed", "NCS_STATUS", "NCS_FOLD", "NCS_HOPF",
           "NCS_NO_HOPF", "NCS_BRANCH_FAILED", "NCS_NO_FOLD", "CycleFold", "cycle_fold", "FOLD_STATUS", "FOLD_FOUND",
           "FOLD_NOT_FOUND", "FOLD_BRANCH_FAILED"]

NCS_FOLD, NCS_HOPF, NCS_NO_HOPF, NCS_BRANCH_FAILED, NCS_NO_FOLD = 0, 1, 2, 3, 4
NCS_STATUS = {
    NCS_FOLD: "fold of cycles (subcritical hunting bifurcation)",
    NCS_HOPF: "Hopf speed (no fold below it: supercritical)",
    NCS_NO_HOPF: "no Hopf point in the bracket",
    NCS_BRANCH_FAILED: "the cycle branch failed before turning (see branch.status)",
    NCS_NO_FOLD: "subcritical, but no fold inside the parameter window (speed is the window's edge, a bound)",
}


class NonlinearCriticalSpeed(eqx.Module):
    """Result of `nonlinear_critical_speed` (fields may carry leading batch axes).

    Attributes:
        speed: the nonlinear critical speed p_nl [m/s for a model] (NaN for status 2 and 3);
            differentiable (implicit function theorem).
        hopf_speed: the linear (Hopf) critical speed [m/s].
        frequency: hunting frequency at the Hopf point [Hz].
        fold_frequency: frequency 1/T of the cycle at p_nl [Hz].
        fold_amplitude: amplitude of the monitored state at p_nl [state units].
        lyapunov: first Lyapunov coefficient (> 0 subcritical).
        subcritical: the branch leaves the Hopf point towards lower speeds.
        type_agrees: the sign of l₁ and the branch direction agree.
        status: `NCS_STATUS` code.
        branch: the cycle `Branch`.
    """

    speed: Float[Array, ""]
    hopf_speed: Float[Array, ""]
    frequency: Float[Array, ""]
    fold_frequency: Float[Array, ""]
    fold_amplitude: Float[Array, ""]
    lyapunov: Float[Array, ""]
    subcritical: Bool[Array, ""]
    type_agrees: Bool[Array, ""]
    status: Int[Array, ""]
    branch: Branch

    @property
    def message(self) -> str:
        return NCS_STATUS.get(int(np.asarray(self.status)), "?")

    def __repr__(self) -> str:
        try:
            kind = "subcritical" if bool(self.subcritical) else "supercritical"
            return (f"NonlinearCriticalSpeed(speed={float(self.speed):.6g}, hopf_speed={float(self.hopf_speed):.6g}, "
                    f"{kind}, l1={float(self.lyapunov):.3g}, status={int(self.status)} '{self.message}')")
        except TypeError:
            return f"NonlinearCriticalSpeed(batch shape {np.shape(self.speed)})"


def _hopf_of(field: Field, bracket, x_eq, linear_kwargs):
    """(p*, ω, q, converged) of the field's Hopf point; for a model the linear
    `critical_speed` (tested sweep + Newton), otherwise the generic `hopf_point`."""
    lo, hi = bracket
    if isinstance(field, SpeedField) and hasattr(field.model, "layout") and field.track is None:
        from jaxrail.stability.critical_speed import critical_speed

        cs = critical_speed(field.model, bracket=(lo, hi), **linear_kwargs)
        return cs.speed, 2 * jnp.pi * cs.frequency, cs.mode, cs.converged
    hp = _hopf_point(field, x_eq, jnp.asarray(lo, x_eq.dtype), jnp.asarray(hi, x_eq.dtype), tol=1e-13,
                     iterations=60)
    return hp.parameter, hp.omega, hp.mode, hp.converged


def nonlinear_critical_speed(system, *, bracket, p_bounds=None, x_eq=None, n_points: int = 40, segments: int = 1,
                             steps: int = 128, amplitude_state=0, start_amplitude=None, amplitude_scale=None,
                             parameter_scale=None, amplitude_limit: float = np.inf, h0: float = 0.5,
                             h_max: float = 4.0, h_min: float = 1e-4, max_folds: int = 4, linear_kwargs: dict | None = None, track=None) -> NonlinearCriticalSpeed:
    """The nonlinear critical speed of ``system`` (module docstring), with its type.

    Args:
        system: a jaxrail model (parameter = speed [m/s] on ideal straight track) or a `Field`.
        bracket: (p_lo, p_hi) holding the Hopf point (passed to `critical_speed` for a model).
        p_bounds: window of the cycle continuation (default (0.2 p_lo, 1.5 p_hi)).
        x_eq: the equilibrium (default the field's guess: the centred vehicle).
        n_points … max_folds: as `cycle_branch`.
        linear_kwargs: extra arguments of `critical_speed` (model only).

    Returns:
        `NonlinearCriticalSpeed`; ``jax.grad`` of ``.speed`` w.r.t. the model's (or
        field's) array leaves is exact (implicit).  jit- and vmap-safe.
    """
    field = as_field(system, track=track)
    dtype = jnp.result_type(float)
    lo, hi = float(bracket[0]), float(bracket[1])
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ValueError(f"nonlinear_critical_speed: bracket must be (lo, hi) with lo < hi, got {bracket}")
    if p_bounds is None:
        p_bounds = (0.2 * lo if lo > 0 else lo - (hi - lo), 1.5 * hi if hi > 0 else hi + (hi - lo))
    x = field.equilibrium_guess(jnp.asarray(lo, dtype)) if x_eq is None else jnp.asarray(x_eq, dtype)
    static = dict(n_points=n_points, segments=segments, steps=steps, amp_idx=_state_index(field, amplitude_state),
                  max_folds=max_folds)
    dynamic = dynamic_options(field, p_bounds, start_amplitude, amplitude_scale, parameter_scale, amplitude_limit, h0,
                              h_max, h_min)
    return _ncs(field, x, (lo, hi), static, dynamic, dict(linear_kwargs or {}))


def _ncs_primal(field, x, bracket, static, dynamic, linear_kwargs):
    """Everything, without gradients; also the data the implicit gradient needs."""
    p_h, omega, q, hopf_ok = _hopf_of(field, bracket, x, linear_kwargs)
    p_h = jnp.where(hopf_ok, p_h, 0.5 * (bracket[0] + bracket[1]))
    n = x.shape[0]
    pos = field.positions(n)
    qn = q / jnp.max(jnp.abs(q[pos]))
    k = jnp.asarray(pos)[jnp.argmax(jnp.abs(qn[pos]))]
    br, fold_data = _branch_jit(field, p_h, omega, x, qn, k, static, dynamic)
    l1 = _lyapunov_jit(field, p_h, x, q, omega)
    nvalid = br.count
    second = jnp.where(nvalid > 1, br.parameter[1], jnp.nan)
    subcritical = second < p_h
    folds = br.folds
    fmin_idx = jnp.nanargmin(jnp.where(jnp.isfinite(folds), folds, jnp.inf))
    fold_min = folds[fmin_idx]
    has_fold = jnp.isfinite(fold_min) & (fold_min < p_h) & br.fold_ok[fmin_idx]
    branch_ok = nvalid > 1
    pmin_branch = jnp.nanmin(jnp.where(br.valid, br.parameter, jnp.nan))
    status = jnp.where(~hopf_ok, NCS_NO_HOPF,
                       jnp.where(~branch_ok, NCS_BRANCH_FAILED,
                                 jnp.where(has_fold, NCS_FOLD,
                                           jnp.where(subcritical, NCS_NO_FOLD, NCS_HOPF)))).astype(jnp.int32)
    speed = jnp.where(status == NCS_FOLD, fold_min,
                      jnp.where(status == NCS_HOPF, p_h, jnp.where(status == NCS_NO_FOLD, pmin_branch, jnp.nan)))
    wf, tf, Jf, scale = fold_data
    w_star, t_star, J_star = wf[fmin_idx], tf[fmin_idx] * scale, Jf[fmin_idx]
    fold_T = w_star[-2]
    res = NonlinearCriticalSpeed(
        speed=speed, hopf_speed=jnp.where(hopf_ok, p_h, jnp.nan), frequency=omega / (2 * jnp.pi),
        fold_frequency=jnp.where(status == NCS_FOLD, 1.0 / fold_T, jnp.where(status == NCS_HOPF, omega / (2 * jnp.pi),
                                                                               jnp.nan)),
        fold_amplitude=jnp.where(status == NCS_FOLD, br.fold_amplitudes[fmin_idx],
                                 jnp.where(status == NCS_HOPF, 0.0, jnp.nan)),
        lyapunov=l1, subcritical=subcritical, type_agrees=(l1 > 0) == subcritical, status=status, branch=br)
    return res, (w_star, t_star, J_star, k, p_h, q, omega)


def _ncs(field, x, bracket, opts, dynamic, linear_kwargs):
    params, static = eqx.partition(field, eqx.is_inexact_array)

    @jax.custom_vjp
    def result_of(params):
        return _ncs_jit(eqx.combine(params, static), x, bracket, opts, dynamic, linear_kwargs)[0]

    def fwd(params):
        res, aux = _ncs_jit(eqx.combine(params, static), x, bracket, opts, dynamic, linear_kwargs)
        return res, (params, res.status, aux)

    def bwd(residuals, g_res):
        g = g_res.speed                      # only the speed carries a gradient
        params, status, (w_star, t_star, J_star, k, p_h, q, omega) = residuals
        gf = _fold_cotangent_jit(params, static, x, w_star, t_star, J_star, k, opts)
        gh = _hopf_cotangent_jit(params, static, x, p_h)
        use_fold = status == NCS_FOLD
        use_hopf = status == NCS_HOPF
        out = jax.tree.map(lambda a, b: g * jnp.where(use_fold, a, jnp.where(use_hopf, b, jnp.zeros_like(a))), gf, gh)
        return (out,)

    result_of.defvjp(fwd, bwd)
    return result_of(params)


def _ncs_jit(field, x, bracket, opts, dynamic, linear_kwargs):
    # Not one program: the Hopf point, l1 and the branch are compiled separately (one XLA
    # program holding all three, with the third derivatives of a vehicle rhs, did not
    # finish compiling in 17 min / 12 GB on the 2-core machine; the pieces compile apart).
    field = jax.lax.stop_gradient(field)
    return _ncs_primal(field, x, bracket, opts, dynamic, linear_kwargs)


@eqx.filter_jit
def _branch_jit(field, p_h, omega, x, qn, k, static, dynamic):
    return _cycle_branch_at(field, p_h, omega, x, qn, k, return_fold_data=True, **static, **dynamic)


@eqx.filter_jit
def _lyapunov_jit(field, p_h, x, q, omega):
    return first_lyapunov_coefficient(field, p_h, x, q, omega)


@eqx.filter_jit
def _fold_cotangent_jit(params, static, x, w_star, t_star, J_star, k, opts):
    return _fold_cotangent(params, static, x, w_star, t_star, J_star, k, opts)


@eqx.filter_jit
def _hopf_cotangent_jit(params, static, x, p_h):
    return _hopf_cotangent(params, static, x, p_h)


def _fold_cotangent(params, static, x, w_star, t_star, J_star, k, opts):
    """−ψᵀ ∂G/∂θ / ψᵀ ∂G/∂p at the fold (module docstring), as a pytree like ``params``."""
    n = x.shape[0]
    segments, steps = opts["segments"], opts["steps"]
    N1 = w_star.shape[0]
    M = jnp.concatenate([J_star, t_star[None, :]], axis=0)
    y = _linalg.solve(M.T, jnp.zeros((N1,), M.dtype).at[-1].set(1.0))
    psi = y[:-1]
    Gp = J_star[:, -1]
    e = (jnp.arange(n) == k).astype(x.dtype)

    def G_theta(prm):
        fld = eqx.combine(prm, static)
        X = w_star[:-2].reshape(segments, n)
        T, p = w_star[-2], w_star[-1]
        ends = jax.vmap(lambda xx: flow(fld, xx, T / segments, p, steps=steps, reverse_mode=True))(X)
        r = ends - jnp.roll(X, -1, axis=0)
        return jnp.concatenate([r.reshape(-1), jnp.dot(e, X[0] - x)[None]])

    _, vjp = jax.vjp(G_theta, params)
    (gt,) = vjp(psi)
    denom = jnp.dot(psi, Gp)
    return jax.tree.map(lambda a: -a / denom, gt)


def _hopf_cotangent(params, static, x, p_h):
    """−∂_θ Re λ / ∂_p Re λ at the Hopf point (first-order eigenvalue perturbation)."""
    field = eqx.combine(params, static)
    A = jax.jacfwd(lambda y: field(y, p_h))(x)
    lam, V = _linalg.eig(A)
    score = jnp.where(jnp.imag(lam) > 1e-9 * jnp.maximum(jnp.abs(lam), 1.0), jnp.real(lam), -jnp.inf)
    i = jnp.argmax(score)
    q = V[:, i]
    lamT, W = _linalg.eig(A.T)
    j = jnp.argmin(jnp.abs(lamT - lam[i]))
    pl = W[:, j]                                   # Aᵀ pl = λ pl  ⇔  plᵀ A = λ plᵀ
    denom = jnp.dot(pl, q)

    def re_lam(prm, p):
        fld = eqx.combine(prm, static)
        Aq = jax.jvp(lambda y: fld(y, p), (x,), (jnp.real(q),))[1] + 1j * jax.jvp(lambda y: fld(y, p), (x,),
                                                                                 (jnp.imag(q),))[1]
        return jnp.real(jnp.dot(pl, Aq) / denom)

    g_theta = jax.grad(re_lam, argnums=0)(params, p_h)
    g_p = jax.grad(re_lam, argnums=1)(params, p_h)
    return jax.tree.map(lambda a: -a / g_p, g_theta)


FOLD_FOUND, FOLD_NOT_FOUND, FOLD_BRANCH_FAILED = 0, 1, 2
FOLD_STATUS = {
    FOLD_FOUND: "fold of cycles found and refined",
    FOLD_NOT_FOUND: "no fold before the branch ended (see branch.status: window, points or amplitude limit)",
    FOLD_BRANCH_FAILED: "the branch did not get past its first point (see branch.status)",
}


class CycleFold(eqx.Module):
    """Result of `cycle_fold` (fields may carry leading batch axes).

    Attributes:
        speed: parameter of the first fold met along the branch [m/s for a model]
            (NaN unless status 0); differentiable (implicit function theorem).
        frequency: 1/T of the cycle at the fold [Hz].
        amplitude: the monitored state's half peak-to-peak at the fold [state units].
        refined: the secant refinement reached |t_p| < 1e-8 (the tangent's parameter
            component; the fold's speed and gradient are then exact to that order).  False:
            ``speed`` is the more extreme parameter of the two branch points that bracket
            the fold, and frequency, amplitude and the gradient are those of the corrected
            iterate with the smallest |t_p| (approximate).
        status: `FOLD_STATUS` code.
        branch: the cycle `Branch` from the orbit.
    """

    speed: Float[Array, ""]
    frequency: Float[Array, ""]
    amplitude: Float[Array, ""]
    refined: Bool[Array, ""]
    status: Int[Array, ""]
    branch: Branch

    @property
    def message(self) -> str:
        return FOLD_STATUS.get(int(np.asarray(self.status)), "?")

    def __repr__(self) -> str:
        try:
            return (f"CycleFold(speed={float(self.speed):.6g}, frequency={float(self.frequency):.6g} Hz, "
                    f"amplitude={float(self.amplitude):.6g}, refined={bool(self.refined)}, "
                    f"status={int(self.status)} '{self.message}')")
        except TypeError:
            return f"CycleFold(batch shape {np.shape(self.speed)})"


def cycle_fold(system, orbit, *, p_bounds, direction: float = -1.0, n_points: int = 24, segments: int = 1,
               steps: int = 256, amplitude_state=0, amplitude_scale=None, parameter_scale=None, phase_index=None,
               h0: float = 0.5, h_max: float = 4.0, h_min: float = 1e-4, max_folds: int = 1,
               track=None) -> CycleFold:
    """The fold of cycles reached by continuing a computed orbit (`orbit_branch`).

    Where the Hopf point is no good start (the DYTSI car: the large cycle below its Hopf
    speed is found by `jaxrail.simulate` and `periodic_orbit`), continuing that orbit
    towards lower speeds ends at the fold where the stable hunting cycle meets the
    unstable one: below it no hunting cycle exists, so its speed is the nonlinear critical
    speed of a subcritical car (the lower of it and the Hopf speed of `critical_speed`).

    Args:
        system, orbit, p_bounds, direction, n_points, segments, steps, amplitude_state,
        amplitude_scale, parameter_scale, phase_index, h0, h_max, h_min, track: as in
        `orbit_branch`.
        max_folds: folds refined along the branch (the first one is reported).

    Returns:
        `CycleFold`.  ``jax.grad`` of ``.speed`` with respect to the array leaves of the
        model (or field) is exact: dv*/dθ = −ψᵀ∂G/∂θ / ψᵀ∂G/∂v at the fold (the module
        docstring), one reverse pass through the flow, not a derivative through the
        continuation.
    """
    field, args, opts = orbit_branch(system, orbit, p_bounds=p_bounds, direction=direction, n_points=n_points,
                                     segments=segments, steps=steps, amplitude_state=amplitude_state,
                                     amplitude_scale=amplitude_scale, parameter_scale=parameter_scale,
                                     phase_index=phase_index, h0=h0, h_max=h_max, h_min=h_min, max_folds=max_folds,
                                     track=track, _prepared=True)
    args = jax.tree.map(jax.lax.stop_gradient, args)
    params, static = eqx.partition(field, eqx.is_inexact_array)
    fold_opts = dict(segments=segments, steps=steps)

    def primal(prm):
        br, (wf, tf, Jf, scale) = _orbit_branch_jit(eqx.combine(jax.lax.stop_gradient(prm), static), args, opts)
        has = jnp.isfinite(br.folds[0])
        refined = has & br.fold_ok[0]
        # unrefined: the turning point is the more extreme of the two points bracketing the
        # first fold (a corrector from the old tangent can land far round a sharp turn)
        kf = jnp.argmax((br.events & EVENT_FOLD) != 0)
        pa, pb = br.parameter[kf], br.parameter[jnp.minimum(kf + 1, br.parameter.shape[0] - 1)]
        turn = jnp.where(args[4] < 0, jnp.minimum(pa, pb), jnp.maximum(pa, pb))
        status = jnp.where(br.count <= 1, FOLD_BRANCH_FAILED, jnp.where(has, FOLD_FOUND, FOLD_NOT_FOUND))
        res = CycleFold(speed=jnp.where(has, jnp.where(refined, br.folds[0], turn), jnp.nan),
                        frequency=jnp.where(has, 1.0 / wf[0, -2], jnp.nan),
                        amplitude=jnp.where(has, br.fold_amplitudes[0], jnp.nan), refined=refined,
                        status=status.astype(jnp.int32), branch=br)
        return res, (wf[0], tf[0] * scale, Jf[0], status)

    @jax.custom_vjp
    def result_of(prm):
        return primal(prm)[0]

    def fwd(prm):
        res, aux = primal(prm)
        return res, (prm, aux)

    def bwd(residuals, g_res):
        prm, (w_star, t_star, J_star, status) = residuals
        gf = _fold_cotangent_jit(prm, static, args[0], w_star, t_star, J_star, opts["k"], fold_opts)
        ok = status == FOLD_FOUND
        return (jax.tree.map(lambda a: g_res.speed * jnp.where(ok, a, jnp.zeros_like(a)), gf),)

    result_of.defvjp(fwd, bwd)
    return result_of(params)


@eqx.filter_jit
def _orbit_branch_jit(field, args, opts):
    return _orbit_branch(field, *args, return_fold_data=True, **opts)
