"""Rigid two-dimensional wheel/rail contact search → `ContactTable`.

For each lateral shift y of the wheelset (yaw neglected, as in EN 15302) the
wheelset roll φ and axle height h are found such that both wheels touch both
rails, and the contact points are located exactly.  The formulation (see
docs/contact_geometry.md for the derivation):

Track frame (x forward, y left, z up).  A point of the left wheel with local
profile coordinate s (toward the field side) sits in the wheelset frame at
``Y = Yw + s``, ``Z = -r0 + zw(s)`` (``Yw`` = flange_back/2 + tape offset);
after roll φ and shift (y, h) it is at

    Yt = y + Y cos φ - Z sin φ,      Zt = h + Y sin φ + Z cos φ,

and the left rail surface below it is ``zr(Yt - Yr)`` (``Yr`` places the rail
so that the gauge is met 14 mm below the rail top).  The vertical gap is
``G(s) = Zt - zr(Yt - Yr)``; the right side is the mirror image (y → -y,
φ → -φ).  Contact means, on both sides,

    dG/ds (s_c) = 0      (common tangent),
    G(s_c)      = 0      (touching),

four equations in (s_L, s_R, φ, h).  They are solved by

1. a **global discrete search**: G on a dense candidate grid of the wheel
   (default 0.2 mm), minimum per side — this picks the contact branch and
   sees contact-point jumps and second (two-point) contacts;
2. per side and roll, the contact point is refined by bisection on the sign
   of dG/ds around the discrete minimum plus three Newton steps (robust for
   flat, near-conformal gaps); the roll solves G_L(φ) = G_R(φ) — a monotone,
   continuous equation because each side's gap is the minimum over the whole
   wheel — by safeguarded Newton (rtsafe) with the envelope-theorem slope, so
   every roll iterate re-selects the globally lowest branch;
3. **implicit differentiation**: the Newton iterations run under
   ``stop_gradient`` and one final differentiable Newton step is taken, whose
   derivative is exactly the implicit-function-theorem derivative
   ``dv/dθ = -J⁻¹ ∂F/∂θ``.  So Δr(y) is differentiable with respect to the
   profile points, hollow-wear depth, r0, gauge, cant ... on each contact
   branch; at the (measure-zero) shifts where the contact point jumps the
   table value is discontinuous in y, and the jump is reported
   (``jump_left/right``) rather than smoothed away.

All of it is fixed-shape JAX: ``jit``-able, ``vmap``-able over families of
profiles (e.g. 1000 hollow-wear variants in one call).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxrail._linalg import solve_small
from jaxrail._spline import CubicSpline
from jaxrail.contact.profile import Profile
from jaxrail.contact.table import ContactTable, check_table_converged

_FAR = 1.0  # gap assigned to candidates with no rail below them [m]


class _Side(NamedTuple):
    """Prepared profiles of one side, in local coordinates (natural cubic splines)."""

    wheel: CubicSpline   # z_w(s), wheel local
    rail: CubicSpline    # z_r(u), rail local, canted, top at z = 0
    candidates: Array    # candidate wheel coordinates s_k
    candidates_z: Array  # wheel heights z_w(s_k), precomputed (independent of y and roll)
    rail_table: Array    # rail heights on a fine uniform grid, for the O(1) candidate search
    yw: Array            # lateral position of the wheel's local origin in the wheelset frame
    yr: Array            # lateral position of the rail's local origin in the track frame
    r0: Array            # nominal rolling radius at the tape circle


def _static_count(lo, hi, step: float, fallback_range: float = 0.2) -> int:
    """Number of grid points for ``[lo, hi]`` at ``step`` (static; a fixed span if traced)."""
    if _concrete(lo, hi):
        return int(np.ceil(float(hi - lo) / step)) + 1
    return int(np.ceil(fallback_range / step)) + 1


def _candidate_count(w: Profile, step: float, zone) -> int:
    """Static number of contact candidates on wheel ``w`` at spacing ``step``."""
    if zone is not None:
        return int(np.ceil((zone[1] - zone[0]) / step)) + 1
    if _concrete(w.y) and w.y.ndim == 1:
        y = np.asarray(w.y)
        return int(np.ceil((y[-1] - 2e-3 - (y[0] + 1e-3)) / step)) + 1
    return _static_count(w.y[..., 0], w.y[..., -1], step)


def _concrete(*xs) -> bool:
    return all(not isinstance(x, jax.core.Tracer) for x in xs)


def _rotate(y: Array, z: Array, angle: Array) -> tuple[Array, Array]:
    """Rotate local points by ``angle`` [rad], raising the field side (inward rail cant)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    return y * c - z * s, y * s + z * c


class _Pts(NamedTuple):
    y: Array
    z: Array


def _prepare_rail(rail: _Pts, cant: Array, cant_included: Array) -> tuple[CubicSpline, Array]:
    """Canted rail spline (top at z = 0) and the height removed to put the top there.

    The rail points are rotated by ``atan(cant) - atan(cant_included)`` and
    interpolated by a natural cubic spline through the rotated points (no
    resampling, so no interpolation error is added to the data's own).
    """
    angle = jnp.arctan(cant) - jnp.arctan(cant_included)
    yr, zr = _rotate(rail.y, rail.z, angle)
    spl = CubicSpline.fit(yr, zr)
    top = jnp.max(spl.y)
    spl = CubicSpline(spl.x, spl.y - top, spl.m, spl.uniform)
    return spl, top


def _gauge_point(rail: CubicSpline, depth: float) -> Array:
    """Local lateral coordinate of the gauge point: gauge side, ``depth`` below the rail top."""
    x, z = rail.x, rail.y
    i_top = jnp.argmax(z)
    below = (z <= -depth) & (jnp.arange(x.shape[0]) < i_top)
    # last knot on the gauge side that is below the gauge level
    k = jnp.max(jnp.where(below, jnp.arange(x.shape[0]), 0))
    # refine between knot k and k+1 by Newton on z(u) + depth = 0
    u = x[k] + (x[k + 1] - x[k]) * (-depth - z[k]) / (z[k + 1] - z[k])

    def newton(_, u):
        val, d1, _ = rail.evaluate(u)
        return u - (val + depth) / d1

    return jax.lax.fori_loop(0, 4, newton, u)   # a loop, not 4 unrolled spline evaluations


def _gap(side: _Side, s: Array, y: Array, phi: Array, h: Array, zw: Array | None = None) -> tuple[Array, Array]:
    """Vertical gap G(s) and the rail local coordinate u below wheel point s (one side, mirrored frame)."""
    zw = side.wheel(s) if zw is None else zw
    Y = side.yw + s
    Z = -side.r0 + zw
    c, sn = jnp.cos(phi), jnp.sin(phi)
    yt = y + Y * c - Z * sn
    zt = h + Y * sn + Z * c
    u = yt - side.yr
    return zt - side.rail(u), u


def _gap_terms(side: _Side, s: Array, y: Array, phi: Array, h: Array):
    """``(G, dG/ds, d²G/ds², ∂G/∂φ)`` at wheel point s, from one evaluation of each spline.

    With u(s) = y_t(s) − Y_r the rail coordinate below the wheel point (du/ds = cos φ − z_w' sin φ):
    dG/ds = sin φ + z_w' cos φ − z_r'(u) du/ds,
    d²G/ds² = z_w'' cos φ − z_r''(u) (du/ds)² + z_r'(u) z_w'' sin φ (the Newton finish of the
    contact point), and ∂G/∂φ = Y cos φ − Z sin φ + z_r'(u) (Y sin φ + Z cos φ), the
    envelope-theorem slope of the minimum gap at a contact point."""
    zw, dzw, d2zw = side.wheel.evaluate(s)
    Y = side.yw + s
    Z = -side.r0 + zw
    c, sn = jnp.cos(phi), jnp.sin(phi)
    yt = y + Y * c - Z * sn
    zt = h + Y * sn + Z * c
    zr, dzr, d2zr = side.rail.evaluate(yt - side.yr)
    du = c - dzw * sn
    g = zt - zr
    dg = sn + dzw * c - dzr * du
    d2g = d2zw * c - d2zr * du * du + dzr * d2zw * sn
    dg_dphi = Y * c - Z * sn + dzr * (Y * sn + Z * c)
    return g, dg, d2g, dg_dphi


def _gap_and_slope(side: _Side, s: Array, y: Array, phi: Array, h: Array) -> tuple[Array, Array]:
    return _gap_terms(side, s, y, phi, h)[:2]


def _pair_map(fn, left: _Side, right: _Side, args_left: tuple, args_right: tuple):
    """``(fn(left, *args_left), fn(right, *args_right))``, as one ``vmap`` over the stacked
    sides when both have the same shapes (one wheel and one rail profile, or a pair with
    equal point counts), so the program holds one copy of ``fn`` instead of two."""
    shapes = lambda t: jax.tree.map(lambda a: (jnp.shape(a), jnp.result_type(a)), t)  # noqa: E731
    if jax.tree.structure(left) != jax.tree.structure(right) or shapes(left) != shapes(right):
        return fn(left, *args_left), fn(right, *args_right)
    stack = lambda a, b: jnp.stack(jnp.broadcast_arrays(a, b))  # noqa: E731
    out = jax.vmap(fn)(jax.tree.map(stack, left, right), *map(stack, args_left, args_right))
    return jax.tree.map(lambda o: o[0], out), jax.tree.map(lambda o: o[1], out)


def _residual(v: Array, y: Array, left: _Side, right: _Side, with_roll: bool = True) -> Array:
    sl, sr, phi, h = v[0], v[1], v[2], v[3]
    (gl, dgl), (gr, dgr) = _pair_map(_gap_and_slope, left, right, (sl, y, phi, h), (sr, -y, -phi, h))
    if with_roll:
        return jnp.stack([dgl, dgr, gl, gr])
    # level wheelset (EN 15302 Annex E convention): φ = 0, each side at its own minimum gap
    return jnp.stack([dgl, dgr, phi, gl])


def _search(side: _Side, y: Array, phi: Array, sep: float) -> tuple[Array, Array, Array]:
    """Discrete global search on the candidate grid (h = 0).

    Returns the minimum gap, the argmin candidate s and the lowest secondary
    local minimum of the gap above the primary (>= sep away), as a gap
    difference [m].
    """
    # The search only selects the branch: it evaluates the rail by linear interpolation on a
    # fine uniform grid (O(1) per candidate; error <= h^2 |z''| / 8, 0.02 µm on an R13 corner
    # at h = 0.05 mm, and never below the true gap on a convex head).  Newton then uses the
    # exact splines.
    s = side.candidates
    zw = side.candidates_z
    Y = side.yw + s
    Z = -side.r0 + zw
    c, sn = jnp.cos(phi), jnp.sin(phi)
    u = y + Y * c - Z * sn - side.yr
    zt = Y * sn + Z * c
    x0, x1 = side.rail.x[0], side.rail.x[-1]
    m = side.rail_table.shape[0]
    pos = (u - x0) / (x1 - x0) * (m - 1)
    i = jnp.clip(jnp.floor(pos).astype(jnp.int32), 0, m - 2)
    t = pos - i
    zr = (1.0 - t) * side.rail_table[i] + t * side.rail_table[i + 1]
    g = zt - zr
    has_rail = (u > x0) & (u < x1)
    g = jnp.where(has_rail, g, _FAR)
    k = jnp.argmin(g)
    gmin = g[k]
    left_ok = jnp.concatenate([jnp.array([False]), g[1:] <= g[:-1]])
    right_ok = jnp.concatenate([g[:-1] <= g[1:], jnp.array([False])])
    local_min = left_ok & right_ok & has_rail & (jnp.abs(s - s[k]) > sep)
    gap2 = jnp.min(jnp.where(local_min, g, _FAR)) - gmin
    return gmin, s[k], gap2


def _side_contact(side: _Side, y: Array, phi: Array, sep: float, step: float, local_steps: int = 12):
    """Contact on one side at roll ``phi`` (h = 0): global discrete search, then local Newton.

    Returns ``(gap, s, dgap_dphi, gap2, tangency_residual)``: the minimum
    vertical gap, the contact coordinate on the wheel, the derivative of the
    minimum gap with respect to the roll (envelope theorem: the partial
    derivative at the contact), the secondary-contact gap and |dG/ds|.
    """
    _, s0, gap2 = _search(side, y, phi, sep)
    zero = jnp.zeros((), y.dtype)
    slope = lambda s_: _gap_and_slope(side, s_, y, phi, zero)[1]  # noqa: E731
    # Bisection on the sign of dG/ds in the cells around the discrete minimum: robust also for
    # flat, near-conformal gaps (tread on a worn rail, flange root), where Newton on dG/ds = 0
    # is ill-conditioned; then three Newton steps inside the final bracket (4 * step / 2**12).
    lo0, hi0 = s0 - 2 * step, s0 + 2 * step

    def body(_, bracket):
        lo, hi = bracket
        mid = 0.5 * (lo + hi)
        rising = slope(mid) > 0
        return jnp.where(rising, lo, mid), jnp.where(rising, mid, hi)

    lo, hi = jax.lax.fori_loop(0, local_steps, body, (lo0, hi0))

    def newton(_, s_):  # quadratic finish, kept inside the final bracket
        _, dg_, d2g_, _ = _gap_terms(side, s_, y, phi, zero)
        d = dg_ / d2g_
        return jnp.clip(s_ - jnp.where(jnp.isfinite(d), d, 0.0), lo, hi)

    s_c = jax.lax.fori_loop(0, 3, newton, 0.5 * (lo + hi))
    g, dg, _, dg_dphi = _gap_terms(side, s_c, y, phi, zero)
    return g, s_c, dg_dphi, gap2, jnp.abs(dg)


def _rtsafe_step(phi, lo, hi, dx_old, f, df, xtol):
    """One rtsafe update from f(φ) and f'(φ): (next φ, lo, hi, step, converged)."""
    neg = f < 0
    lo, hi = jnp.where(neg, phi, lo), jnp.where(neg, hi, phi)
    dx = f / df
    newton = phi - dx
    use_newton = (jnp.isfinite(newton) & (newton >= lo) & (newton <= hi)
                  & (jnp.abs(2.0 * dx) <= jnp.abs(dx_old)))
    done = use_newton & (jnp.abs(dx) <= xtol)
    return (jnp.where(use_newton, newton, 0.5 * (lo + hi)), lo, hi,
            jnp.where(use_newton, dx, 0.5 * (hi - lo)), done)


def _rtsafe_roll(f_and_df, phi0: Array, iterations: int, bracket: float) -> Array:
    """Root of the increasing roll equation f(φ) = 0 by rtsafe (Numerical Recipes §9.4).

    Newton inside the bracket ``phi0 ± bracket``; bisection whenever the Newton step
    leaves the bracket or does not halve the step before last (kinks of f where the
    contact branch switches would otherwise make Newton cycle).  ``f_and_df(φ)``
    returns (f, df/dφ).

    Stops as soon as the Newton correction is below ``16 eps`` rad (f is a difference of
    gaps of order 0.5 m, so that is its rounding level) or after ``iterations``
    evaluations; under ``vmap`` the loop runs until every lane has converged.  A Newton
    step that lands on a bracket end (``f = 0`` exactly makes that end the iterate
    itself) is accepted: rejecting it, as a strict bracket test does, restarts
    bisection from the far end of the initial bracket.
    """
    dtype = jnp.result_type(phi0)
    xtol = 16.0 * jnp.finfo(dtype).eps

    def body(state):
        phi, lo, hi, dx_old, k, _ = state
        f, df = f_and_df(phi)
        phi, lo, hi, dx, done = _rtsafe_step(phi, lo, hi, dx_old, f, df, xtol)
        return phi, lo, hi, dx, k + 1, done

    def cond(state):
        return (state[4] < iterations) & ~state[5]

    init = (phi0, phi0 - bracket, phi0 + bracket, jnp.asarray(4.0 * bracket, dtype),
            jnp.zeros((), jnp.int32), jnp.zeros((), bool))
    return jax.lax.while_loop(cond, body, init)[0]


def _soft_side(side: _Side, y: Array, phi: Array, eps: float):
    """Soft-minimum contact of one side at roll ``phi`` (h = 0), smoothing width ``eps`` [m].

    Over the candidate points s_k with gaps g_k (exact splines):
    ``G = -eps * log(sum_k exp(-g_k / eps))``, weights ``w_k = softmax(-g_k / eps)``,
    contact coordinate ``s = sum_k w_k s_k`` and ``dG/dphi = sum_k w_k dg_k/dphi``.
    Returns ``(G, s, dG/dphi)``; all smooth in y, roll and the profiles.
    """
    s_k = side.candidates
    zw = side.wheel(s_k)
    Y, Z = side.yw + s_k, -side.r0 + zw
    c, sn = jnp.cos(phi), jnp.sin(phi)
    u = y + Y * c - Z * sn - side.yr
    zr, dzr, _ = side.rail.evaluate(u)
    has_rail = (u > side.rail.x[0]) & (u < side.rail.x[-1])
    g = jnp.where(has_rail, Y * sn + Z * c - zr, _FAR)
    w = jax.nn.softmax(-g / eps)
    G = -eps * jax.nn.logsumexp(-g / eps)
    dg_dphi = Y * c - Z * sn + dzr * (Y * sn + Z * c)
    return G, jnp.sum(w * s_k), jnp.sum(w * jnp.where(has_rail, dg_dphi, 0.0))


def _solve_one_smooth(y: Array, left: _Side, right: _Side, *, iterations: int, eps: float, with_roll: bool,
                      roll_bracket: float = 0.03):
    """Smoothed contact (soft minimum of the gap, width eps): (s̄_L, s̄_R, φ, h), residual.

    The roll solves G_L(φ) = G_R(φ) for the soft-minimum gaps (still monotone in φ)
    by the same rtsafe iteration as `_solve_one`, then one differentiable Newton step
    on that scalar equation gives the implicit derivative of φ.
    """
    sg = jax.lax.stop_gradient
    yc = sg(y)
    left_c, right_c = jax.tree.map(sg, left), jax.tree.map(sg, right)

    soft = lambda side, yy, pp: _soft_side(side, yy, pp, eps)  # noqa: E731

    def f_and_df(phi, lt, rt, yy):
        (gl, _, dl), (gr, _, dr) = _pair_map(soft, lt, rt, (yy, phi), (-yy, -phi))
        return gl - gr, dl + dr

    if with_roll:
        zero = jnp.zeros((), y.dtype)
        (gl0, _, _), (gr0, _, _) = _pair_map(soft, left_c, right_c, (yc, zero), (-yc, zero))
        phi0 = (gr0 - gl0) / (left_c.yw + right_c.yw)

        phi = sg(_rtsafe_roll(lambda p: f_and_df(p, left_c, right_c, yc), phi0, iterations, roll_bracket))
        f, df = f_and_df(phi, left, right, y)       # with gradients
        phi = phi - f / sg(df)                      # implicit derivative of the roll
        res = jnp.abs(sg(f)) / 1e-8
    else:
        phi = jnp.zeros((), y.dtype)
        res = jnp.zeros((), y.dtype)
    (gl, sl, _), (_, sr, _) = _pair_map(soft, left, right, (y, phi), (-y, -phi))
    v = jnp.stack([sl, sr, phi, -gl])
    return v, jnp.full((), jnp.inf, y.dtype), jnp.full((), jnp.inf, y.dtype), res


def _both_sides(left: _Side, right: _Side, y: Array, sep: float, step: float):
    """``phi -> (left contact, right contact)`` of `_side_contact` (the right side mirrored),
    the two searches as one (`_pair_map`)."""
    search = lambda side, yy, pp: _side_contact(side, yy, pp, sep, step)  # noqa: E731
    return lambda phi: _pair_map(search, left, right, (y, phi), (-y, -phi))


def _roll_solve(sides, yw_sum: Array, zero: Array, iterations: int, bracket: float):
    """The roll φ of f(φ) = G_L(φ) − G_R(−φ) = 0, and both sides' contacts at it.

    The same sequence of evaluations as a first-order estimate from ``sides(0)``, then
    `_rtsafe_roll` on ``f``, then ``sides`` at the root -- but as one ``while_loop``
    whose body evaluates ``sides`` once (stage 0: at φ = 0, giving the estimate
    φ0 = (G_R − G_L)/(Y_L + Y_R), since dG_L/dφ ≈ +Y_L and dG_R/dφ ≈ −Y_R; stage 1: the
    rtsafe iterations; stage 2: the contacts at the root), so the contact search is
    compiled once rather than three times.
    """
    dtype = jnp.result_type(zero)
    xtol = 16.0 * jnp.finfo(dtype).eps
    contacts0 = jax.eval_shape(sides, zero)
    blank = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), contacts0)

    def body(state):
        phi, lo, hi, dx_old, k, stage, _ = state
        cl, cr = contacts = sides(phi)
        f, df = cl[0] - cr[0], cl[2] + cr[2]
        # stage 0: the first-order estimate and the rtsafe bracket around it
        phi0 = (cr[0] - cl[0]) / yw_sum
        # stage 1: one rtsafe step (as in `_rtsafe_roll`)
        phi1, lo1, hi1, dx1, done = _rtsafe_step(phi, lo, hi, dx_old, f, df, xtol)
        k1 = k + 1
        stage1 = jnp.where(done | (k1 >= iterations), 2, 1).astype(jnp.int32)
        first, rtsafe = stage == 0, stage == 1
        pick = lambda a, b, c: jnp.where(first, a, jnp.where(rtsafe, b, c))  # noqa: E731
        return (pick(phi0, phi1, phi), pick(phi0 - bracket, lo1, lo), pick(phi0 + bracket, hi1, hi),
                pick(jnp.asarray(4.0 * bracket, dtype), dx1, dx_old), pick(k, k1, k),
                pick(1 if iterations > 0 else 2, stage1, 3).astype(jnp.int32), contacts)

    init = (zero, zero, zero, zero, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32), blank)
    phi, *_, (cl, cr) = jax.lax.while_loop(lambda s: s[5] < 3, body, init)
    return phi, cl, cr


def _solve_one(y: Array, left: _Side, right: _Side, *, iterations: int, sep: float, step: float,
               with_roll: bool, roll_bracket: float = 0.03):
    """Contact at one lateral shift y: the converged (s_L, s_R, φ, h) and diagnostics.

    The minimum gaps G_L(φ) and G_R(φ) over each whole wheel are continuous,
    G_L increasing and G_R decreasing in φ, so f(φ) = G_L − G_R has one root.
    It is found by Newton's method on f (slope from the envelope theorem)
    safeguarded by bisection inside a bracket of ±``roll_bracket`` around a
    first-order estimate.  Every evaluation of f searches the whole wheel, so
    the contact branch is always the global minimum at the current roll and
    contact-point jumps need no special treatment.
    """
    sg = jax.lax.stop_gradient
    yc = sg(y)
    left_c, right_c = jax.tree.map(sg, left), jax.tree.map(sg, right)
    sides = _both_sides(left_c, right_c, yc, sep, step)

    if with_roll:
        phi, cl, cr = _roll_solve(sides, (left_c.yw + right_c.yw), jnp.zeros((), y.dtype), iterations,
                                  roll_bracket)
    else:
        phi = jnp.zeros((), y.dtype)
        cl, cr = sides(phi)
    h = -cl[0]
    v = jnp.stack([cl[1], cr[1], phi, h])
    v0 = sg(v)
    v = v0
    # one differentiable Newton step: exact implicit derivative at convergence
    J, F = jax.jacfwd(lambda vv: (lambda r: (r, r))(_residual(vv, y, left, right, with_roll)), has_aux=True)(v)
    dv = solve_small(J, F)
    v = v - dv
    # converged: the polish step was small (same branch) and the system is satisfied after it
    # Residuals scaled to their physical tolerance: tangency (slope mismatch) 1e-6 rad, gaps 1e-9 m
    # (float32: 1e-3 and 1e-6); res < 1 means converged.
    scale = jnp.array([1e-5, 1e-5, 1e-8, 1e-8] if y.dtype == jnp.float64 else [1e-3, 1e-3, 1e-6, 1e-6], v.dtype)
    if not with_roll:
        scale = scale.at[2].set(scale[3])
    res_after = jnp.max(jnp.abs(_residual(sg(v), yc, left_c, right_c, with_roll)) / scale)
    small = jnp.all(jnp.abs(sg(v) - v0) < jnp.array([2.5 * step, 2.5 * step, 2e-4, 2e-4], v.dtype))
    res = jnp.where(small, res_after, jnp.inf)
    return v, cl[3], cr[3], res


def _trim_rail(rail: Profile, cant, depth: float, label: str, need_gauge_point: bool,
               margin: float = 0.008) -> Profile:
    """Keep the part of a (concrete) rail that can touch a wheel: at most ``depth + margin`` below the top.

    Rail heads have near-vertical sides (60E1: 1:20 flanks, which become exactly
    vertical at 1:20 inclination); below the gauge point they cannot touch the
    wheel, but they would make the inclined profile non-monotone in y.  The kept
    part is where the inclined points stay strictly increasing in y; it must reach
    the gauge point, else ValueError.
    """
    if not (_concrete(rail.y, rail.z) and rail.z.ndim == 1 and _concrete(jnp.asarray(cant))):
        return rail
    angle = float(np.arctan(np.asarray(cant))) - float(np.arctan(rail.cant_included))
    y, z = np.asarray(rail.y), np.asarray(rail.z)
    yr, zr = y * np.cos(angle) - z * np.sin(angle), y * np.sin(angle) + z * np.cos(angle)
    i_top = int(np.argmax(zr))
    keep = zr >= zr[i_top] - (depth + margin)
    # walk out from the top while the inclined points stay single-valued (y strictly increasing)
    lo = i_top
    while lo > 0 and keep[lo - 1] and yr[lo - 1] < yr[lo] - 1e-9:
        lo -= 1
    hi = i_top
    while hi < len(z) - 1 and keep[hi + 1] and yr[hi + 1] > yr[hi] + 1e-9:
        hi += 1
    if need_gauge_point and zr[lo] > zr[i_top] - depth and lo > 0:
        raise ValueError(f"geometry: {label} profile '{rail.name}' is not single-valued in y down to the gauge "
                         f"point ({1e3 * depth:.0f} mm below its top) after inclination by {angle:.4f} rad")
    if lo == 0 and hi == len(z) - 1:
        return rail
    return rail.replace(y=y[lo:hi + 1], z=z[lo:hi + 1])


def _check_gauge_reach(rail: Profile, depth: float, label: str) -> None:
    """A rail placed by gauge must reach ``depth`` below its top on the gauge side (concrete data only)."""
    if not _concrete(rail.y, rail.z) or rail.z.ndim != 1:
        return
    z = np.asarray(rail.z)
    i_top = int(np.argmax(z))
    if i_top == 0 or np.min(z[:i_top]) > z[i_top] - depth:
        raise ValueError(
            f"geometry: {label} profile '{rail.name}' does not reach {depth * 1e3:.1f} mm below its top on "
            "the gauge side, so the gauge point is undefined; extend the profile or pass rail_origin=")


def _split(x, what: str):
    if isinstance(x, (tuple, list)):
        if len(x) != 2:
            raise ValueError(f"geometry: {what} must be one value or a (left, right) pair")
        return x[0], x[1]
    return x, x


def geometry(
    wheel: Profile | tuple[Profile, Profile],
    rail: Profile | tuple[Profile, Profile],
    *,
    gauge: ArrayLike = 1.435,
    cant: ArrayLike = 1.0 / 40.0,
    flange_back: ArrayLike = 1.360,
    r0: ArrayLike | tuple = 0.460,
    y_max: float = 0.010,
    n: int = 401,
    gauge_depth: float = 0.014,
    tape_offset: ArrayLike = 0.070,
    rail_origin: ArrayLike | None = None,
    candidate_step: float = 4e-4,
    wheel_zone: tuple[float, float] | None = None,
    two_point_tolerance: float = 1e-5,
    two_point_separation: float = 2e-3,
    jump_threshold: float = 1e-3,
    wheelset_roll: bool = True,
    smoothing: float | None = None,
    iterations: int = 20,
    name: str | None = None,
    allow_unconverged: bool = False,
) -> ContactTable:
    """Rigid 2-D contact geometry of a wheelset on a track, tabulated over lateral shift.

    Args:
        wheel: wheel profile, or a ``(left, right)`` pair of profiles
            (local coordinates of `Profile`; the right wheel is mirrored).
        rail: rail profile, or a ``(left, right)`` pair.
        gauge: track gauge [m], measured ``gauge_depth`` (14 mm) below the
            rail top, between the gauge faces of the two inclined rails.
        cant: rail inclination (tangent, e.g. 1/40 or 1/20; gauge side lower).
            Rails whose data already contain an inclination
            (``Profile.cant_included``) are rotated by the difference only.
        flange_back: distance between the two wheels' flange backs [m].
        r0: nominal rolling radius at the tape circle [m], or ``(left, right)``.
        y_max: the table covers ``-y_max <= y <= y_max`` [m] (left positive).
        n: number of y nodes (uniform grid; odd puts a node at y = 0).
        gauge_depth: depth of the gauge measuring point below the rail top [m].
        tape_offset: lateral distance from the flange back to the tape circle [m].
        rail_origin: if given, the lateral position [m] of the rail's local
            origin from the track centre line, instead of placing the rails
            by ``gauge`` (e.g. 0.750 for the EN 15302 Annex D data, whose rail
            origin lies under the tape circle of the centred wheelset).
        candidate_step: spacing of the discrete contact-candidate grid on the
            wheel [m] (branch selection; the contact point itself is exact).
        wheel_zone: ``(s_min, s_max)`` part of the wheel searched for contact
            [m]; default: from 1 mm inside the wheel's first point (flange
            back) to 2 mm inside its last (field-side) point.  The candidate
            grid depends only on the wheel's ``y`` points, so a batch of
            profiles with common ``y`` (``vmap`` over ``z``) searches exactly
            the points a single call searches.
        two_point_tolerance: a secondary contact candidate whose vertical gap
            is within this [m] of the primary flags two-point contact.
        two_point_separation: minimum lateral distance on the wheel between a
            primary and a secondary contact [m].
        jump_threshold: a change of the wheel contact position between two
            neighbouring y nodes larger than this [m] is reported as a jump.
        wheelset_roll: solve for the wheelset roll angle (default).  With
            ``False`` the wheelset is kept level and each wheel takes its own
            minimum-gap contact — the convention of the EN 15302 Annex E
            reference Δr functions (their Δr is reproduced to ~0.04 mm rms
            this way, against ~0.09 mm with roll).
        smoothing: if given, a smoothing width ε [m] for a *smoothed* contact:
            the minimum gap over the wheel is replaced by the soft minimum
            ``-ε log Σ exp(-g_k/ε)`` over the candidate points and the contact
            point by the softmax-weighted mean ``Σ w_k s_k``.  Contact-point jumps
            become continuous transitions over the range of y in which the two
            gaps differ by less than a few ε (for ε of the order of the elastic
            approach, 10–50 µm, this mimics load sharing between two patches).
            Everything is then C∞ in y and in the profiles (used by the
            worn-tread inversion).  Use a fine ``candidate_step`` (≤ 0.1 mm) so
            the weights span several candidates.  ``None`` (default): rigid
            contact as described above.
        iterations: safeguarded-Newton iterations on the wheelset roll (static).
        allow_unconverged: return a concrete table with unconverged nodes instead of
            raising (for diagnosis; ``table.valid`` is then False).  Under ``jit``/``vmap``
            nothing can raise: check ``table.valid`` (conicity and `VehicleModel` refuse
            an invalid table).

    Returns:
        `ContactTable` on ``linspace(-y_max, y_max, n)``.

    Differentiable (reverse and forward mode) with respect to the profile
    arrays, ``gauge``, ``cant``, ``flange_back``, ``r0``; ``jax.vmap``-able
    over batches of profiles with the same number of points.

    Raises:
        ValueError: profiles of the wrong kind, a rail that does not reach
            ``gauge_depth`` below its top on the gauge side, bad sizes; with concrete
            inputs, any node whose contact solve did not converge (the message gives the
            count and the likely cause: gauge, flange back or cant).
    """
    wl, wr = _split(wheel, "wheel")
    rl, rr = _split(rail, "rail")
    for p, lbl in ((wl, "wheel"), (wr, "wheel (right)")):
        if not isinstance(p, Profile) or p.kind != "wheel":
            raise ValueError(f"geometry: {lbl} must be a Profile with kind='wheel'")
    for p, lbl in ((rl, "rail"), (rr, "rail (right)")):
        if not isinstance(p, Profile) or p.kind != "rail":
            raise ValueError(f"geometry: {lbl} must be a Profile with kind='rail'")
    if n < 5:
        raise ValueError(f"geometry: n must be >= 5, got {n}")
    if not y_max > 0:
        raise ValueError(f"geometry: y_max must be > 0, got {y_max}")
    for nm, val in (("gauge", gauge), ("cant", cant), ("flange_back", flange_back), ("r0", r0),
                    ("tape_offset", tape_offset), ("rail_origin", rail_origin)):
        if val is None:
            continue
        try:
            arr = np.asarray(val, dtype=float)
        except (TypeError, jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
            continue
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"geometry: {nm} must be finite, got {val!r}")
    same_rail = rl is rr
    rl = _trim_rail(rl, cant, gauge_depth, "rail", rail_origin is None)
    rr = rl if same_rail else _trim_rail(rr, cant, gauge_depth, "rail (right)", rail_origin is None)
    if rail_origin is None:
        for p, lbl in ((rl, "rail"), (rr, "rail (right)")):
            _check_gauge_reach(p, gauge_depth, lbl)
    r0l, r0r = _split(r0, "r0")
    sizes = tuple((_candidate_count(w, candidate_step, wheel_zone), _static_count(r.y[..., 0], r.y[..., -1], 5e-5))
                  for w, r in ((wl, rl), (wr, rr)))
    config = dict(sizes=sizes, n=n, y_max=float(y_max), gauge_depth=float(gauge_depth),
                  wheel_zone=None if wheel_zone is None else tuple(map(float, wheel_zone)),
                  use_rail_origin=rail_origin is not None, tp_tol=float(two_point_tolerance),
                  sep=float(two_point_separation), jump_tol=float(jump_threshold),
                  iterations=int(iterations), step=float(candidate_step), with_roll=bool(wheelset_roll),
                  smoothing=None if smoothing is None else float(smoothing))
    dtype = jnp.result_type(float)
    numbers = dict(
        gauge=jnp.asarray(gauge, dtype), cant=jnp.asarray(cant, dtype),
        flange_back=jnp.asarray(flange_back, dtype), tape_offset=jnp.asarray(tape_offset, dtype),
        r0l=jnp.asarray(r0l, dtype), r0r=jnp.asarray(r0r, dtype),
        rail_origin=jnp.asarray(0.0 if rail_origin is None else rail_origin, dtype),
    )
    # Only arrays enter the compiled core, so profiles that differ in name (or
    # in the inclination already in their data) reuse the same compilation.
    arrays = tuple((p.y, p.z) for p in (wl, wr, rl, rr))
    numbers["cant_included_l"] = jnp.asarray(rl.cant_included, dtype)
    numbers["cant_included_r"] = jnp.asarray(rr.cant_included, dtype)
    table = _geometry_core(arrays, numbers, **config)
    table = dataclasses.replace(table, name=name or f"{wl.name}/{rl.name}")
    if not allow_unconverged:
        hint = ""
        try:
            g, fb, c = float(gauge), float(flange_back), float(cant)
            hint = f" (gauge {g} m, flange_back {fb} m, gauge - flange_back {g - fb:.4g} m, cant {c:.4g})"
        except (TypeError, jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
            pass
        check_table_converged(table, "geometry", hint)
    if rail_origin is None:
        # flange backs outside the gauge faces: the wheels cannot sit on the rails
        placed = numbers["flange_back"] < numbers["gauge"]
        if _concrete(placed) and not bool(placed) and not allow_unconverged:
            raise ValueError(f"geometry: flange_back ({float(flange_back)} m) must be smaller than gauge "
                             f"({float(gauge)} m): the flange backs sit between the rails (standard 1.360 < 1.435 m)")
        table = dataclasses.replace(table, converged=table.converged & placed)
    return table


@eqx.filter_jit
def _geometry_core(profiles, numbers, *, sizes, n, y_max, gauge_depth, wheel_zone, use_rail_origin,
                   tp_tol, sep, jump_tol, iterations, step, with_roll, smoothing) -> ContactTable:
    wl, wr, rl, rr = (_Pts(*p) for p in profiles)
    dtype = numbers["gauge"].dtype
    yw = 0.5 * numbers["flange_back"] + numbers["tape_offset"]

    def side(w, r, r0s, cant_included, n_c: int, n_lut: int) -> _Side:
        wspl = CubicSpline.fit(w.y, w.z)
        rspl, _ = _prepare_rail(r, numbers["cant"], cant_included)
        if wheel_zone is None:
            # the whole wheel, 1 mm inside the flange-back end and 2 mm inside the field-side
            # end (the grid depends on y only, so batched and single calls search the same points)
            lo, hi = w.y[0] + 1e-3, w.y[-1] - 2e-3
        else:
            lo, hi = wheel_zone
        cand = jnp.linspace(lo, hi, n_c, dtype=dtype)
        if use_rail_origin:
            yr = numbers["rail_origin"]
        else:
            yr = 0.5 * numbers["gauge"] - _gauge_point(rspl, gauge_depth)
        lut = rspl(jnp.linspace(rspl.x[0], rspl.x[-1], n_lut, dtype=dtype))
        return _Side(wspl, rspl, cand, wspl(cand), lut, yw, yr, r0s)

    left = side(wl, rl, numbers["r0l"], numbers["cant_included_l"], *sizes[0])
    right = side(wr, rr, numbers["r0r"], numbers["cant_included_r"], *sizes[1])
    ys = jnp.linspace(-y_max, y_max, n, dtype=dtype)
    if smoothing is None:
        solve = lambda yy: _solve_one(yy, left, right, iterations=iterations,  # noqa: E731
                                      sep=sep, step=step, with_roll=with_roll)
    else:
        # the soft-minimum roll equation is flatter near jumps: twice the rtsafe iterations
        solve = lambda yy: _solve_one_smooth(yy, left, right, iterations=2 * iterations,  # noqa: E731
                                             eps=smoothing, with_roll=with_roll)
    v, gap2_l, gap2_r, res = jax.vmap(solve)(ys)
    return _table_from_solution(ys, v, gap2_l, gap2_r, res, left, right, tp_tol, jump_tol, "contact table")


def _table_from_solution(ys, v, gap2_l, gap2_r, res, left: _Side, right: _Side, tp_tol, jump_tol, name):
    sl, sr, phi, h = v[:, 0], v[:, 1], v[:, 2], v[:, 3]

    def contact(side: _Side, s, y, p):
        zw, dzw, d2zw = side.wheel.evaluate(s)
        Y = side.yw + s
        Z = -side.r0 + zw
        yt = y + Y * jnp.cos(p) - Z * jnp.sin(p)
        u = yt - side.yr
        _, dzr, d2zr = side.rail.evaluate(u)
        return dict(
            r=side.r0 - zw,
            angle=jnp.arctan(dzr),
            u=u,
            y_track=yt,
            kw=d2zw / (1.0 + dzw**2) ** 1.5,
            kr=-d2zr / (1.0 + dzr**2) ** 1.5,
        )

    cl = contact(left, sl, ys, phi)
    cr = contact(right, sr, -ys, -phi)
    jump_l = jnp.concatenate([jnp.abs(jnp.diff(sl)) > jump_tol, jnp.array([False])])
    jump_r = jnp.concatenate([jnp.abs(jnp.diff(sr)) > jump_tol, jnp.array([False])])
    r0_mean = 0.5 * (left.r0 + right.r0)
    return ContactTable.from_arrays(
        ys, name=name, r0_left=left.r0, r0_right=right.r0,
        delta_r=cl["r"] - cr["r"], r_left=cl["r"], r_right=cr["r"],
        contact_angle_left=cl["angle"], contact_angle_right=cr["angle"],
        roll=phi, z=h - r0_mean,
        wheel_contact_left=sl, wheel_contact_right=sr,
        rail_contact_left=cl["u"], rail_contact_right=cr["u"],
        y_contact_left=cl["y_track"], y_contact_right=-cr["y_track"],
        curvature_wheel_left=cl["kw"], curvature_wheel_right=cr["kw"],
        curvature_rail_left=cl["kr"], curvature_rail_right=cr["kr"],
        gap2_left=gap2_l, gap2_right=gap2_r,
        two_point_left=gap2_l < tp_tol, two_point_right=gap2_r < tp_tol,
        jump_left=jump_l, jump_right=jump_r,
        converged=res < 1.0,
    )
