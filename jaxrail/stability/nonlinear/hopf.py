"""Hopf points and their type: the first Lyapunov coefficient by nested forward-mode derivatives.

At a Hopf point (x*, p*) the Jacobian A = ∂f/∂x has a pair ±iω.  With A q = iω q,
Aᵀ p̄ = −iω p̄ (i.e. pᴴ A = iω pᴴ), pᴴ q = 1 and the multilinear forms
B(u, v) = D²f(x*)[u, v], C(u, v, w) = D³f(x*)[u, v, w], the first Lyapunov coefficient is
(Kuznetsov, *Elements of Applied Bifurcation Theory*, 3rd ed., 2004, eq. 3.20):

    l₁ = 1/(2ω) Re[ pᴴC(q, q, q̄) − 2 pᴴB(q, A⁻¹B(q, q̄)) + pᴴB(q̄, (2iωI − A)⁻¹B(q, q)) ]

l₁ < 0: supercritical (a stable cycle is born on the unstable side of the Hopf point);
l₁ > 0: subcritical (an unstable cycle exists on the stable side; the hunting branch turns
back at a fold of cycles — the nonlinear critical speed lies below the linear one).
B and C are evaluated exactly by nested `jax.jvp` along real directions; complex
arguments are expanded by multilinearity (q = a + ib):

    B(q, q̄) = B(a,a) + B(b,b),   B(q, q) = B(a,a) − B(b,b) + 2i B(a,b),
    C(q, q, q̄) = C(a,a,a) + C(a,b,b) + i [C(a,a,b) + C(b,b,b)].
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Complex, Float

from jaxrail import _linalg
from jaxrail.stability.nonlinear.field import Field, as_field

__all__ = ["HopfPoint", "hopf_point", "first_lyapunov_coefficient", "hopf_cycle_guess"]


def _d1(f, x, u):
    return jax.jvp(f, (x,), (u,))[1]


def _d2(f, x, u, v):
    return jax.jvp(lambda y: _d1(f, y, u), (x,), (v,))[1]


def _d3(f, x, u, v, w):
    return jax.jvp(lambda y: _d2(f, y, u, v), (x,), (w,))[1]


def _B(f, x, u: complex, v: complex):
    """B(u, v) for complex u, v by bilinearity over real and imaginary parts."""
    ur, ui, vr, vi = jnp.real(u), jnp.imag(u), jnp.real(v), jnp.imag(v)
    rr = _d2(f, x, ur, vr)
    ii = _d2(f, x, ui, vi)
    ri = _d2(f, x, ur, vi)
    ir = _d2(f, x, ui, vr)
    return (rr - ii) + 1j * (ri + ir)


def first_lyapunov_coefficient(system, parameter, x_eq, q: Complex[Array, " n"] | None = None, omega=None, *,
                               track=None) -> Float[Array, ""]:
    """First Lyapunov coefficient l₁ at the Hopf point (x_eq, parameter) (module docstring).

    Args:
        system: a jaxrail model (parameter = speed [m/s]) or a `Field`.
        parameter: the Hopf parameter value p*.
        x_eq: the equilibrium state there (n,).
        q, omega: the critical right eigenvector and ω > 0 [rad/s]; default: the
            eigenvalue of A with the largest real part and positive imaginary part.

    Returns:
        l₁ (< 0 supercritical, > 0 subcritical), in the units of the state scaled so that
        pᴴq = 1 with |q| = 1; its sign is invariant.  jit- and vmap-safe.
    """
    field = as_field(system, track=track)
    p = jnp.asarray(parameter, dtype=jnp.result_type(float))
    x = jnp.asarray(x_eq, dtype=p.dtype)
    f = lambda y: field(y, p)
    A = jax.jacfwd(f)(x)
    lam, V = _linalg.eig(A)
    if q is None:
        score = jnp.where(jnp.imag(lam) > 0, jnp.real(lam), -jnp.inf)
        k = jnp.argmax(score)
        q = V[:, k]
        omega = jnp.imag(lam[k])
    q = jnp.asarray(q)
    q = q / jnp.linalg.norm(q)
    omega = jnp.asarray(omega, dtype=p.dtype)
    n = x.shape[0]
    lamT, W = _linalg.eig(A.T)
    kT = jnp.argmin(jnp.abs(lamT + 1j * omega))
    pv = W[:, kT]                                    # A^T p = -i omega p (Kuznetsov's p)
    pv = pv / jnp.conj(jnp.vdot(pv, q))              # <p, q> = p^H q = 1
    a, b = jnp.real(q), jnp.imag(q)
    C = (_d3(f, x, a, a, a) + _d3(f, x, a, b, b)) + 1j * (_d3(f, x, a, a, b) + _d3(f, x, b, b, b))
    Bqqb = _d2(f, x, a, a) + _d2(f, x, b, b)
    Bqq = (_d2(f, x, a, a) - _d2(f, x, b, b)) + 2j * _d2(f, x, a, b)
    h11 = jnp.linalg.solve(A, Bqqb)                                   # real
    h20 = jnp.linalg.solve(2j * omega * jnp.eye(n) - A.astype(Bqq.dtype), Bqq)
    term = (jnp.vdot(pv, C) - 2 * jnp.vdot(pv, _B(f, x, q, h11.astype(q.dtype)))
            + jnp.vdot(pv, _B(f, x, jnp.conj(q), h20)))
    return jnp.real(term) / (2 * omega)


class HopfPoint(eqx.Module):
    """A Hopf point of a `Field` (from `hopf_point`).

    Attributes:
        parameter: p* (speed [m/s] for a model).
        frequency: ω/(2π) [Hz].
        omega: ω [rad/s].
        x_eq: the equilibrium (n,).
        mode: the critical right eigenvector q (n,), |q| = 1.
        lyapunov: first Lyapunov coefficient l₁ (< 0 supercritical, > 0 subcritical).
        converged: the real part of the critical eigenvalue is 0 within 1e-10·|λ|.
    """

    parameter: Float[Array, ""]
    frequency: Float[Array, ""]
    omega: Float[Array, ""]
    x_eq: Float[Array, " n"]
    mode: Complex[Array, " n"]
    lyapunov: Float[Array, ""]
    converged: Array

    @property
    def subcritical(self):
        return self.lyapunov > 0

    def __repr__(self) -> str:
        try:
            kind = "subcritical" if float(self.lyapunov) > 0 else "supercritical"
            return (f"HopfPoint(parameter={float(self.parameter):.8g}, frequency={float(self.frequency):.6g} Hz, "
                    f"l1={float(self.lyapunov):.4g} ({kind}), converged={bool(self.converged)})")
        except TypeError:
            return f"HopfPoint(batch shape {np.shape(self.parameter)})"


def _critical_eigen(field, x, p):
    A = jax.jacfwd(lambda y: field(y, p))(x)
    lam, V = _linalg.eig(A)
    score = jnp.where(jnp.imag(lam) > 1e-9 * jnp.maximum(jnp.abs(lam), 1.0), jnp.real(lam), -jnp.inf)
    k = jnp.argmax(score)
    return lam[k], V[:, k]


def critical_real_part(field: Field, x, p) -> Float[Array, ""]:
    """max Re λ over the complex eigenvalues (Im λ > 0) of ∂f/∂x at (x, p)."""
    return jnp.real(_critical_eigen(field, x, p)[0])


def hopf_point(system, bracket, *, x_eq=None, track=None, tol: float = 1e-13, iterations: int = 60) -> HopfPoint:
    """The Hopf point of the equilibrium ``x_eq`` in ``bracket`` = (p_lo, p_hi): where the
    critical complex pair's real part changes sign (Illinois regula falsi on max Re λ over
    the complex eigenvalues).  ``x_eq`` (default the field's equilibrium guess at p_lo) is
    held fixed — exact for a symmetric vehicle on straight track and for normal forms.
    For vehicles `jaxrail.stability.critical_speed` is the tested linear path; this is
    the generic one for any `Field`.  jit- and vmap-safe; ``converged`` is False when the
    real part does not change sign in the bracket (the point is then NaN)."""
    field = as_field(system, track=track)
    dtype = jnp.result_type(float)
    lo, hi = jnp.asarray(bracket[0], dtype), jnp.asarray(bracket[1], dtype)
    x = field.equilibrium_guess(lo) if x_eq is None else jnp.asarray(x_eq, dtype)
    return _hopf_point(field, x, lo, hi, tol=tol, iterations=iterations)


@eqx.filter_jit
def _hopf_point(field, x, lo, hi, *, tol, iterations):
    g = lambda p: critical_real_part(field, x, p)
    flo, fhi = g(lo), g(hi)
    sign_change = (flo < 0) & (fhi > 0) | (flo > 0) & (fhi < 0)

    def body(i, c):
        a, fa, b, fb, side, done = c
        m = (a * fb - b * fa) / (fb - fa)
        m = jnp.where(jnp.isfinite(m), m, 0.5 * (a + b))
        fm = g(m)
        same = (fm < 0) == (fa < 0)
        a2 = jnp.where(same, m, a)
        fa2 = jnp.where(same, fm, jnp.where(side == 1, 0.5 * fa, fa))
        b2 = jnp.where(same, b, m)
        fb2 = jnp.where(same, jnp.where(side == -1, 0.5 * fb, fb), fm)
        side2 = jnp.where(same, -1, 1)
        keep = lambda old, new: jnp.where(done, old, new)
        done2 = done | (jnp.abs(fm) < tol) | (jnp.abs(b2 - a2) < tol * jnp.maximum(1.0, jnp.abs(m)))
        return keep(a, a2), keep(fa, fa2), keep(b, b2), keep(fb, fb2), keep(side, side2), done2

    a, fa, b, fb, _, _ = jax.lax.fori_loop(0, iterations, body, (lo, flo, hi, fhi, jnp.zeros((), jnp.int32),
                                                                ~sign_change))
    p = jnp.where(jnp.abs(fa) < jnp.abs(fb), a, b)
    lam, q = _critical_eigen(field, x, p)
    l1 = first_lyapunov_coefficient(field, p, x, q, jnp.imag(lam))
    ok = sign_change & (jnp.abs(jnp.real(lam)) <= 1e-8 * jnp.maximum(jnp.abs(lam), 1.0))
    nan = jnp.asarray(jnp.nan, p.dtype)
    return HopfPoint(parameter=jnp.where(ok, p, nan), frequency=jnp.imag(lam) / (2 * jnp.pi), omega=jnp.imag(lam),
                     x_eq=x, mode=q / jnp.linalg.norm(q), lyapunov=l1, converged=ok)


def hopf_cycle_guess(x_eq, mode, omega, phase_index: int, amplitude, positions=None):
    """(x0, T, direction) of the small cycle x(t) ≈ x_eq + ε Re(q e^{iωt}) at the Hopf point.

    q is rotated so that component ``phase_index`` is purely imaginary (the cycle crosses
    the section x_k = x_eq,k at t = 0) and scaled so that the largest |q_k| over the
    ``positions`` (default the first half of the states) is 1: ε
    (``amplitude``) is then the largest position excursion.  ``direction`` = Re q,
    the initial amplitude direction of the branch."""
    q = jnp.asarray(mode)
    qk = q[phase_index]
    q = q * (1j * jnp.conj(qk) / jnp.maximum(jnp.abs(qk), 1e-300))
    n = q.shape[0]
    pos = np.arange(max(1, n // 2)) if positions is None else np.asarray(positions)
    q = q / jnp.max(jnp.abs(q[pos]))                  # the positions (a model's rates are ω times larger)
    x0 = jnp.asarray(x_eq) + amplitude * jnp.real(q)
    return x0, 2 * jnp.pi / omega, jnp.real(q)
