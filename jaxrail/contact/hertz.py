"""Hertz normal contact of wheel and rail: contact ellipse, approach, peak pressure.

Everything here is a pure, ``jit``/``vmap``/``grad``-safe JAX function of
unbatched inputs; SI units (m, N, Pa).

Geometry and sign conventions
-----------------------------
The contact is described by four principal curvatures [1/m], **positive for a
convex surface** (centre of curvature inside the body, like a ball):

* ``1 / wheel_radius``      wheel, rolling (longitudinal, x) direction;
* ``wheel_curvature``       wheel transverse profile curvature at the contact
  (y-z plane).  With the `Profile` convention (wheel ``z`` positive up, the
  wheel body above its surface) it is ``z''/(1 + z'^2)^{3/2}``: a new conical
  tread gives ~0, the concave flange root a negative value;
* ``rail_curvature``        rail head transverse curvature (rail body below its
  surface: ``-z''/(1 + z'^2)^{3/2}``), 1/0.3 m^-1 on a UIC60 crown;
* ``rail_longitudinal_curvature``  0 for a straight rail (1/R for a roller rig).

Relative curvatures (REFERENCES.md §3.2, principal axes assumed aligned)::

    A = (1/R_w + kappa_rx) / 2        (rolling direction x)
    B = (kappa_wy + kappa_ry) / 2     (lateral direction y)

The semi-axis ``a`` is always the one along the rolling direction x, ``b`` the
lateral one (so ``a > b`` when A < B, the usual tread contact, and ``a < b``
in the flange root).  Both ``A > 0`` and ``B > 0`` are required (a contact with
A + B <= 0 is conformal or receding, outside Hertz theory).

Exact solution (REFERENCES.md §3.2): with the ellipse ratio k' = b_s/a_l
(short over long semi-axis), e^2 = 1 - k'^2 solves::

    B_/((1 - e^2) D) = rho = max(A, B)/min(A, B)

with the Jahnke-Emde integrals B_ = (E - k'^2 K)/e^2, D = (K - E)/e^2, then::

    m = [2 E / (pi k'^2)]^(1/3),   n = m k',
    c0 = [3 N (1 - nu^2) / (2 E_mod (A + B))]^(1/3),
    a_long = m c0,  b_short = n c0,
    delta = 3 N (1 - nu^2) K / (pi E_mod a_long),   p0 = 3 N / (2 pi a b).

K, E, B_, C_, D come from the arithmetic-geometric mean in a form free of the
0/0 cancellation at e -> 0 (`elliptic_integrals`); e^2 is found by Newton in
log k' from the fast approximation, and the last Newton step is taken on a
``stop_gradient`` iterate so that derivatives follow the implicit-function
theorem exactly.

Fast approximation (``method="fast"``): ln(a/c0) and ln(b/c0) are a single
smooth (C-infinity) fitted function of t = ln(B/A) (degree-17 polynomial in
s = t / sqrt(t^2 + 49), times t), and the approach factor G8 likewise; fitted
to the exact solution on |t| <= 11.7 (rho <= 1.2e5, theta >= 0.33 deg).  Its
measured error against the exact method is documented in docs/hertz.md
(max 3.5e-6 relative on the semi-axes, 5.9e-6 on the approach).

Limits (documented, smooth): curvature ratios beyond ``RATIO_MAX`` = 1e5
(theta < 0.36 deg, near-conformal or near-flat contacts) are clamped by a
smooth floor on the smaller curvature sum and flagged ``valid = False``; so is
a contact whose semi-axis exceeds ``SIZE_MAX`` = 0.5 times the smallest radius
of curvature in its direction (near-conformal: the half-space assumption fails);
negative normal loads (lift-off inside traced code) are replaced by a softplus
of width ``load_eps`` so the ellipse shrinks to ~0 with finite derivatives.
With concrete inputs, negative loads, non-positive radii and non-positive
curvature sums raise ``ValueError`` naming the field.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxrail._smooth import smooth_max, softplus

__all__ = [
    "STEEL_E",
    "STEEL_NU",
    "STEEL_G",
    "RATIO_MAX",
    "EllipticIntegrals",
    "elliptic_integrals",
    "HertzCoefficients",
    "hertz_coefficients",
    "HertzContact",
    "hertz_ellipse",
]

STEEL_E = 2.1e11
"""Default Young's modulus of wheel and rail steel [Pa]."""
STEEL_NU = 0.3
"""Default Poisson's ratio of wheel and rail steel."""
STEEL_G = STEEL_E / (2.0 * (1.0 + STEEL_NU))
"""Default shear modulus G = E / (2 (1 + nu)) [Pa] (8.077e10)."""

RATIO_MAX = 1.0e5
"""Largest curvature ratio max(A,B)/min(A,B) treated (theta >= 0.362 deg)."""

_AGM_ITERATIONS = 10  # quadratic convergence: enough for k' >= 1e-30 in float64
_NEWTON_ITERATIONS = 3  # from the fast initial guess (rel. error ~3e-6)

# Fitted coefficients of the fast approximation (highest power first), see
# docs/hertz.md: ln(alpha) = t * P(s), ln(G8) = t^2 * Q(s), s = t/sqrt(t^2 + c^2).
_FAST_C = 7.0
_FAST_T_MAX = math.log(1.2e5)
_ALPHA_COEFFS = (
    0.9787285271844002, -0.059059712606523526, -3.9048870553818578, 0.08731011830237442,
    6.834963956639591, 0.014082651924809024, -6.985528111325052, -0.1490663903998245,
    4.7271012499624545, 0.17362021817331766, -2.330075574229199, -0.13329032378544375,
    0.9373404555986019, 0.07672009226358471, -0.36268818416452575, -0.07552959337674715,
    0.1943878673899281, 0.3333322281283581,
)
# even powers only (the approach is symmetric in A <-> B); Q(s) as a polynomial in s^2
_G8_COEFFS = (
    -0.10066396514523468, 0.4883136188421144, -0.9679289324046177, 1.0915936131887074,
    -0.7994494463723785, 0.4282023611138711, -0.18482317299886872, 0.0938120103150456,
    -0.05554237505285368,
)


#: largest semi-axis relative to the smallest radius of curvature in its direction for which
#: a contact is flagged ``valid`` (Hertz's half-space assumption; conformal contacts exceed it).
SIZE_MAX = 0.5


def _is_concrete(*xs) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in xs)


def _float_dtype(*xs):
    """Float dtype of the inputs; Python scalars are weakly typed (float32 inputs stay float32)."""
    return jnp.result_type(float, *xs)


def _horner(coeffs, x):
    acc = jnp.zeros_like(x) + coeffs[0]
    for c in coeffs[1:]:
        acc = acc * x + c
    return acc


# --------------------------------------------------------------------------- elliptic integrals
class EllipticIntegrals(NamedTuple):
    """Complete elliptic integrals of parameter m = k^2 (Jahnke-Emde notation).

    K, E: first and second kind; B = (E - (1-m) K)/m, C = (D - B)/m,
    D = (K - E)/m (finite at m = 0: B = D = pi/4, C = pi/16).
    """

    K: Array
    E: Array
    B: Array
    C: Array
    D: Array


def elliptic_integrals(m: ArrayLike) -> EllipticIntegrals:
    """K, E, B, C, D of parameter ``m`` in [0, 1) by the arithmetic-geometric mean.

    Uses a_{n+1} = (a_n + b_n)/2, b_{n+1} = sqrt(a_n b_n), c_{n+1} = c_n^2/(4 a_{n+1})
    (a_0 = 1, b_0 = sqrt(1-m), c_0^2 = m), K = pi/(2 a_N) and
    (K - E)/m = K * sum_n 2^(n-1) c_n^2/m, accumulated through c_n^2/m so that no
    difference of nearly equal numbers is formed (accurate to ~1 ulp-level
    relative error for all m, including m -> 0).  Ten iterations, fixed;
    differentiable (m is clipped to [0, 1 - 1e-15])."""
    m = jnp.asarray(m)
    m = m.astype(_float_dtype(m))
    one = jnp.ones_like(m)
    m = jnp.clip(m, 0.0, 1.0 - jnp.finfo(m.dtype).eps)
    a0 = 0.5 * (1.0 + jnp.sqrt(1.0 - m))
    b0 = jnp.sqrt(jnp.sqrt(1.0 - m))
    # first step (n = 0 -> 1): c_1^2/m = m/(16 a_1^2), c_1^2/m^2 = 1/(16 a_1^2)
    s1 = m / (16.0 * a0 * a0)
    r1 = 1.0 / (16.0 * a0 * a0)
    init = (a0, b0, s1, r1, 0.5 * one + s1, 2.0 * r1)

    def body(carry, weight):
        a, b, s, r, sigma, sigma_c = carry
        a_next = 0.5 * (a + b)
        b_next = jnp.sqrt(a * b)
        q = 1.0 / (16.0 * a_next * a_next)
        s_next = m * s * s * q  # c_{n+1}^2/m = m (c_n^2/m)^2 / (16 a_{n+1}^2)
        r_next = m * m * r * r * q  # c_{n+1}^2/m^2 = m^2 (c_n^2/m^2)^2 / (16 a_{n+1}^2)
        return (a_next, b_next, s_next, r_next, sigma + 0.5 * weight * s_next, sigma_c + weight * r_next), None

    weights = jnp.asarray(2.0 ** np.arange(2, _AGM_ITERATIONS + 1), dtype=m.dtype)
    (a, _, _, _, sigma, sigma_c), _ = jax.lax.scan(body, init, weights)
    K = (0.5 * jnp.pi) / a
    D = K * sigma
    E = K - m * D
    Bj = K - D
    C = K * sigma_c
    return EllipticIntegrals(K, E, Bj, C, D)


# --------------------------------------------------------------------------- Hertz coefficients
class HertzCoefficients(NamedTuple):
    """Hertz coefficients for a curvature ratio (long/short semi-axis convention).

    m, n: a_long = m c0, b_short = n c0 (m >= 1 >= n);
    g8: normal approach factor, delta = g8 * [(3 (1-nu^2)/(2 E))^2 (A+B)]^(1/3) N^(2/3);
    k_ratio: n/m = b_short/a_long."""

    m: Array
    n: Array
    g8: Array
    k_ratio: Array


def _fast_log_alpha(t):
    """ln(a_x/c0) as a smooth function of t = ln(B/A) (fast fit)."""
    s = t / jnp.sqrt(t * t + _FAST_C * _FAST_C)
    return t * _horner(_ALPHA_COEFFS, s)


def _fast_log_g8(t):
    s = t / jnp.sqrt(t * t + _FAST_C * _FAST_C)
    return t * t * _horner(_G8_COEFFS, s * s)


def _log_ratio_residual(u, log_rho):
    """ln f(k') - ln rho with u = ln k' <= 0, f = B_/(k'^2 D)."""
    m = -jnp.expm1(2.0 * u)
    ell = elliptic_integrals(m)
    return jnp.log(ell.B) - jnp.log(ell.D) - 2.0 * u - log_rho


def _newton_step(u, log_rho):
    r, dr = jax.jvp(lambda uu: _log_ratio_residual(uu, log_rho), (u,), (jnp.ones_like(u),))
    return u - r / dr


def _exact_log_kprime(x):
    """ln k' (<= 0) for x = ln rho >= 0: Newton from the fast fit; exact IFT gradient."""
    # initial guess: the fast fit inside its range, the asymptote
    # k'^2 ~ 1/(rho (ln(4/k') - 1)) beyond it
    xf = jnp.minimum(x, _FAST_T_MAX)
    u_fast = _fast_log_alpha(-xf) - _fast_log_alpha(xf)
    u_asym = -0.5 * x
    for _ in range(2):
        u_asym = -0.5 * (x + jnp.log(jnp.maximum(jnp.log(4.0) - u_asym - 1.0, 1e-3)))
    u = jnp.where(x <= _FAST_T_MAX, u_fast, u_asym)
    u = jax.lax.stop_gradient(u)
    xs = jax.lax.stop_gradient(x)
    u = jax.lax.fori_loop(0, _NEWTON_ITERATIONS, lambda _, uu: jnp.minimum(_newton_step(uu, xs), 0.0), u)
    u = jax.lax.stop_gradient(u)
    # one differentiable Newton step at the converged point: du/dx = -r_x / r_u
    return _newton_step(u, x)


@functools.partial(jax.jit, static_argnames="method")
def _coefficients_from_log_ratio(x, method):
    """(m, n, g8, k') for x = ln(max/min curvature) >= 0."""
    if method == "exact":
        u = _exact_log_kprime(x)
        m_ell = -jnp.expm1(2.0 * u)
        ell = elliptic_integrals(m_ell)
        kp = jnp.exp(u)
        mm = (2.0 * ell.E / (jnp.pi * kp * kp)) ** (1.0 / 3.0)
        nn = mm * kp
        g8 = 2.0 * ell.K / (jnp.pi * mm)
        return mm, nn, g8, kp
    if method == "fast":
        xc = jnp.minimum(x, _FAST_T_MAX)
        log_m = _fast_log_alpha(xc)
        log_n = _fast_log_alpha(-xc)
        mm, nn = jnp.exp(log_m), jnp.exp(log_n)
        return mm, nn, jnp.exp(_fast_log_g8(xc)), jnp.exp(log_n - log_m)
    raise ValueError(f"method must be 'exact' or 'fast', got {method!r}")


def hertz_coefficients(theta: ArrayLike, method: str = "exact") -> HertzCoefficients:
    """Hertz m, n (and approach factor g8) for the auxiliary angle ``theta`` [rad].

    cos(theta) = |B - A|/(A + B), 0 < theta <= pi/2 (REFERENCES.md §3.2 table:
    m(10 deg) = 6.6115, n(10 deg) = 0.3110, ..., m = n = 1 at 90 deg).

    Args:
        theta: auxiliary angle [rad]; values below ~0.36 deg are clamped to the
            ``RATIO_MAX`` curvature ratio.
        method: ``"exact"`` (elliptic integrals, Newton) or ``"fast"`` (fit).
    """
    theta = jnp.asarray(theta)
    theta = theta.astype(_float_dtype(theta))
    if _is_concrete(theta):
        th = np.asarray(theta)
        if np.any(~np.isfinite(th)) or np.any(th <= 0.0) or np.any(th > 0.5 * np.pi + 1e-12):
            raise ValueError("hertz_coefficients: theta must be in (0, pi/2] rad")
    c = jnp.clip(jnp.cos(theta), 0.0, 1.0)
    # rho = (1 + c)/(1 - c); x = ln rho computed stably
    x = jnp.log1p(c) - jnp.log1p(-jnp.minimum(c, 1.0 - 1.0 / RATIO_MAX))
    x = jnp.minimum(x, math.log(RATIO_MAX))
    mm, nn, g8, kp = _coefficients_from_log_ratio(x, method)
    return HertzCoefficients(mm, nn, g8, kp)


# --------------------------------------------------------------------------- contact ellipse
class HertzContact(NamedTuple):
    """Hertzian contact ellipse.

    Attributes:
        a: semi-axis along the rolling direction x [m].
        b: lateral semi-axis [m].
        approach: normal approach (sum of both bodies' deflection) delta [m].
        p0: maximum contact pressure 3N/(2 pi a b) [Pa].
        valid: bool, False where the inputs were outside the Hertz range
            (curvature ratio > RATIO_MAX, non-positive curvature sums, a semi-axis
            above SIZE_MAX times the smallest radius of curvature in its direction
            -- a near-conformal contact --, or a negative load); the other fields are
            then finite, clamped values.
    """

    a: Array
    b: Array
    approach: Array
    p0: Array
    valid: Array


def hertz_ellipse(
    normal_load: ArrayLike,
    *,
    wheel_radius: ArrayLike,
    wheel_curvature: ArrayLike = 0.0,
    rail_curvature: ArrayLike = 1.0 / 0.3,
    rail_longitudinal_curvature: ArrayLike = 0.0,
    E: ArrayLike = STEEL_E,
    nu: ArrayLike = STEEL_NU,
    method: str = "exact",
    load_eps: float = 1e-3,
) -> HertzContact:
    """Hertz contact ellipse of a wheel on a rail (same material for both bodies).

    Args:
        normal_load: normal contact force N >= 0 [N].
        wheel_radius: wheel rolling radius R_w > 0 [m].
        wheel_curvature: wheel transverse profile curvature at the contact [1/m],
            positive convex (see module docstring for the sign from a Profile).
        rail_curvature: rail transverse profile curvature [1/m], positive convex
            (default 1/0.3, the UIC60 crown radius).
        rail_longitudinal_curvature: [1/m], 0 for a straight rail.
        E: Young's modulus [Pa]; nu: Poisson's ratio (both bodies).
        method: ``"exact"`` (elliptic integrals) or ``"fast"`` (smooth fit,
            relative error <= 6e-6, see docs/hertz.md); static.
        load_eps: width [N] of the softplus that keeps traced negative loads
            (lift-off) finite; static.

    Returns:
        `HertzContact` (a along x, b lateral, approach, p0, valid).

    Raises:
        ValueError: with concrete inputs, naming the field: negative or
            non-finite ``normal_load``, ``wheel_radius`` <= 0, ``E`` <= 0,
            ``nu`` outside [0, 0.5), or a non-positive curvature sum
            (``wheel_curvature + rail_curvature`` <= 0: conformal/receding
            contact; or ``1/wheel_radius + rail_longitudinal_curvature`` <= 0).
    """
    if method not in ("exact", "fast"):
        raise ValueError(f"hertz_ellipse: method must be 'exact' or 'fast', got {method!r}")
    args = (normal_load, wheel_radius, wheel_curvature, rail_curvature, rail_longitudinal_curvature, E, nu)
    dtype = _float_dtype(*args)
    N, Rw, kwy, kry, krx, Em, nu = (jnp.asarray(v, dtype=dtype) for v in args)
    if _is_concrete(*args):
        _check_concrete(N, Rw, kwy, kry, krx, Em, nu)
    return _hertz_core(N, Rw, kwy, kry, krx, Em, nu, method=method, load_eps=float(load_eps))


@functools.partial(jax.jit, static_argnames=("method", "load_eps"))
def _hertz_core(N, Rw, kwy, kry, krx, Em, nu, *, method, load_eps):
    A = 0.5 * (1.0 / Rw + krx)
    B = 0.5 * (kwy + kry)
    # smooth floor on the smaller curvature sum: ratio <= ~RATIO_MAX
    scale = jnp.abs(A) + jnp.abs(B)
    floor = scale / RATIO_MAX
    A_eff = smooth_max(A, floor, 0.25 * floor)
    B_eff = smooth_max(B, floor, 0.25 * floor)
    t = jnp.clip(jnp.log(B_eff) - jnp.log(A_eff), -math.log(RATIO_MAX), math.log(RATIO_MAX))
    # |t| with derivative +1 at t = 0 (the A <= B branch); the swap below is C1
    # because m'(0) = -n'(0)
    x = t * jnp.where(t >= 0.0, 1.0, -1.0)
    mm, nn, g8, _ = _coefficients_from_log_ratio(x, method)
    alpha_x = jnp.where(t >= 0.0, mm, nn)  # A <= B: the long axis is along x
    alpha_y = jnp.where(t >= 0.0, nn, mm)

    N_eff = softplus(N, load_eps) + 1e-9 * load_eps  # > 0 even when the softplus underflows
    q = 1.5 * N_eff * (1.0 - nu * nu) / Em
    c0 = (q / (A_eff + B_eff)) ** (1.0 / 3.0)
    a = alpha_x * c0
    b = alpha_y * c0
    approach = g8 * q ** (2.0 / 3.0) * (A_eff + B_eff) ** (1.0 / 3.0)
    p0 = 1.5 * N_eff / (jnp.pi * a * b)
    ratio = jnp.maximum(A, B) / jnp.minimum(A, B)
    # half-space assumption: each semi-axis at most SIZE_MAX times the smallest radius of
    # curvature in its direction (a near-conformal contact has b of the order of the radii)
    k_y = jnp.maximum(jnp.abs(kwy), jnp.abs(kry))
    k_x = jnp.maximum(jnp.abs(1.0 / Rw), jnp.abs(krx))
    small = (b * k_y <= SIZE_MAX) & (a * k_x <= SIZE_MAX)
    valid = (A > 0) & (B > 0) & (ratio <= RATIO_MAX) & (N >= 0) & small
    return HertzContact(a, b, approach, p0, valid)


def _check_concrete(N, Rw, kwy, kry, krx, Em, nu):
    N, Rw, kwy, kry, krx, Em, nu = (np.asarray(v) for v in (N, Rw, kwy, kry, krx, Em, nu))
    for name, v in (("normal_load", N), ("wheel_radius", Rw), ("wheel_curvature", kwy),
                    ("rail_curvature", kry), ("rail_longitudinal_curvature", krx), ("E", Em), ("nu", nu)):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"hertz_ellipse: {name} contains non-finite values")
    if np.any(N < 0):
        raise ValueError(f"hertz_ellipse: normal_load must be >= 0 N, got min {N.min():.6g}")
    if np.any(Rw <= 0):
        raise ValueError(f"hertz_ellipse: wheel_radius must be > 0 m, got min {Rw.min():.6g}")
    if np.any(Em <= 0):
        raise ValueError("hertz_ellipse: E must be > 0 Pa")
    if np.any(nu < 0) or np.any(nu >= 0.5):
        raise ValueError("hertz_ellipse: nu must be in [0, 0.5)")
    if np.any(kwy + kry <= 0):
        raise ValueError(
            "hertz_ellipse: wheel_curvature + rail_curvature must be > 0 1/m (Hertz needs a "
            f"non-conformal contact), got min {np.min(kwy + kry):.6g}")
    if np.any(1.0 / Rw + krx <= 0):
        raise ValueError("hertz_ellipse: 1/wheel_radius + rail_longitudinal_curvature must be > 0 1/m")
