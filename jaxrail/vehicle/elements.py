"""Force-element laws (pure functions of deflections and velocities), all smooth.

Sign convention: ``d`` is the deflection of an element (body A point minus body B point,
or a damper's elongation), ``v`` its rate; the returned force is the element force
``f(d, v)`` such that body A receives ``-f`` and body B ``+f`` (a restoring spring has
f = k d).  Potentials ``V(d)`` satisfy dV/dd = f for the elastic parts, so the energy
balance of the model can be checked exactly.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxrail._smooth import softplus

__all__ = [
    "rotation_matrix", "smooth_clip", "bilinear_damper_force", "bilinear_damper_velocity",
    "dead_band", "dead_band_potential", "progressive_stop_force", "progressive_stop_potential",
]


def rotation_matrix(phi: ArrayLike, theta: ArrayLike, psi: ArrayLike) -> Array:
    """R = Rz(psi) Ry(theta) Rx(phi): body -> track frame (roll phi about x, pitch theta about
    y, yaw psi about z; right-handed, radians)."""
    cf, sf = jnp.cos(phi), jnp.sin(phi)
    ct, st = jnp.cos(theta), jnp.sin(theta)
    cp, sp = jnp.cos(psi), jnp.sin(psi)
    return jnp.stack([
        jnp.stack([cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf]),
        jnp.stack([sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf]),
        jnp.stack([-st, ct * sf, ct * cf]),
    ])


def rotation_hessian() -> np.ndarray:
    """Second derivatives of `rotation_matrix` at zero angles, a NumPy constant (3, 3, 3, 3):
    ``T[k, j, a, b] = d^2 R_kj / (d w_a d w_b)`` with w = (phi, theta, psi).

    With R = Rz(psi) Ry(theta) Rx(phi) = exp(psi S_z) exp(theta S_y) exp(phi S_x) and the
    generators S_a (R_a(w) = exp(w S_a)): d^2R/dw_a^2 = S_a^2 and, for a != b, the product of
    the two generators in the order of the factors, S_max(a,b) S_min(a,b).  The small-angle
    kinematics use it for the geometric stiffness of the preloads (docs/model.md §3a)."""
    S = np.zeros((3, 3, 3))
    S[0, 2, 1], S[0, 1, 2] = 1.0, -1.0          # S_x: rotation about x
    S[1, 0, 2], S[1, 2, 0] = 1.0, -1.0          # S_y
    S[2, 1, 0], S[2, 0, 1] = 1.0, -1.0          # S_z
    T = np.zeros((3, 3, 3, 3))
    for a in range(3):
        for b in range(3):
            T[:, :, a, b] = S[max(a, b)] @ S[min(a, b)]
    return T


def smooth_clip(x: ArrayLike, limit: ArrayLike, eps: ArrayLike) -> Array:
    """x clipped to [-limit, limit] with softplus corners of width ``eps`` (C-infinity, odd)."""
    x = jnp.asarray(x)
    return x - softplus(x - limit, eps) + softplus(-x - limit, eps)


def bilinear_damper_force(v: ArrayLike, c1: ArrayLike, c2: ArrayLike, v_unload: ArrayLike,
                          eps_v: ArrayLike) -> Array:
    """Damper force [N] at velocity v [m/s]: slope c1 up to |v| = v_unload, c2 beyond.

    F(v) = c2 v + (c1 - c2) clip(v, ±v_unload), the clip smoothed over ``eps_v`` [m/s]."""
    return c2 * v + (c1 - c2) * smooth_clip(v, v_unload, eps_v)


def bilinear_damper_velocity(force: ArrayLike, c1: ArrayLike, c2: ArrayLike, v_unload: ArrayLike,
                             eps_v: ArrayLike) -> Array:
    """Inverse of the bilinear law: dashpot velocity [m/s] carrying ``force`` [N].

    v(F) = F/c2 + (1/c1 - 1/c2) clip(F, ±c1 v_unload), the clip smoothed over
    min(c1, c2) eps_v [N] (so the leak of the corner is at most ~eps_v in velocity); strictly
    increasing for c1, c2 > 0 (the Maxwell damper's series spring carries F)."""
    f_u = c1 * v_unload
    return force / c2 + (1.0 / c1 - 1.0 / c2) * smooth_clip(force, f_u, jnp.minimum(c1, c2) * eps_v)


def dead_band(d: ArrayLike, clearance: ArrayLike, eps: ArrayLike) -> Array:
    """Smoothed dead band: 0 inside |d| < clearance, d -+ clearance outside (odd, C-infinity)."""
    d = jnp.asarray(d)
    return softplus(d - clearance, eps) - softplus(-d - clearance, eps)


def _softplus_integral(x: Array, eps: ArrayLike) -> Array:
    # ∫_{-inf}^{x} eps log(1 + e^{u/eps}) du = -eps^2 Li2(-e^{x/eps}).  Closed form used:
    # for x >= 0: x^2/2 + eps^2 pi^2/6 + eps^2 Li2(-e^{-x/eps});  Li2(-z) for 0 < z <= 1 by series
    # would be costly; the potentials only feed energy checks, so the 6-term series is used:
    # measured |dV/dd - dead_band| <= 1.5e-5 m at the knee for eps = 0.2 mm (exact far from it).
    z = jnp.exp(-jnp.abs(x) / eps)
    li2 = -z + z ** 2 / 4 - z ** 3 / 9 + z ** 4 / 16 - z ** 5 / 25 + z ** 6 / 36
    pos = 0.5 * x ** 2 + eps ** 2 * (jnp.pi ** 2 / 6) + eps ** 2 * li2
    neg = -eps ** 2 * li2
    return jnp.where(x >= 0, pos, neg)


def dead_band_potential(d: ArrayLike, clearance: ArrayLike, eps: ArrayLike) -> Array:
    """V(d) with dV/dd = dead_band(d, ...), V(0) = 0 up to O(eps^2 e^{-clearance/eps})."""
    d = jnp.asarray(d)
    v = _softplus_integral(d - clearance, eps) + _softplus_integral(-d - clearance, eps)
    v0 = 2 * _softplus_integral(-clearance + 0.0 * d, eps)
    return v - v0


def progressive_stop_force(d: ArrayLike, clearance: ArrayLike, deflections: Array, forces: Array,
                           eps: ArrayLike) -> Array:
    """Bump-stop force [N]: zero within the clearance, then the table F(δ) (δ beyond the
    clearance), as a sum of smoothed ramps so it is C-infinity and odd in d.

    The piecewise-linear table with slopes k_i on [δ_i, δ_{i+1}] is written
    F(δ) = Σ_i (k_i - k_{i-1}) ramp(δ - δ_i) with ramp(u) = softplus(u, eps) (k_{-1} = 0)."""
    slopes = jnp.diff(forces) / jnp.diff(deflections)
    dk = jnp.diff(slopes, prepend=0.0)
    knots = clearance + deflections[:-1]
    d = jnp.asarray(d)
    pos = jnp.sum(dk * softplus(d[..., None] - knots, eps), axis=-1)
    neg = jnp.sum(dk * softplus(-d[..., None] - knots, eps), axis=-1)
    return pos - neg


def progressive_stop_potential(d: ArrayLike, clearance: ArrayLike, deflections: Array, forces: Array,
                               eps: ArrayLike) -> Array:
    """Potential of `progressive_stop_force` (dV/dd = F)."""
    slopes = jnp.diff(forces) / jnp.diff(deflections)
    dk = jnp.diff(slopes, prepend=0.0)
    knots = clearance + deflections[:-1]
    d = jnp.asarray(d)
    pos = jnp.sum(dk * _softplus_integral(d[..., None] - knots, eps), axis=-1)
    neg = jnp.sum(dk * _softplus_integral(-d[..., None] - knots, eps), axis=-1)
    base = jnp.sum(dk * 2 * _softplus_integral(-knots, eps), axis=-1)
    return pos + neg - base
