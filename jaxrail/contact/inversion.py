"""Worn-tread inversion: find a tread whose conicity function matches a target.

[Loco-hunting] §3.3 fits six equally spaced tread control points of a worn start
profile with a particle-swarm optimiser so that the equivalent-conicity
function matches a target at a few amplitudes (0.5, 1, 3, 4, 6 mm), with the
error measure of its eq. (1),

    RMS = sqrt( (1/n) * sum_k (λ_target(A_k) - λ(A_k))^2 ).

Method (see docs/conicity.md, "Worn-tread inversion")
-----------------------------------------------------
1. **Construction** (`construct_tread`, default ``construct=True``): the target
   gives Δr(y) (`ContactTable.from_conicity_function`); the field side keeps
   the start's (S1002) tread, and the flange side of the tread is rebuilt by
   integrating the contact-path ODE (tangency on the rail, with the wheelset
   roll) so that the left wheel's rolling radius is Δr(y) + r_right,start(y);
   two fixed-point passes correct for the roll and field-side changes.  This
   reaches RMS 0.0007–0.008 without any optimiser.  (The older LM from
   hollow-worn starts stalled at 0.018–0.035: the flange-root contact that
   sets λ(4 mm), λ(6 mm) lay outside its perturbed zone, and the conformal
   tread that λ ≈ 0.4–0.5 at small amplitude needs is far from S1002 + bump.)
2. **Levenberg–Marquardt** polish on the n residuals λ(A_k) - λ_target(A_k) in the k
   control points of `perturb` (default 8 in (-40, 0) mm; offsets in
   **millimetres**), Jacobian from **forward differences** (step ``fd_step``
   mm): λ of a rigid-contact table is a fine staircase in the control points
   wherever the contact point jumps between table nodes, which a difference
   step averages over and `jax.jacfwd` (``jacobian="forward"``) does not.
   All evaluations (construction, start, the k+1 per LM iteration for all
   targets) are one batched call of one compiled function.
3. Stop when every target's RMS is below ``stop_at`` (default half the
   tolerance, so the result does not sit on the edge) or after ``max_iter``.
   ``construct=False`` is the older path: LM from the best of `default_starts`.

Everything is evaluated on one ContactTable grid (default ``n=121``,
``y_max=0.008``: node spacing 0.133 mm; covers the EN 15302 oscillations up
to 7 mm used by `characterise`).  The reported conicity is exactly what
``equivalent_conicity(geometry(result.profile, rail, **geometry_kwargs), amplitudes)``
returns.
"""

from __future__ import annotations

import time
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxrail.contact.conicity import equivalent_conicity
from jaxrail.contact.geometry import geometry
from jaxrail.contact.profile import Profile
from jaxrail.contact.wear import hollow_wear, perturbation

#: Amplitudes of [Loco-hunting]'s target conicity functions [m].
CONICITY_CLASS_AMPLITUDES = (0.5e-3, 1.0e-3, 3.0e-3, 4.0e-3, 6.0e-3)

#: Default geometry settings of the inversion (small table: speed).
DEFAULT_GEOMETRY = {"n": 121, "y_max": 0.008}


class InversionResult(NamedTuple):
    """Result of `invert_tread` (leading batch axis when several targets are given).

    Attributes:
        profile: the optimised wheel `Profile` (batched ``z`` for several targets).
        control_points: the tread offsets [m] at the equally spaced zone knots.
        conicity: λ at the target amplitudes for the optimised profile.
        rms: [Loco-hunting] eq. (1) error of the optimised profile.
        history: RMS error after each LM iteration (index 0: the start),
            shape (iterations + 1,) (or (batch, iterations + 1)).
        converged: ``rms < tolerance``.
        start_index: index of the chosen start in the candidate list (the
            target's index with ``construct=True``).
        start_rms: RMS error of the chosen start (before optimisation).
        evaluations: conicity-function evaluations per target (start scan excluded).
        seconds: wall time of the whole call (compilation included).
        geometry_kwargs: the `geometry` settings used (``wheel_zone`` made
            explicit); ``equivalent_conicity(geometry(profile, rail,
            **geometry_kwargs), amplitudes)`` reproduces ``conicity``.
        start: the start wheel(s) of the LM stage (the constructed treads with
            ``construct=True``); ``profile == perturb(start, control_points, zone)``.
        zone: the `perturb` zone [m] of the control points.
    """

    profile: Profile
    control_points: Array
    conicity: Array
    rms: Array
    history: Array
    converged: Array
    start_index: Array
    start_rms: Array
    evaluations: int
    seconds: float
    geometry_kwargs: dict
    start: Profile
    zone: tuple


def conicity_class_targets(c3: float = 0.4, small: float = 0.25, large: float = 0.12) -> dict[str, np.ndarray]:
    """Target conicity functions of the six [Loco-hunting] classes (Table 2) at `CONICITY_CLASS_AMPLITUDES`.

    Each has λ(3 mm) = ``c3``; below 3 mm the conicity is raised (H), kept (M)
    or lowered (L) by the fraction ``small`` (full at 0.5 mm, linear to 0 at
    3 mm), above 3 mm raised (H) or lowered (L) by ``large`` (linear from 0 at
    3 mm to full at 6 mm).  With the defaults the class margins of the target
    curves are Cs3 ≈ C3·(1 ± 0.11) and Cg3 ≈ C3·(1 ± 0.07) against the
    thresholds 0.95/1.05·C3 and C3, so `characterise` of a matching profile
    gives the intended class (tested in tests/test_inversion.py).
    """
    amps_mm = np.asarray(CONICITY_CLASS_AMPLITUDES) * 1e3
    below = np.clip((3.0 - amps_mm) / 2.5, 0.0, 1.0)
    above = np.clip((amps_mm - 3.0) / 3.0, 0.0, 1.0)
    s_factor = {"H": 1.0, "M": 0.0, "L": -1.0}
    g_factor = {"H": 1.0, "L": -1.0}
    out = {}
    for cs in "HML":
        for cg in "HL":
            lam = c3 * (1.0 + s_factor[cs] * small * below + g_factor[cg] * large * above)
            out[cs + cg] = lam
    return out


def default_starts(wheel: Profile | None = None) -> list[Profile]:
    """Candidate start profiles: ``wheel`` (default `s1002()`) and 60 hollow-worn variants.

    Hollow depth 0.4, 0.6, 0.8, 1.0 mm × width 50, 60, 70 mm × centre 0, 3, 6,
    9, 12 mm (`hollow_wear`).  On UIC60 1:40 these span C3 ≈ 0.2 … 0.5.
    """
    if wheel is None:
        from jaxrail.contact.standard_profiles import s1002

        wheel = s1002()
    out = [wheel]
    for d in (0.4e-3, 0.6e-3, 0.8e-3, 1.0e-3):
        for w in (0.05, 0.06, 0.07):
            for c in (0.0, 0.003, 0.006, 0.009, 0.012):
                out.append(hollow_wear(wheel, d, w, c, name=f"{wheel.name} hollow d={d * 1e3:.1f}mm "
                                                            f"w={w * 1e3:.0f}mm c={c * 1e3:.0f}mm"))
    return out


def _basis(y: np.ndarray, zone, k: int) -> np.ndarray:
    """(len(y), k) matrix: `perturbation` of unit control point j (linear in the control points)."""
    eye = np.eye(k)
    return np.stack([np.asarray(perturbation(jnp.asarray(y), eye[j], zone)) for j in range(k)], axis=1)


# ----------------------------------------------------------------- direct construction
def _np_spline(x: np.ndarray, v: np.ndarray):
    """(x, v, m) of the natural cubic spline through (x, v) (NumPy arrays; same formulas as jaxrail._spline)."""
    from jaxrail._spline import natural_second_derivatives

    x, v = np.asarray(x, np.float64), np.asarray(v, np.float64)
    return x, v, np.asarray(natural_second_derivatives(jnp.asarray(x), jnp.asarray(v)))


def _np_eval(sp, q):
    """Value and slope of a `_np_spline` at q (linear extrapolation outside the knots)."""
    x, v, m = sp
    q = np.asarray(q, np.float64)
    qc = np.clip(q, x[0], x[-1])
    i = np.clip(np.searchsorted(x, qc, side="right") - 1, 0, x.size - 2)
    h = x[i + 1] - x[i]
    t = (qc - x[i]) / h
    u = 1.0 - t
    val = u * v[i] + t * v[i + 1] + h * h / 6.0 * ((u**3 - u) * m[i] + (t**3 - t) * m[i + 1])
    d1 = (v[i + 1] - v[i]) / h + h / 6.0 * (-(3.0 * u * u - 1.0) * m[i] + (3.0 * t * t - 1.0) * m[i + 1])
    return val + d1 * (q - qc), d1


def _rail_frame(rail: Profile, gkw: dict):
    """Canted rail spline (NumPy), rail origin ``yr`` and wheel origin ``Yw`` as `geometry` places them."""
    from jaxrail.contact.geometry import _Pts, _gauge_point, _prepare_rail, _trim_rail

    cant = gkw.get("cant", 1.0 / 40.0)
    depth = gkw.get("gauge_depth", 0.014)
    rail_origin = gkw.get("rail_origin")
    rt = _trim_rail(rail, cant, depth, "rail", rail_origin is None)
    spl, _ = _prepare_rail(_Pts(rt.y, rt.z), jnp.asarray(cant, float), jnp.asarray(rt.cant_included, float))
    if rail_origin is None:
        yr = 0.5 * float(gkw.get("gauge", 1.435)) - float(_gauge_point(spl, depth))
    else:
        yr = float(rail_origin)
    yw = 0.5 * float(gkw.get("flange_back", 1.360)) + float(gkw.get("tape_offset", 0.070))
    return (np.asarray(spl.x), np.asarray(spl.y), np.asarray(spl.m)), yr, yw


def _construct_flange_side(wheel: Profile, rail_frame, r0: float, s0: float, y_nodes: np.ndarray,
                           g: np.ndarray, roll: np.ndarray, *, n_steps: int, min_slope: float) -> np.ndarray:
    """Wheel heights whose left-wheel contact gives the radius increase ``g(y)`` for y >= 0.

    Left wheel, wheelset shifted by y >= 0 toward its flange, with the roll
    ``roll(y)`` of the previous table.  The contact point s(y) on the wheel
    obeys the tangency condition (wheel slope in the track frame = rail slope
    at the rail point u below it) and the radius condition
    ``z_w(s(y)) = z_w(s0) - g(y)``; differentiating the latter,

        ds/dy = -g'(y) / z_w'(s),   z_w'(s) = tan(atan(z_r'(u)) - φ(y)),
        u = y + (Yw + s) cos φ - (z_w - r0) sin φ - y_r,

    integrated by RK4 from s(0) = s0 (the start's contact at y = 0).  The
    curve (s(y), z_w(s0) - g(y)) replaces the wheel between s(y_end) and s0;
    flange-ward of s(y_end) the start's flange is kept, shifted vertically to
    join it.  g' is floored at ``min_slope`` so that s(y) is monotone.
    """
    rail_sp, yr, yw = rail_frame
    gs = _np_spline(y_nodes, g)
    ps = _np_spline(y_nodes, roll)
    wy, wz = np.asarray(wheel.y, np.float64), np.asarray(wheel.z, np.float64)
    ws = _np_spline(wy, wz)
    z0 = float(_np_eval(ws, s0)[0])

    def rhs(y, s):
        gv, gp = _np_eval(gs, y)
        ph = _np_eval(ps, y)[0]
        u = y + (yw + s) * np.cos(ph) - (z0 - gv - r0) * np.sin(ph) - yr
        slope = np.tan(np.arctan(_np_eval(rail_sp, u)[1]) - ph)
        return -max(float(gp), min_slope) / max(float(slope), 1e-3)

    y_end = float(y_nodes[-1])
    h = y_end / n_steps
    ys = np.linspace(0.0, y_end, n_steps + 1)
    s = np.empty(n_steps + 1)
    s[0] = s0
    for i in range(n_steps):
        y, si = ys[i], s[i]
        k1 = rhs(y, si)
        k2 = rhs(y + 0.5 * h, si + 0.5 * h * k1)
        k3 = rhs(y + 0.5 * h, si + 0.5 * h * k2)
        k4 = rhs(y + h, si + h * k3)
        s[i + 1] = si + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    zc = z0 - _np_eval(gs, ys)[0]
    s_inc, z_inc = s[::-1], zc[::-1]                    # increasing s (flange side first)
    out = wz.copy()
    inside = (wy >= s_inc[0]) & (wy <= s0)
    out[inside] = np.interp(wy[inside], s_inc, z_inc)
    below = wy < s_inc[0]
    out[below] = wz[below] + (z_inc[0] - float(_np_eval(ws, s_inc[0])[0]))
    return out


def construct_tread(
    target: ArrayLike,
    start: Profile | None = None,
    rail: Profile | None = None,
    *,
    amplitudes: ArrayLike = CONICITY_CLASS_AMPLITUDES,
    iterations: int = 3,
    geometry_kwargs: dict | None = None,
    conicity_kwargs: dict | None = None,
    n_steps: int = 2000,
    min_slope: float = 0.02,
    evaluator=None,
) -> tuple[Profile, float, Array]:
    """Build a tread directly from a target conicity function (no optimiser).

    1. ``Δr_target(y)`` = `ContactTable.from_conicity_function` of the target on
       the table grid (EN 15302 conicity of that Δr matches the target to ~1e-4).
    2. Only the odd part of r_left(y) is fixed by Δr; the even part is chosen so
       that the field side (y < 0 for the left wheel) keeps the start's tread:
       ``r_left(y) = Δr_target(y) + r_right_start(y)`` for y >= 0.
    3. The flange side of the tread (from the start's tape contact point to the
       flange root) is rebuilt so that its left-wheel contact reproduces that
       r_left(y) exactly on the given rail, with the start's wheelset roll
       (`_construct_flange_side`; a conformal, hollow-worn-like tread results).
    4. ``iterations - 1`` fixed-point corrections ``Δr_design += Δr_target -
       Δr_actual`` (|y| <= largest amplitude + 0.5 mm), each with the roll and
       field-side radii of the latest table; the iterate with the lowest
       [Loco-hunting] RMS is returned.

    Args:
        target: λ at ``amplitudes``, shape (m,).
        start: wheel whose flange and field-side tread are kept (default `s1002()`).
        rail: rail (default `uic60()`).
        amplitudes: amplitudes [m] of ``target``.
        iterations: construction passes (>= 1).
        geometry_kwargs: `geometry` settings (default ``n=121, y_max=0.008``); must
            give an odd ``n`` (a node at y = 0).
        conicity_kwargs: passed to `equivalent_conicity`.
        n_steps: RK4 steps of the contact-path ODE over [0, y_max].
        min_slope: floor of dr_left/dy in the construction (keeps s(y) monotone).
        evaluator: optional ``z -> (delta_r, r_right, roll, wheel_contact_left, λ)``
            (NumPy arrays) replacing the unbatched `geometry` + `equivalent_conicity`
            calls with the same settings (`invert_tread` passes its compiled,
            batched evaluator so that only one geometry compilation is needed).

    Returns:
        ``(profile, rms, conicity)`` of the best pass (same ``y`` points as ``start``).
    """
    if start is None:
        from jaxrail.contact.standard_profiles import s1002

        start = s1002()
    if rail is None:
        from jaxrail.contact.standard_profiles import uic60

        rail = uic60()
    gkw = dict(DEFAULT_GEOMETRY)
    gkw.update(geometry_kwargs or {})
    ckw = dict(conicity_kwargs or {})
    tgt = np.asarray(target, np.float64)
    amps = jnp.asarray(amplitudes, jnp.result_type(float))
    if tgt.shape != amps.shape:
        raise ValueError(f"construct_tread: target has shape {tgt.shape}, amplitudes {amps.shape}")
    if evaluator is None:
        def evaluator(z):
            t = geometry(start.replace(z=jnp.asarray(z, start.z.dtype)), rail, **gkw)
            lam_ = equivalent_conicity(t, amps, **ckw)
            return tuple(np.asarray(a) for a in (t.delta_r, t.r_right, t.roll, t.wheel_contact_left, lam_))

    def batched(zs):
        return [np.stack(a) for a in zip(*(evaluator(z) for z in zs))]

    profs, rms, lam = _construct_batch(tgt[None], start, rail, amps, iterations, gkw, batched,
                                       n_steps=n_steps, min_slope=min_slope)
    return profs[0], float(rms[0]), jnp.asarray(lam[0])


def _construct_batch(tgt: np.ndarray, start: Profile, rail: Profile, amps: Array, iterations: int, gkw: dict,
                     evaluate_all, *, n_steps: int = 2000, min_slope: float = 0.02):
    """`construct_tread` for targets ``tgt`` (n_t, m); ``evaluate_all`` maps z (n_t, npts) to the
    table arrays (delta_r, r_right, roll, wheel_contact_left, λ), each with a leading n_t axis."""
    from jaxrail.contact.table import ContactTable

    if gkw["n"] % 2 != 1:
        raise ValueError("construct_tread: geometry_kwargs['n'] must be odd (a table node at y = 0)")
    if iterations < 1:
        raise ValueError("construct_tread: iterations must be >= 1")
    n_t = tgt.shape[0]
    frame = _rail_frame(rail, gkw)
    dr_tgt = np.stack([np.asarray(ContactTable.from_conicity_function(
        amps, jnp.asarray(t), y_max=gkw["y_max"], n=gkw["n"]).delta_r) for t in tgt])
    y = np.linspace(-gkw["y_max"], gkw["y_max"], gkw["n"])
    i0 = gkw["n"] // 2
    pos = y >= -1e-15
    near = np.abs(y) <= float(np.max(np.asarray(amps))) + 5e-4
    r0 = float(np.asarray(gkw.get("r0", 0.460)))
    dr_act, r_right, roll, s_left, _ = evaluate_all(np.repeat(np.asarray(start.z)[None], n_t, axis=0))
    dr_des = dr_tgt.copy()
    best_rms = np.full(n_t, np.inf)
    best_z = np.repeat(np.asarray(start.z)[None], n_t, axis=0)
    best_lam = np.full(tgt.shape, np.nan)
    for _ in range(iterations):
        zs = np.stack([
            _construct_flange_side(start, frame, r0, float(s_left[t, i0]), y[pos],
                                   dr_des[t, pos] + r_right[t, pos] - r_right[t, i0], roll[t, pos],
                                   n_steps=n_steps, min_slope=min_slope)
            for t in range(n_t)])
        dr_act, r_right, roll, s_left, lam = evaluate_all(zs)
        rms = np.sqrt(np.mean((lam - tgt) ** 2, axis=-1))
        better = np.isfinite(rms) & (rms < best_rms)
        best_rms[better], best_z[better], best_lam[better] = rms[better], zs[better], lam[better]
        dr_des = dr_des + np.where(near, dr_tgt - dr_act, 0.0)
    profs = [start.replace(z=jnp.asarray(z, start.z.dtype), name=f"{start.name} constructed") for z in best_z]
    return profs, best_rms, best_lam


def invert_tread(
    target: ArrayLike,
    start: Profile | Sequence[Profile] | None = None,
    rail: Profile | None = None,
    *,
    amplitudes: ArrayLike = CONICITY_CLASS_AMPLITUDES,
    construct: bool = True,
    construct_iterations: int = 3,
    zone: tuple[float, float] | None = None,
    n_control: int | None = None,
    max_iter: int = 40,
    tolerance: float = 0.005,
    stop_at: float | None = None,
    jacobian: str = "fd",
    fd_step: float | None = None,
    max_step: float | None = None,
    bound: float | None = None,
    geometry_kwargs: dict | None = None,
    conicity_kwargs: dict | None = None,
    verbose: bool = False,
) -> InversionResult:
    """Fit the tread of a start wheel so that its conicity function matches ``target``.

    Args:
        target: λ at ``amplitudes``, shape (m,), or (batch, m) for several targets
            optimised together (one compiled, batched evaluation).
        start: start wheel `Profile`, or (``construct=False`` only) a sequence
            of candidates on the same ``y`` points (each target starts from
            the one with the lowest RMS).  Default: `s1002()` with
            ``construct=True``, `default_starts()` (S1002 and hollow-worn
            S1002) with ``construct=False``.
        rail: rail profile (default `uic60()`).
        amplitudes: amplitudes [m] of the target values ([Loco-hunting] default).
        construct: build each target's start by `construct_tread` from the
            start wheel (default; the flange side of the tread is rebuilt from
            the target's Δr), then polish by LM.  ``False``: the older path,
            LM from the best of the candidate starts.
        construct_iterations: passes of `construct_tread`.
        zone: lateral tread zone of the wheel [m] that LM modifies (`perturb`);
            default (-0.040, 0.0) with ``construct`` (the rebuilt flange side),
            else (-0.020, 0.030).
        n_control: number of equally spaced control points in the zone
            (default 8 with ``construct``, else 6 as [Loco-hunting]).
        max_iter: Levenberg–Marquardt iterations at most.
        tolerance: RMS error below which ``converged`` is set (0.005 as [Loco-hunting]'s task).
        stop_at: stop once every target's RMS is below this (default ``tolerance / 2``).
        jacobian: ``"fd"`` (forward differences, default; see module doc) or
            ``"forward"`` (`jax.jacfwd` through the implicit contact derivative).
        fd_step: difference step [mm] of the control points (default 0.005
            with ``construct``, else 0.02).
        max_step: largest change of a control point per iteration [mm]
            (default 0.05 with ``construct``, else 0.3).
        bound: control points are kept within ±``bound`` [mm] (default 0.5
            with ``construct``, else 2).
        geometry_kwargs: passed to `geometry` (default ``n=121, y_max=0.008``;
            the rail placement defaults: gauge 1.435, cant 1/40).
        conicity_kwargs: passed to `equivalent_conicity`.
        verbose: print the RMS per iteration.

    Returns:
        `InversionResult`; ``profile`` is ``perturb(result.start, control_points, zone)``.
    """
    t_start = time.perf_counter()
    if rail is None:
        from jaxrail.contact.standard_profiles import uic60

        rail = uic60()
    if jacobian not in ("fd", "forward"):
        raise ValueError(f"invert_tread: jacobian must be 'fd' or 'forward', got {jacobian!r}")
    if construct:
        if start is not None and not isinstance(start, Profile):
            raise ValueError("invert_tread: construct=True needs one start Profile (or None)")
        if start is None:
            from jaxrail.contact.standard_profiles import s1002

            start = s1002()
        if start.kind != "wheel":
            raise ValueError("invert_tread: start profiles must be wheel profiles")
    zone = ((-0.040, 0.0) if construct else (-0.020, 0.030)) if zone is None else zone
    n_control = (8 if construct else 6) if n_control is None else n_control
    fd_step = (0.005 if construct else 0.02) if fd_step is None else fd_step
    max_step = (0.05 if construct else 0.3) if max_step is None else max_step
    bound = (0.5 if construct else 2.0) if bound is None else bound
    if construct:
        starts = [start]
    else:
        starts = default_starts() if start is None else ([start] if isinstance(start, Profile) else list(start))
    if not starts:
        raise ValueError("invert_tread: empty list of start profiles")
    for s in starts:
        if s.kind != "wheel":
            raise ValueError("invert_tread: start profiles must be wheel profiles")
        if s.y.shape != starts[0].y.shape or not np.array_equal(np.asarray(s.y), np.asarray(starts[0].y)):
            raise ValueError("invert_tread: all start candidates must share the same y points")
    dtype = jnp.result_type(float)
    tgt = np.asarray(target, dtype=np.float64)
    single = tgt.ndim == 1
    tgt = np.atleast_2d(tgt)
    amps = jnp.asarray(amplitudes, dtype=dtype)
    n_t, m = tgt.shape
    if m != amps.shape[0]:
        raise ValueError(f"invert_tread: target has {m} values but {amps.shape[0]} amplitudes")
    k = int(n_control)
    stop_at = 0.5 * tolerance if stop_at is None else float(stop_at)
    gkw = dict(DEFAULT_GEOMETRY)
    gkw.update(geometry_kwargs or {})
    if gkw.get("wheel_zone") is None:
        # geometry's own default (flange tip - 1 mm ... last point - 2 mm) made explicit: with a
        # traced profile (the batched evaluation) geometry would size its candidate grid
        # differently, and a fresh unbatched call on the result must see the same grid.
        y_s, z_s = np.asarray(starts[0].y), np.asarray(starts[0].z)
        gkw["wheel_zone"] = (float(max(y_s[np.argmin(z_s)] - 1e-3, y_s[0] + 1e-3)), float(y_s[-1] - 2e-3))
    ckw = dict(conicity_kwargs or {})

    y = np.asarray(starts[0].y)
    z_starts = np.stack([np.asarray(s.z) for s in starts])
    B = _basis(y, zone, k) * 1e-3                      # control points in mm -> z offset in m
    template = starts[0]

    def lam_of_z(z):
        return equivalent_conicity(geometry(template.replace(z=z), rail, **gkw), amps, **ckw)

    def table_of_z(z):
        t = geometry(template.replace(z=z), rail, **gkw)
        return t.delta_r, t.r_right, t.roll, t.wheel_contact_left, equivalent_conicity(t, amps, **ckw)

    # one compiled batched evaluator of fixed batch size, used for the construction, the start
    # scan and the LM (one geometry compilation in all)
    batch = n_t * (k + 1)
    table_batch = jax.jit(jax.vmap(table_of_z))

    def evaluate_all(zs: np.ndarray):
        outs = []
        for i in range(0, len(zs), batch):
            chunk = zs[i:i + batch]
            pad = batch - len(chunk)
            if pad:
                chunk = np.concatenate([chunk, np.repeat(chunk[-1:], pad, axis=0)])
            outs.append([np.asarray(a)[:batch - pad] for a in table_batch(jnp.asarray(chunk, dtype))])
        return [np.concatenate([o[j] for o in outs]) for j in range(5)]

    def evaluate(zs: np.ndarray) -> np.ndarray:
        return evaluate_all(zs)[4]

    # ---- start selection
    if construct:
        # one constructed start per target (same y points as the start wheel)
        built = _construct_batch(tgt, template, rail, amps, construct_iterations, gkw, evaluate_all)[0]
        z_starts = np.stack([np.asarray(b.z) for b in built])
        idx = np.arange(n_t)
        start_names = [b.name for b in built]
    else:
        start_names = [s_.name for s_ in starts]
    lam_starts = evaluate(z_starts)
    rms_starts = np.sqrt(np.mean((lam_starts[None, :, :] - tgt[:, None, :]) ** 2, axis=-1))
    rms_starts = np.where(np.isfinite(rms_starts), rms_starts, np.inf)
    if not construct:
        idx = np.argmin(rms_starts, axis=1)
    z0 = z_starts[idx]                                 # (n_t, npts)
    evals = 0

    if jacobian == "forward":
        jac_fn = jax.jit(jax.vmap(jax.jacfwd(lambda x, z: lam_of_z(z + jnp.asarray(B, dtype) @ x))))

    def res_and_jac(x):
        """Residuals (n_t, m) and Jacobians (n_t, m, k) at control points x (n_t, k) [mm]."""
        if jacobian == "fd":
            xs = x[:, None, :] + np.concatenate([np.zeros((1, k)), fd_step * np.eye(k)])[None]  # (n_t, k+1, k)
            zs = z0[:, None, :] + np.einsum("pk,tjk->tjp", B, xs)
            lam = evaluate(zs.reshape(-1, zs.shape[-1])).reshape(n_t, k + 1, m)
            J = np.swapaxes((lam[:, 1:] - lam[:, :1]) / fd_step, 1, 2)
            return lam[:, 0] - tgt, J
        zs = z0 + x @ B.T
        lam = evaluate(zs)
        J = np.array(jac_fn(jnp.asarray(x, dtype), jnp.asarray(z0, dtype)))  # writable copy
        return np.array(lam - tgt), J

    def rms_of(r):
        v = np.sqrt(np.mean(r**2, axis=-1))
        return np.where(np.isfinite(v), v, np.inf)

    x = np.zeros((n_t, k))
    r, J = res_and_jac(x)
    evals += k + 1 if jacobian == "fd" else 1
    f = rms_of(r)
    mu = np.full(n_t, 1e-2)
    hist = [f.copy()]
    active = f >= stop_at
    for it in range(max_iter):
        if not active.any():
            break
        dx = np.zeros_like(x)
        for t in np.nonzero(active)[0]:
            JtJ = J[t].T @ J[t]
            g = J[t].T @ r[t]
            scale = np.maximum(np.diag(JtJ), 1e-6 * max(np.max(np.diag(JtJ)), 1e-12))
            d = -np.linalg.solve(JtJ + mu[t] * np.diag(scale) + 1e-9 * np.eye(k), g)
            nrm = np.max(np.abs(d))
            dx[t] = d * min(1.0, max_step / nrm) if nrm > 0 else d
        x_try = np.clip(x + dx, -bound, bound)
        r_try, J_try = res_and_jac(x_try)
        evals += k + 1 if jacobian == "fd" else 1
        f_try = rms_of(r_try)
        ok = active & (f_try < f)
        x[ok], r[ok], J[ok], f[ok] = x_try[ok], r_try[ok], J_try[ok], f_try[ok]
        mu = np.where(ok, np.maximum(mu / 3.0, 1e-7), np.where(active, np.minimum(mu * 4.0, 1e7), mu))
        # a target whose damping has exploded is stuck: stop spending on it
        active = (f >= stop_at) & (mu < 1e7)
        hist.append(f.copy())
        if verbose:
            print(f"invert_tread: iteration {it + 1}: rms = {np.array2string(f, precision=4)}")

    cp = jnp.asarray(x * 1e-3, dtype)
    prof_z = jnp.asarray(z0 + x @ B.T, dtype)
    lam = evaluate(np.asarray(prof_z))
    err = np.sqrt(np.mean((lam - tgt) ** 2, axis=-1))
    history = np.stack(hist, axis=-1)                   # (n_t, iterations + 1)
    names = [f"{start_names[i]} inverted" for i in idx]
    zone_used = (float(zone[0]), float(zone[1]))
    if single:
        prof = template.replace(z=prof_z[0], name=names[0])
        st = template.replace(z=jnp.asarray(z0[0], dtype), name=start_names[idx[0]])
        return InversionResult(prof, cp[0], jnp.asarray(lam[0]), jnp.asarray(err[0]), jnp.asarray(history[0]),
                               jnp.asarray(err[0] < tolerance), jnp.asarray(idx[0]), jnp.asarray(rms_starts[0, idx[0]]),
                               evals, time.perf_counter() - t_start, gkw, st, zone_used)
    prof = template.replace(z=prof_z, name="inverted treads")
    st = template.replace(z=jnp.asarray(z0, dtype), name="inversion starts")
    return InversionResult(prof, cp, jnp.asarray(lam), jnp.asarray(err), jnp.asarray(history),
                           jnp.asarray(err < tolerance), jnp.asarray(idx),
                           jnp.asarray(rms_starts[np.arange(n_t), idx]), evals, time.perf_counter() - t_start,
                           gkw, st, zone_used)
