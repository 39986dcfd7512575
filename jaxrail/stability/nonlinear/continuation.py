"""Branches of equilibria and of periodic orbits by pseudo-arclength continuation.

    hp = hopf_point(field, bracket)                   # or a model's critical_speed
    br = cycle_branch(field, hp.parameter, hp.omega, hp.x_eq, hp.mode, p_bounds=(lo, hi))
    br.parameter, br.amplitude, br.stable, br.folds    # the hunting branch and its folds
    eq = equilibrium_branch(field, p_start, p_end)     # steady states, with Hopf events

The cycle branch starts at a Hopf point (branch switching onto the small cycle
x ≈ x_eq + ε Re(q e^{iωt}), found with ε fixed, then continued in (X, T, p) with the
shooting equations of `shooting`), and follows growing amplitude.  Each point carries
its period, the amplitudes of all states, its Floquet multipliers and stability; the
intervals between points carry events: folds of cycles (the p component of the tangent
changes sign), period doubling (a real multiplier crosses −1), torus (a complex pair
crosses the unit circle) and the monitored amplitude reaching ``amplitude_limit``
(e.g. the flange clearance).  Folds are refined inside the continuation loop
(`arclength.pseudo_arclength`).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Complex, Float, Int

from jaxrail import _linalg
from jaxrail.stability.nonlinear.arclength import BRANCH_START_FAILED, BRANCH_STATUS, pseudo_arclength
from jaxrail.stability.nonlinear.field import Field, SpeedField, ParameterField, as_field
from jaxrail.stability.nonlinear.hopf import hopf_cycle_guess
from jaxrail.stability.nonlinear.shooting import (_initial_segments, cycle_residual_and_amplitudes,
                                                  default_phase_index, floquet, monodromy)

__all__ = ["Branch", "cycle_branch", "orbit_branch", "equilibrium_branch", "EVENT_FOLD", "EVENT_PERIOD_DOUBLING", "EVENT_TORUS",
           "EVENT_AMPLITUDE_LIMIT", "EVENT_HOPF", "EVENTS"]

EVENT_FOLD, EVENT_PERIOD_DOUBLING, EVENT_TORUS, EVENT_AMPLITUDE_LIMIT, EVENT_HOPF = 1, 2, 4, 8, 16
EVENTS = {EVENT_FOLD: "fold", EVENT_PERIOD_DOUBLING: "period doubling", EVENT_TORUS: "torus (Neimark-Sacker)",
          EVENT_AMPLITUDE_LIMIT: "amplitude limit (flange)", EVENT_HOPF: "Hopf"}


class Branch(eqx.Module):
    """A continued branch (fields may carry leading batch axes; K = n_points, entries past
    ``count`` are NaN / False).

    Attributes:
        kind: ``"cycle"`` or ``"equilibrium"`` (static).
        parameter: p of every point (K,) (speed [m/s] for a model).
        period: T [s] (cycles; NaN for equilibria) (K,).
        amplitude: half peak-to-peak of the monitored state (cycles) or its deviation
            from the first point (equilibria) (K,) [state units].
        amplitudes: the same for every state (K, n).
        states: X_0 of the cycle (on the section) or the equilibrium (K, n).
        multipliers: Floquet multipliers (cycles) or eigenvalues (equilibria) (K, n).
        stable: orbitally / asymptotically stable (K,).
        events: bit mask per interval (k, k+1) of `EVENTS` (K,).
        folds: parameter values of the refined folds (max_folds,), NaN padded, in branch order.
        fold_amplitudes: monitored amplitude at each fold (max_folds,).
        fold_ok: each fold refined to |t_p| < 1e-8 (max_folds,).
        count: number of valid points.
        status: `arclength.BRANCH_STATUS` code.
        amplitude_state: name of the monitored state (static).
    """

    parameter: Float[Array, " K"]
    period: Float[Array, " K"]
    amplitude: Float[Array, " K"]
    amplitudes: Float[Array, "K n"]
    states: Float[Array, "K n"]
    multipliers: Complex[Array, "K n"]
    stable: Bool[Array, " K"]
    events: Int[Array, " K"]
    folds: Float[Array, " F"]
    fold_amplitudes: Float[Array, " F"]
    fold_ok: Bool[Array, " F"]
    count: Int[Array, ""]
    status: Int[Array, ""]
    kind: str = eqx.field(static=True, default="cycle")
    amplitude_state: str = eqx.field(static=True, default="")

    @property
    def valid(self) -> Bool[Array, " K"]:
        return jnp.arange(self.parameter.shape[-1]) < self.count[..., None]

    @property
    def message(self) -> str:
        return BRANCH_STATUS.get(int(np.asarray(self.status)), "?")

    def event_points(self, event: int) -> np.ndarray:
        """Indices k of the intervals (k, k+1) that carry ``event`` (eager)."""
        return np.nonzero(np.asarray(self.events) & event)[0]

    def __repr__(self) -> str:
        try:
            n = int(self.count)
            p = np.asarray(self.parameter)[:n]
            folds = np.asarray(self.folds)
            folds = folds[np.isfinite(folds)]
            if n == 0:
                return f"Branch(kind={self.kind!r}, points=0, status={int(self.status)} '{self.message}')"
            return (f"Branch(kind={self.kind!r}, points={n}, parameter {p.min():.6g}..{p.max():.6g}, "
                    f"folds={np.round(folds, 6).tolist()}, status={int(self.status)} '{self.message}')")
        except TypeError:
            return f"Branch(kind={self.kind!r}, batch shape {np.shape(self.count)})"


def _state_index(field: Field, state) -> int:
    if isinstance(state, str):
        return list(field.state_names).index(state)
    return int(state)


def _interval_events(multipliers, trivial_mask, t_p, valid, amp, amplitude_limit):
    """Event bit masks of the intervals (k, k+1) of a cycle branch."""
    mu = multipliers
    absmu = jnp.where(trivial_mask, 0.0, jnp.abs(mu))
    outside = absmu > 1.0
    is_real = jnp.abs(jnp.imag(mu)) <= 1e-7 * jnp.maximum(jnp.abs(mu), 1e-300)
    n_neg = jnp.sum(outside & is_real & (jnp.real(mu) < 0), axis=-1)
    n_cpx = jnp.sum(outside & ~is_real, axis=-1)
    both = valid[:-1] & valid[1:]
    fold = (jnp.sign(t_p[:-1]) != jnp.sign(t_p[1:])) & both
    pd = (n_neg[:-1] != n_neg[1:]) & both
    tor = (n_cpx[:-1] != n_cpx[1:]) & both
    lim = (amp[:-1] <= amplitude_limit) & (amp[1:] > amplitude_limit) & both
    ev = fold * EVENT_FOLD + pd * EVENT_PERIOD_DOUBLING + tor * EVENT_TORUS + lim * EVENT_AMPLITUDE_LIMIT
    return jnp.concatenate([ev, jnp.zeros((1,), ev.dtype)]).astype(jnp.int32)


def dynamic_options(field, p_bounds, start_amplitude, amplitude_scale, parameter_scale, amplitude_limit, h0, h_max,
                    h_min) -> dict:
    """The branch's numerical settings as arrays (traced, so that changing one does not
    recompile), with the defaults of `_defaults` filled in."""
    dt = jnp.result_type(float)
    eps0, scale0 = _defaults(field)
    a = lambda v: jnp.asarray(v, dt)
    return dict(p_bounds=(a(p_bounds[0]), a(p_bounds[1])), eps=a(eps0 if start_amplitude is None else start_amplitude),
                amp_scale=a(scale0 if amplitude_scale is None else amplitude_scale),
                p_scale=None if parameter_scale is None else a(parameter_scale), amplitude_limit=a(amplitude_limit),
                h0=a(h0), h_max=a(h_max), h_min=a(h_min))


def _defaults(field: Field):
    """(start amplitude ε, amplitude scale) in state units: 0.1 mm and 2 mm for vehicles."""
    if isinstance(field, (SpeedField, ParameterField)):
        return 1e-4, 2e-3
    return 1e-2, 0.2


def cycle_branch(system, parameter, omega, x_eq, mode, *, p_bounds, n_points: int = 40, segments: int = 1,
                 steps: int = 128, amplitude_state=0, start_amplitude=None, amplitude_scale=None,
                 parameter_scale=None, amplitude_limit: float = np.inf, h0: float = 0.5, h_max: float = 4.0,
                 h_min: float = 1e-4, max_folds: int = 4, track=None) -> Branch:
    """The branch of periodic orbits born at the Hopf point (parameter, ±iω, x_eq, q).

    Args:
        system: a jaxrail model (parameter = speed [m/s]) or a `Field`.
        parameter, omega, x_eq, mode: the Hopf point: p*, ω [rad/s], the equilibrium (n,)
            and the critical right eigenvector q (n,) — e.g. from `hopf_point`, or from a
            model's `critical_speed` (speed, 2π·frequency, zeros, mode).
        p_bounds: (p_lo, p_hi), the parameter window.
        n_points: maximal number of branch points (static; the buffers' length).
        segments, steps: shooting segments and Tsit5 steps per segment.
        amplitude_state: the monitored state (name or index; default the first state —
            the leading wheelset's lateral displacement of a vehicle).
        start_amplitude: ε of the first cycle, as the largest state excursion (default
            0.1 mm for a model, 0.01 for a `FunctionField`).
        amplitude_scale: scale of the states in the arclength norm (default 2 mm / 0.2).
        parameter_scale: scale of p in the norm (default 5 % of |p*|, at least 0.05).
        amplitude_limit: the branch ends where the monitored amplitude exceeds this (e.g.
            the flange clearance [m]); the crossing is an `EVENT_AMPLITUDE_LIMIT`.
        h0, h_max, h_min: initial, largest and smallest arclength steps (scaled units).
        max_folds: folds refined (static).

    Returns:
        `Branch` (kind ``"cycle"``).  jit-able (the inputs may be traced) and vmap-safe.
    """
    field = as_field(system, track=track)
    return _cycle_branch(field, jnp.asarray(parameter, dtype=jnp.result_type(float)), jnp.asarray(omega),
                         jnp.asarray(x_eq), jnp.asarray(mode), n_points=n_points, segments=segments, steps=steps,
                         amp_idx=_state_index(field, amplitude_state), max_folds=max_folds,
                         **dynamic_options(field, p_bounds, start_amplitude, amplitude_scale, parameter_scale,
                                           amplitude_limit, h0, h_max, h_min))


@eqx.filter_jit
def _cycle_branch(field, p_h, omega, x_eq, q, *, p_bounds, n_points, segments, steps, amp_idx, eps, amp_scale, p_scale,
                  amplitude_limit, h0, h_max, h_min, max_folds):
    n = x_eq.shape[0]
    dtype = x_eq.dtype
    pos = field.positions(n)
    qn = q / jnp.max(jnp.abs(q[pos]))                            # unit largest position component
    k = jnp.asarray(pos)[jnp.argmax(jnp.abs(qn[pos]))]           # section: the largest position component
    return _cycle_branch_at(field, p_h, omega, x_eq, qn, k, p_bounds=p_bounds, n_points=n_points,
                            segments=segments, steps=steps, amp_idx=amp_idx, eps=eps, amp_scale=amp_scale,
                            p_scale=p_scale, amplitude_limit=amplitude_limit, h0=h0, h_max=h_max, h_min=h_min,
                            max_folds=max_folds)


def _cycle_branch_at(field, p_h, omega, x_eq, qn, k, *, p_bounds, n_points, segments, steps, amp_idx, eps, amp_scale,
                     p_scale, amplitude_limit, h0, h_max, h_min, max_folds, return_fold_data=False):
    n = x_eq.shape[0]
    dtype = x_eq.dtype
    G = cycle_problem(field, x_eq, k, n=n, segments=segments, steps=steps, amp_idx=amp_idx)
    x0, T0, dirn = hopf_cycle_guess(x_eq, qn, omega, k, eps, field.positions(n))
    X0 = x0[None] if segments == 1 else _initial_segments(field, x0, T0, p_h, segments=segments, steps=steps)
    w_guess = jnp.concatenate([X0.reshape(-1), T0[None], p_h[None]])
    a = jnp.zeros_like(w_guess).at[:n].set(dirn / jnp.dot(dirn, dirn))

    s_state = amp_scale * jnp.maximum(jnp.abs(qn), 0.05)
    s_x = jnp.tile(s_state, segments)
    ps = p_scale if p_scale is not None else jnp.maximum(0.05 * jnp.abs(p_h), 0.05)
    scale = jnp.concatenate([s_x, (T0 * 0.1)[None], jnp.asarray(ps, dtype)[None]])
    # start: a·(w − w_guess) = 0, i.e. the amplitude ε along Re q, as a scaled linear condition
    res = pseudo_arclength(G, w_guess, a * scale, scale, n_points=n_points, h0=h0, h_min=h_min, h_max=h_max,
                           p_bounds=p_bounds, monitor_limit=amplitude_limit, max_folds=max_folds)
    branch = _cycle_branch_from_result(field, res, n=n, segments=segments, amp_idx=amp_idx,
                                       amplitude_limit=amplitude_limit, max_folds=max_folds)
    if return_fold_data:
        return branch, (res.fold_points, res.fold_tangents, res.fold_jacobians, scale)
    return branch


def _cycle_branch_from_result(field, res, *, n, segments, amp_idx, amplitude_limit, max_folds) -> Branch:
    """The `Branch` of a cycle continuation: multipliers (deflated, `floquet`), stability
    and the interval events, from the `pseudo_arclength` result."""
    n_points = res.points.shape[0]
    valid = jnp.arange(n_points) < res.count
    amps = jnp.where(valid[:, None], res.monitor[:, 1:], jnp.nan)
    N = res.points.shape[1] - 1
    P0 = jnp.where(valid[:, None], res.points, jnp.nan_to_num(res.points[0])[None])
    mu, triv, mmax, _ = jax.vmap(lambda J, w: floquet(monodromy(J[:, :N], n, segments), field(w[:n], w[-1])))(
        jnp.where(valid[:, None, None], res.jacobians, jnp.nan_to_num(res.jacobians[0])[None]), P0)
    trivial_mask = jnp.arange(n)[None, :] == triv[:, None]
    mu = jnp.where(valid[:, None], mu, jnp.nan)
    stable = valid & (mmax < 1.0)
    t_p = res.tangents[:, -1]
    events = _interval_events(mu, trivial_mask, t_p, valid, amps[:, amp_idx], amplitude_limit)
    has = jnp.arange(max_folds) < res.fold_count
    P = res.points
    return Branch(parameter=jnp.where(valid, P[:, -1], jnp.nan), period=jnp.where(valid, P[:, -2], jnp.nan),
                  amplitude=amps[:, amp_idx], amplitudes=amps,
                  states=jnp.where(valid[:, None], P[:, :n], jnp.nan), multipliers=mu, stable=stable,
                  events=events, folds=jnp.where(has, res.fold_points[:, -1], jnp.nan),
                  fold_amplitudes=jnp.where(has, res.fold_monitor[:, 0], jnp.nan), fold_ok=has & res.fold_ok,
                  count=res.count, status=res.status, kind="cycle",
                  amplitude_state=tuple(field.state_names)[amp_idx])


def orbit_branch(system, orbit, *, p_bounds, direction: float = -1.0, n_points: int = 24, segments: int = 1,
                 steps: int = 256, amplitude_state=0, amplitude_scale=None, parameter_scale=None,
                 phase_index: int | str | None = None, amplitude_limit: float = np.inf, h0: float = 0.5,
                 h_max: float = 4.0, h_min: float = 1e-4, max_folds: int = 4, track=None, _prepared: bool = False
                 ) -> Branch:
    """The branch of periodic orbits through a computed orbit, continued in ``direction``.

    The way onto a hunting branch when the Hopf point is no good start: a large cycle
    found by `periodic_orbit` from a `jaxrail.simulate` run (e.g. the DYTSI car at
    110 m/s, below its Hopf speed), continued towards lower speeds down to the fold,
    which is the nonlinear critical speed.  The first point is the orbit itself (the
    corrector at fixed parameter), then pseudo-arclength steps as in `cycle_branch`.

    Args:
        system: a jaxrail model (parameter = speed [m/s]) or a `Field`.
        orbit: a converged `PeriodicOrbit` of ``system`` (its parameter, period and X_0).
        p_bounds: (p_lo, p_hi), the parameter window.
        direction: −1 (default) continues towards lower parameter values, +1 higher.
        n_points, segments, steps, amplitude_limit, h0, h_max, h_min, max_folds, track:
            as in `cycle_branch` (``steps`` per segment; 256 is the orbit's default).
        amplitude_state: the monitored state (name or index; default the first state).
        amplitude_scale: scale of the states in the arclength norm (default: each
            state's half peak-to-peak on the orbit, at least 5 % of the largest position
            amplitude).
        parameter_scale: scale of p (default 5 % of |p|, at least 0.05).
        phase_index: the section state, X_0[k] held at the orbit's value (default: the
            orbit's own, `PeriodicOrbit.phase_index`; else the state that moves fastest at
            X_0, so that the section is crossed transversally).

    Returns:
        `Branch` (kind ``"cycle"``); jit-able and vmap-safe like `cycle_branch`.
    """
    field = as_field(system, track=track)
    X = jnp.asarray(orbit.states)
    if X.ndim != 2:
        raise ValueError("orbit_branch: orbit must be one PeriodicOrbit (states (segments, n)), not a batch")
    n = X.shape[-1]
    pos = field.positions(n)
    amps = jnp.asarray(orbit.amplitudes)
    if phase_index is None:
        k = orbit.phase_index if getattr(orbit, "phase_index", -1) >= 0 else default_phase_index(field, X[0],
                                                                                                 orbit.parameter)
    else:
        k = _state_index(field, phase_index)
    if amplitude_scale is None:
        ref = jnp.max(amps[jnp.asarray(pos)])
        s_state = jnp.maximum(amps, 0.05 * ref)
    else:
        s_state = jnp.broadcast_to(jnp.asarray(amplitude_scale, X.dtype), (n,))
    p0 = jnp.asarray(orbit.parameter, X.dtype)
    if not np.isfinite(float(direction)) or float(direction) == 0.0:
        raise ValueError(f"orbit_branch: direction must be +1 or -1, got {direction!r}")
    dt = jnp.result_type(float)
    amp_idx = _state_index(field, amplitude_state)
    args = (X[0], jnp.asarray(orbit.period, dt), p0, s_state, jnp.sign(jnp.asarray(direction, dt)), amps[amp_idx])
    opts = dict(k=k, n_points=n_points, segments=segments, steps=steps, amp_idx=amp_idx,
                max_folds=max_folds, p_bounds=(jnp.asarray(p_bounds[0], dt), jnp.asarray(p_bounds[1], dt)),
                p_scale=None if parameter_scale is None else jnp.asarray(parameter_scale, dt),
                amplitude_limit=jnp.asarray(amplitude_limit, dt), h0=jnp.asarray(h0, dt),
                h_max=jnp.asarray(h_max, dt), h_min=jnp.asarray(h_min, dt))
    if _prepared:
        return field, args, opts
    return _orbit_branch(field, *args, **opts)


@eqx.filter_jit
def _orbit_branch(field, x0, T0, p0, s_state, direction, start_amplitude, *, k, n_points, segments, steps, amp_idx, max_folds,
                  p_bounds, p_scale, amplitude_limit, h0, h_max, h_min, return_fold_data=False):
    n = x0.shape[0]
    dtype = x0.dtype
    sel = (jnp.arange(n) == k).astype(dtype)
    G = _cycle_problem_at(field, jnp.dot(sel, x0), sel, n=n, segments=segments, steps=steps, amp_idx=amp_idx)
    X0 = x0[None] if segments == 1 else _initial_segments(field, x0, T0, p0, segments=segments, steps=steps)
    w_guess = jnp.concatenate([X0.reshape(-1), T0[None], p0[None]])
    ps = p_scale if p_scale is not None else jnp.maximum(0.05 * jnp.abs(p0), 0.05)
    scale = jnp.concatenate([jnp.tile(s_state, segments), (T0 * 0.1)[None], jnp.asarray(ps, dtype)[None]])
    # start: the parameter fixed at the orbit's (t_start = ±e_p orients the first tangent)
    t_start = jnp.zeros_like(w_guess).at[-1].set(direction)
    # a step past a fold may land on the equilibrium (amplitude 0): refused, the step halved
    floor = 1e-6 * start_amplitude
    res = pseudo_arclength(G, w_guess, t_start, scale, n_points=n_points, h0=h0, h_min=h_min, h_max=h_max,
                           p_bounds=p_bounds, monitor_limit=amplitude_limit, monitor_floor=floor,
                           max_folds=max_folds)
    branch = _cycle_branch_from_result(field, res, n=n, segments=segments, amp_idx=amp_idx,
                                       amplitude_limit=amplitude_limit, max_folds=max_folds)
    if return_fold_data:
        return branch, (res.fold_points, res.fold_tangents, res.fold_jacobians, scale)
    return branch


def cycle_problem(field, x_eq, k, *, n, segments, steps, amp_idx):
    """G(w) = (shooting equations, (monitored amplitude, all amplitudes)) for w = (X, T, p),
    with the section x_k = x_eq,k (k may be traced: one-hot selection)."""
    sel = (jnp.arange(n) == k).astype(x_eq.dtype)
    return _cycle_problem_at(field, jnp.dot(sel, x_eq), sel, n=n, segments=segments, steps=steps, amp_idx=amp_idx)


def _cycle_problem_at(field, phase_value, sel, *, n, segments, steps, amp_idx):
    """G(w) of `cycle_problem` with the section sel·X_0 = phase_value."""
    def G(w):
        r, amps = cycle_residual_and_amplitudes(field, w[:-1], w[-1], n=n, segments=segments, steps=steps,
                                                phase_selector=sel, phase_value=phase_value)
        return r, jnp.concatenate([amps[amp_idx][None], amps])
    return G


def equilibrium_branch(system, p_start, p_end, *, x0=None, n_points: int = 40, amplitude_state=0, scale=None,
                       h0: float = 0.5, h_max: float = 4.0, h_min: float = 1e-4, track=None) -> Branch:
    """Steady states x*(p) from p_start towards p_end by pseudo-arclength continuation, with
    their eigenvalues (``multipliers``), stability (max Re λ < 0) and Hopf events (a
    complex pair crossing the imaginary axis).  ``scale``: per-state scale of the
    arclength norm (default 1 mm for a model, 0.1 otherwise)."""
    field = as_field(system, track=track)
    p0 = jnp.asarray(p_start, dtype=jnp.result_type(float))
    x = field.equilibrium_guess(p0) if x0 is None else jnp.asarray(x0)
    n = x.shape[0]
    s = (1e-3 if isinstance(field, (SpeedField, ParameterField)) else 0.1) if scale is None else scale
    span = abs(float(p_end) - float(p_start))
    return _equilibrium_branch(field, p0, x, jnp.asarray(float(np.sign(float(p_end) - float(p_start)))),
                               p_bounds=(min(float(p_start), float(p_end)) - 1e-12 * span,
                                         max(float(p_start), float(p_end)) + 1e-12 * span),
                               n_points=n_points, amp_idx=_state_index(field, amplitude_state),
                               scale=jnp.concatenate([jnp.broadcast_to(jnp.asarray(s, x.dtype), (n,)),
                                                      jnp.asarray([span / 20], x.dtype)]),
                               h0=h0, h_max=h_max, h_min=h_min)


@eqx.filter_jit
def _equilibrium_branch(field, p0, x, direction, *, p_bounds, n_points, amp_idx, scale, h0, h_max, h_min):
    n = x.shape[0]
    G = lambda w: (field(w[:n], w[n]), jnp.zeros((1,), w.dtype))
    w_guess = jnp.concatenate([x, p0[None]])
    t_start = jnp.zeros_like(w_guess).at[-1].set(1.0)          # start: p = p0
    # first tangent along t_start; orient the branch towards p_end by the sign of the scale
    res = pseudo_arclength(G, w_guess, t_start * direction, scale, n_points=n_points, h0=h0, h_min=h_min,
                           h_max=h_max, p_bounds=p_bounds, max_folds=1)
    ok = res.status != BRANCH_START_FAILED
    valid = jnp.arange(n_points) < res.count
    lam = jax.vmap(lambda J: _linalg.eigvals(J[:, :n]))(jnp.where(valid[:, None, None], res.jacobians,
                                                                 jnp.nan_to_num(res.jacobians[0])[None]))
    lam = jnp.where(valid[:, None], lam, jnp.nan)
    cpx = jnp.imag(lam) > 1e-9
    re_c = jnp.max(jnp.where(cpx, jnp.real(lam), -jnp.inf), axis=-1)
    stable = valid & (jnp.max(jnp.real(lam), axis=-1) < 0)
    both = valid[:-1] & valid[1:]
    hopf = (jnp.sign(re_c[:-1]) != jnp.sign(re_c[1:])) & both & jnp.isfinite(re_c[:-1]) & jnp.isfinite(re_c[1:])
    t_p = res.tangents[:, -1]
    fold = (jnp.sign(t_p[:-1]) != jnp.sign(t_p[1:])) & both
    ev = jnp.concatenate([hopf * EVENT_HOPF + fold * EVENT_FOLD, jnp.zeros((1,), jnp.int32)]).astype(jnp.int32)
    X = jnp.where(valid[:, None], res.points[:, :n], jnp.nan)
    dev = jnp.abs(X - X[0][None])
    nan1 = jnp.full((1,), jnp.nan, x.dtype)
    return Branch(parameter=jnp.where(valid, res.points[:, -1], jnp.nan), period=jnp.full((n_points,), jnp.nan),
                  amplitude=dev[:, amp_idx], amplitudes=dev, states=X, multipliers=lam, stable=stable, events=ev,
                  folds=nan1, fold_amplitudes=nan1, fold_ok=jnp.zeros((1,), bool),
                  count=res.count, status=res.status, kind="equilibrium",
                  amplitude_state=tuple(field.state_names)[amp_idx])
