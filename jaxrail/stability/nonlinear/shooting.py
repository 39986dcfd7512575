"""Periodic orbits by single and multiple shooting on the diffrax flow, with Floquet multipliers.

A periodic orbit of ẋ = f(x, p) with period T is sought as m segment start states
X_0 … X_{m−1} and T:

    φ(X_i, T/m; p) − X_{(i+1) mod m} = 0        (i = 0 … m−1, m·n equations)
    X_0[k] − c = 0                              (phase condition: a Poincaré section)

φ(x, τ; p) is the flow over time τ, integrated as dx/ds = τ f(x, p) on s ∈ [0, 1] with a
fixed number of Tsit5 steps (so the discrete flow, and its derivatives, are smooth in
x, τ and p; Newton converges quadratically on the exact Jacobian).  The monodromy matrix
is the product of the segment Jacobians Φ_i = ∂φ/∂x(X_i), read off the shooting Jacobian
that `jax.jacfwd` builds through the flow (`diffrax.ForwardMode`); measured against the
variational equations it is the same computation (the jvp of the flow *is* the
variational equation, integrated with the same steps), so no second code path is kept.
Floquet multipliers are its eigenvalues; one of them is the trivial multiplier 1, whose
eigenvector f(X_0) is known exactly, so the others are computed with it deflated (`floquet`).
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Complex, Float, Int

from jaxrail import _linalg
from jaxrail.stability.nonlinear.field import Field, as_field
from jaxrail.stability.nonlinear.newton import NEWTON_CONVERGED, NEWTON_NONFINITE, newton

__all__ = ["PeriodicOrbit", "periodic_orbit", "flow", "orbit_trajectory", "cycle_residual",
           "cycle_residual_and_amplitudes", "peak_values", "floquet",
           "guess_from_trajectory", "ORBIT_STATUS", "ORBIT_CONVERGED", "ORBIT_NOT_CONVERGED", "ORBIT_NONFINITE",
           "ORBIT_TRIVIAL"]

ORBIT_CONVERGED, ORBIT_NOT_CONVERGED, ORBIT_NONFINITE, ORBIT_TRIVIAL = 0, 1, 2, 3
ORBIT_STATUS = {ORBIT_CONVERGED: "converged", ORBIT_NOT_CONVERGED: "Newton did not converge",
                ORBIT_NONFINITE: "non-finite flow or residual (diverged)",
                ORBIT_TRIVIAL: "collapsed onto the equilibrium (no cycle)"}


def _flow_with_states(field: Field, x0, tau, p, steps: int, scan_kind: str = "lax"):
    """(x(τ), the states after each of the ``steps`` steps (steps, n)) of ẋ = f(x, p):
    ``steps`` fixed Tsit5 steps of dx/ds = τ f(x, p) on s ∈ [0, 1], taken with diffrax's
    `Tsit5.step` inside a `jax.lax.scan` (far cheaper to compile than an adaptive-solve
    loop).  ``scan_kind`` is the stage loop's: ``"lax"`` (forward mode; the fastest) or
    ``"bounded"`` (forward and reverse mode)."""
    term = diffrax.ODETerm(lambda s, x, a: a[0] * field(x, a[1]))
    solver = diffrax.Tsit5(scan_kind=scan_kind)
    h = 1.0 / steps
    args = (tau, p)
    zero = jnp.zeros((), x0.dtype)
    state = solver.init(term, zero, zero + h, x0, args)

    def step(carry, i):
        x, st = carry
        t0 = i * h
        x1, _, _, st1, _ = solver.step(term, t0, t0 + h, x, args, st, made_jump=False)
        return (x1, st1), x1

    (x_end, _), xs = jax.lax.scan(step, (x0, state), jnp.arange(steps, dtype=x0.dtype))
    return x_end, xs


def flow(field: Field, x0: Float[Array, " n"], tau: Float[Array, ""], p: Float[Array, ""], *,
         steps: int, reverse_mode: bool = False) -> Float[Array, " n"]:
    """x(τ) of ẋ = f(x, p), x(0) = x0, with ``steps`` fixed Tsit5 steps (see
    `_flow_with_states`); ``reverse_mode=True`` makes it differentiable by `jax.vjp`."""
    return _flow_with_states(field, x0, tau, p, steps, "bounded" if reverse_mode else "lax")[0]


def peak_values(xs: Float[Array, "m n"]) -> tuple[Float[Array, " n"], Float[Array, " n"]]:
    """(max, min) of every column of a periodic sample (m equally spaced points of one
    period), refined by the parabola through the extreme sample and its two neighbours
    (error O(h⁴) for a smooth orbit instead of the O(h²) of the raw samples)."""
    def refine(y, sign):
        z = sign * y
        i = jnp.argmax(z)
        m = y.shape[0]
        a, b, c = z[(i - 1) % m], z[i], z[(i + 1) % m]
        den = a - 2 * b + c
        off = jnp.where(den < 0, 0.5 * (a - c) / jnp.where(den < 0, den, -1.0), 0.0)
        return sign * (b - 0.25 * (a - c) * off)
    mx = jax.vmap(lambda y: refine(y, 1.0), in_axes=1)(xs)
    mn = jax.vmap(lambda y: refine(y, -1.0), in_axes=1)(xs)
    return mx, mn


def orbit_trajectory(field: Field, x0, period, p, *, steps: int) -> Float[Array, "steps n"]:
    """States after each of the ``steps`` equal steps over one period from x0 (the last
    one is x(T) ≈ x0 on a converged orbit)."""
    return _flow_with_states(field, x0, period, p, steps)[1]


def cycle_residual_and_amplitudes(field: Field, u, p, *, n: int, segments: int, steps: int, phase_selector,
                                  phase_value):
    """(the m·n + 1 shooting equations for u = (X_0 … X_{m−1}, T), half peak-to-peak of
    every state over the orbit (n,)).  ``phase_selector`` (n,) picks the section state
    (a one-hot vector, so that the index may be traced)."""
    X = u[:-1].reshape(segments, n)
    T = u[-1]
    ends, xs = jax.vmap(lambda x: _flow_with_states(field, x, T / segments, p, steps))(X)
    r = ends - jnp.roll(X, -1, axis=0)
    mx, mn = peak_values(xs.reshape(segments * steps, n))
    res = jnp.concatenate([r.reshape(-1), (jnp.dot(phase_selector, X[0]) - phase_value)[None]])
    return res, 0.5 * (mx - mn)


def cycle_residual(field: Field, u: Float[Array, " N"], p, *, n: int, segments: int, steps: int, phase_index: int,
                   phase_value) -> Float[Array, " N"]:
    """The m·n + 1 shooting equations for u = (X_0 … X_{m−1}, T) (module docstring)."""
    sel = (jnp.arange(n) == phase_index).astype(u.dtype)
    return cycle_residual_and_amplitudes(field, u, p, n=n, segments=segments, steps=steps, phase_selector=sel,
                                         phase_value=phase_value)[0]


def monodromy(J: Float[Array, "N N"], n: int, segments: int) -> Float[Array, "n n"]:
    """Monodromy matrix Φ_{m−1}···Φ_0 from the shooting Jacobian ∂(residual)/∂u."""
    M = jnp.eye(n, dtype=J.dtype)
    for i in range(segments):
        Phi = J[i * n:(i + 1) * n, i * n:(i + 1) * n]
        if segments == 1:           # the residual is φ(X_0) − X_0: its block is Φ − I
            Phi = Phi + jnp.eye(n, dtype=J.dtype)
        M = Phi @ M
    return M


def floquet(M: Float[Array, "n n"], direction: Float[Array, " n"] | None = None
            ) -> tuple[Complex[Array, " n"], Int[Array, ""], Float[Array, ""], Float[Array, ""]]:
    """Floquet multipliers of the monodromy matrix M.

    Args:
        M: monodromy matrix (n, n).
        direction: the orbit's velocity f(X_0) (n,), the exact eigenvector of the trivial
            multiplier 1 of the flow.  Given, the non-trivial multipliers are the
            eigenvalues of the map that M induces on R^n / span(f(X_0)) (M deflated by its
            known eigenvector: B^T M B with B an orthonormal basis of f(X_0)^⊥), and the
            trivial multiplier is the Rayleigh quotient f^T M f / f^T f.  Without it, the
            trivial multiplier is the eigenvalue closest to 1.

    Returns:
        (multipliers sorted by decreasing modulus (n,), index of the trivial one,
        largest modulus of the others, resolution of the trivial direction: |M f − f|/|f|
        with ``direction``, else |μ_trivial − 1|).

    Why the deflation: the velocity f(x(t)) is the sharpest signal of the orbit (every
    creep-saturation onset and flange touch is in it), so a fixed-step flow resolves the
    trivial direction worst.  On the DYTSI car at 110 m/s with 256 Tsit5 steps
    |M f − f|/|f| = 4.7e-2 and the eigenvalue nearest the trivial one is 1.157, while the
    deflated multipliers agree with those of 2048 steps to 3e-4 (docs/nonlinear.md).
    """
    if direction is None:
        mu = _linalg.eigvals(M)
        mu = mu[jnp.argsort(-jnp.abs(mu))]
        trivial = jnp.argmin(jnp.abs(mu - 1.0))
        others = jnp.where(jnp.arange(mu.shape[0]) == trivial, 0.0, jnp.abs(mu))
        return mu, trivial.astype(jnp.int32), jnp.max(others), jnp.abs(mu[trivial] - 1.0)
    n = M.shape[0]
    v = direction / jnp.linalg.norm(direction)
    # orthonormal basis of v^⊥: the last n - 1 columns of the Householder reflector mapping e_0 to ±v
    e0 = jnp.zeros((n,), M.dtype).at[0].set(1.0)
    s = jnp.where(v[0] >= 0, 1.0, -1.0)
    w = v + s * e0
    H = jnp.eye(n, dtype=M.dtype) - 2.0 * jnp.outer(w, w) / jnp.dot(w, w)
    B = H[:, 1:]
    mu_d = _linalg.eigvals(B.T @ M @ B)
    Mv = M @ v
    rayleigh = jnp.dot(v, Mv).astype(mu_d.dtype)
    mu = jnp.concatenate([mu_d, rayleigh[None]])
    order = jnp.argsort(-jnp.abs(mu))
    trivial = jnp.argmax(order == n - 1)
    return (mu[order], trivial.astype(jnp.int32), jnp.max(jnp.abs(mu_d)),
            jnp.linalg.norm(Mv - v))


class PeriodicOrbit(eqx.Module):
    """A periodic orbit (fields may carry leading batch axes).

    Attributes:
        parameter: the parameter value p (the speed V [m/s] for a model).
        period: T [s].
        states: segment start states X_i (segments, n), X_0 on the phase section.
        multipliers: Floquet multipliers, decreasing modulus (n,), the trivial one included.
        trivial_index: index of the trivial multiplier (the Rayleigh quotient of the
            monodromy along the orbit velocity f(X_0); see `floquet`).
        trivial_error: |M f − f|/|f| for f = f(X_0): how well the fixed-step flow resolves
            the trivial direction (0 for the exact flow; a resolution check — the
            non-trivial multipliers come from the deflated monodromy and converge faster).
        max_multiplier: largest modulus of the non-trivial multipliers (< 1: stable).
        amplitudes: half the peak-to-peak value of every state over the orbit (n,) [state units].
        peak: max |x_k − x_eq,k| of every state over the orbit (n,), about the reference
            state given (the equilibrium) [state units].
        residual: max-norm of the shooting residual.
        iterations: Newton iterations.
        status: `ORBIT_STATUS` code (0 converged).
        state_names: the field's state names (static).
        phase_index: the state k of the phase condition X_0[k] = c (static; −1 unknown).
    """

    parameter: Float[Array, ""]
    period: Float[Array, ""]
    states: Float[Array, "m n"]
    multipliers: Complex[Array, " n"]
    trivial_index: Int[Array, ""]
    trivial_error: Float[Array, ""]
    max_multiplier: Float[Array, ""]
    amplitudes: Float[Array, " n"]
    peak: Float[Array, " n"]
    residual: Float[Array, ""]
    iterations: Int[Array, ""]
    status: Int[Array, ""]
    state_names: tuple[str, ...] = eqx.field(static=True, default=())
    phase_index: int = eqx.field(static=True, default=-1)

    @property
    def x0(self) -> Float[Array, " n"]:
        return self.states[..., 0, :]

    @property
    def frequency(self) -> Float[Array, ""]:
        """1/T [Hz]."""
        return 1.0 / self.period

    @property
    def stable(self) -> Bool[Array, ""]:
        """Orbitally stable: converged and every non-trivial multiplier inside the unit circle."""
        return (self.status == ORBIT_CONVERGED) & (self.max_multiplier < 1.0)

    @property
    def converged(self) -> Bool[Array, ""]:
        return self.status == ORBIT_CONVERGED

    def amplitude(self, name: str) -> Float[Array, ""]:
        """Half peak-to-peak of the named state (e.g. ``"wheelset0.y"`` [m])."""
        return self.amplitudes[..., self.state_names.index(name)]

    def __repr__(self) -> str:
        try:
            s = int(np.asarray(self.status))
            return (f"PeriodicOrbit(parameter={float(self.parameter):.6g}, period={float(self.period):.6g} s, "
                    f"max |mu| = {float(self.max_multiplier):.4f} ({'stable' if s == 0 and float(self.max_multiplier) < 1 else 'unstable'}), "
                    f"status={s} '{ORBIT_STATUS.get(s, '?')}')")
        except TypeError:
            return f"PeriodicOrbit(batch shape {np.shape(self.period)})"


def guess_from_trajectory(ts, xs, state_index: int, *, tail: float | None = None) -> tuple[np.ndarray, float]:
    """(x0, T) from a simulated record that has settled on a cycle: T from the last
    upward crossings of the mean of state ``state_index``, x0 the state at the last one
    (NumPy; eager).  ``ts`` (n_t,), ``xs`` (n_t, n); ``tail`` [s] limits the record."""
    ts = np.asarray(ts, dtype=float)
    xs = np.asarray(xs, dtype=float)
    if tail is not None:
        keep = ts >= ts[-1] - tail
        ts, xs = ts[keep], xs[keep]
    y = xs[:, state_index] - np.mean(xs[:, state_index])
    up = np.nonzero((y[:-1] < 0) & (y[1:] >= 0))[0]
    if up.size < 3:
        raise ValueError("guess_from_trajectory: fewer than 3 upward crossings in the record; simulate longer "
                         "or check that the motion is periodic")
    # linear interpolation of the crossing times
    tc = ts[up] - y[up] * (ts[up + 1] - ts[up]) / (y[up + 1] - y[up])
    T = float(np.mean(np.diff(tc[-3:])))
    i = up[-2]
    w = -y[i] / (y[i + 1] - y[i])
    x0 = (1 - w) * xs[i] + w * xs[i + 1]
    return x0, T


def _solve_orbit(field, p, u0, x_ref, *, n, segments, steps, phase_index, phase_value, rtol, atol, max_steps,
                 trivial_amplitude):
    sel = (jnp.arange(n) == phase_index).astype(u0.dtype)
    H = lambda u: cycle_residual_and_amplitudes(field, u, p, n=n, segments=segments, steps=steps,
                                                phase_selector=sel, phase_value=phase_value)
    res = newton(H, u0, rtol=rtol, atol=atol, max_steps=max_steps, has_aux=True)
    return orbit_from_solution(field, p, res.u, res.jacobian, res.residual, res.iterations, res.status, x_ref,
                               n=n, segments=segments, steps=steps, trivial_amplitude=trivial_amplitude,
                               phase_index=phase_index)


def orbit_from_solution(field, p, u, J, residual, iterations, newton_status, x_ref, *, n, segments, steps,
                        trivial_amplitude, phase_index: int = -1) -> PeriodicOrbit:
    """Assemble a `PeriodicOrbit` from converged shooting unknowns and their Jacobian."""
    X = u[:-1].reshape(segments, n)
    T = u[-1]
    mu, trivial, mmax, resolution = floquet(monodromy(J, n, segments), field(X[0], p))
    traj = orbit_trajectory(field, X[0], T, p, steps=steps * segments)
    mx, mn = peak_values(traj)
    amps = 0.5 * (mx - mn)
    peak = jnp.maximum(jnp.abs(mx - x_ref), jnp.abs(mn - x_ref))
    finite = jnp.all(jnp.isfinite(u)) & jnp.isfinite(residual) & jnp.all(jnp.isfinite(amps)) & (T > 0)
    trivial_orbit = jnp.max(amps) < trivial_amplitude
    status = jnp.where(~finite | (newton_status == NEWTON_NONFINITE), ORBIT_NONFINITE,
                       jnp.where(newton_status != NEWTON_CONVERGED, ORBIT_NOT_CONVERGED,
                                 jnp.where(trivial_orbit, ORBIT_TRIVIAL, ORBIT_CONVERGED))).astype(jnp.int32)
    return PeriodicOrbit(parameter=jnp.asarray(p), period=T, states=X, multipliers=mu, trivial_index=trivial,
                         trivial_error=resolution, max_multiplier=mmax, amplitudes=amps, peak=peak,
                         residual=residual, iterations=iterations, status=status,
                         state_names=tuple(field.state_names), phase_index=phase_index)


def default_phase_index(field: Field, x0, p) -> int:
    """The state that moves fastest at x0 (largest |f_k(x0, p)|): the section x_k = x0[k]
    through the guess is then crossed transversally (eager)."""
    return int(np.argmax(np.abs(np.asarray(field(jnp.asarray(x0), jnp.asarray(p))))))


def periodic_orbit(system, parameter, guess, *, segments: int = 1, steps: int = 256, phase_index: int | str | None = None,
                   phase_value=None, x_ref=None, track=None, rtol: float = 1e-10, atol: float = 1e-13, max_steps: int = 16,
                   trivial_amplitude: float = 1e-9) -> PeriodicOrbit:
    """A periodic orbit of ``system`` at parameter ``parameter`` by single or multiple shooting.

    Args:
        system: a jaxrail model (the parameter is then the forward speed V [m/s] on
            ``track``, default ideal straight track) or a `Field`.
        parameter: the parameter value p (speed [m/s] for a model).
        guess: ``(x0, T)``: a state on (or near) the orbit (n,) and the period T [s], e.g.
            from `guess_from_trajectory` of a `jaxrail.simulate` run; or a `PeriodicOrbit`.
        segments: m, the number of shooting segments (1: single shooting).
        steps: fixed Tsit5 steps per segment.
        phase_index: state (index or name) of the Poincaré section X_0[k] = c; default:
            the state that moves fastest at the guess.
        phase_value: c; default the guess's own value x0[k] (the section through the guess).
        x_ref: reference state of `PeriodicOrbit.peak` (default the field's equilibrium
            guess, i.e. the centred vehicle).
        rtol, atol, max_steps: Newton settings.
        trivial_amplitude: an orbit whose largest half peak-to-peak is below this is
            reported as `ORBIT_TRIVIAL` (Newton fell onto the equilibrium).

    Returns:
        `PeriodicOrbit` with a status (never raises inside jit; vmap over guesses or
        parameters with `jax.vmap` of a closure).
    """
    field = as_field(system, track=track)
    p = jnp.asarray(parameter, dtype=jnp.result_type(float))
    if isinstance(guess, PeriodicOrbit):
        x0, T = guess.x0, guess.period
    else:
        x0, T = guess
    x0 = jnp.asarray(x0, dtype=p.dtype)
    T = jnp.asarray(T, dtype=p.dtype)
    n = x0.shape[0]
    if x_ref is None:
        x_ref = field.equilibrium_guess(p)
    x_ref = jnp.asarray(x_ref, dtype=p.dtype)
    if isinstance(phase_index, str):
        phase_index = list(field.state_names).index(phase_index)
    if phase_index is None:
        phase_index = default_phase_index(field, x0, p)
    phase_value = x0[int(phase_index)] if phase_value is None else jnp.asarray(phase_value, dtype=p.dtype)
    if segments < 1 or steps < 4:
        raise ValueError(f"periodic_orbit: segments must be >= 1 and steps >= 4, got {segments}, {steps}")
    X = _initial_segments(field, x0, T, p, segments=segments, steps=steps)
    u0 = jnp.concatenate([X.reshape(-1), T[None]])
    return _solve_orbit_jit(field, p, u0, x_ref, phase_value, n=n, segments=segments, steps=steps,
                            phase_index=int(phase_index), rtol=rtol, atol=atol, max_steps=max_steps,
                            trivial_amplitude=trivial_amplitude)


def _initial_segments(field, x0, T, p, *, segments, steps):
    """Segment start states along the guessed trajectory (x0 itself for single shooting)."""
    if segments == 1:
        return x0[None]
    k = max(1, steps // 8)
    traj = orbit_trajectory(field, x0, T, p, steps=segments * k)
    return jnp.concatenate([x0[None], traj[k - 1::k][:segments - 1]], axis=0)


@eqx.filter_jit
def _solve_orbit_jit(field, p, u0, x_ref, phase_value, *, n, segments, steps, phase_index, rtol, atol, max_steps,
                     trivial_amplitude):
    return _solve_orbit(field, p, u0, x_ref, n=n, segments=segments, steps=steps, phase_index=phase_index,
                        phase_value=phase_value, rtol=rtol, atol=atol, max_steps=max_steps,
                        trivial_amplitude=trivial_amplitude)
