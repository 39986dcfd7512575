"""Differentiable wheel-tread modifiers: `hollow_wear`, `perturb`, and the [Zhang2025] wear series.

Both modifiers keep the profile's ``y`` points and change only ``z`` (wheel
convention ``z = r_nominal - r``: removing material raises ``z``).  They are
pure ``jax.numpy`` functions of the arrays involved, so they are ``jit``-,
``vmap``- and ``grad``-safe in every numerical argument; e.g. 1000 hollow-worn
variants are ``jax.vmap(lambda d: hollow_wear(w, d, 0.04))(depths)``.

Hollow wear
-----------
``hollow_wear(wheel, depth, width, centre)`` removes material

    Δz(y) = depth · b((y - centre) / (width / 2)),
    b(u) = exp(1 - 1 / (1 - u²)) for |u| < 1, 0 otherwise,

the standard C∞ compact bump normalised to b(0) = 1.  So ``depth`` is the
largest radius reduction (at ``y = centre``), ``width`` the full lateral extent
of the worn zone (outside it the profile is untouched) and the worn profile is
C∞ wherever the original is.  Removing a bump from the conical S1002 tread
makes it hollow: the unworn tread just outboard of the wear zone becomes a
"false flange".  ``depth = 0`` returns the profile bit for bit.

[Zhang2025] (Zhang et al., Appl. Sci. 15 (2025) 4060, §2.1, Table 1) characterises
worn treads by three numbers: the wear width, the **wear depth H** — the
radius loss at the tape circle (70 mm from the flange back, ``y = 0``) — and
the **hollow depth h** — the height of the false flange's crest A (largest
radius outboard of the hollow) over the hollow's bottom B (smallest radius).
Because the bump need not be centred on the tape circle, H ≤ ``depth`` in
general; `hollow_metrics` measures (H, h, max removed depth) of a worn
profile, and `hollow_wear_series` gives (depth, width, centre) for rows
W1–W5, fitted once on S1002 so that H and h match Table 1 (within 2 µm,
tested).  Table 1's wear width is read as the zone where more than 10 % of the
largest depth is removed, so the bump support is 1.198 × that width
(`HOLLOW_WEAR_WIDTH_FACTOR`); the fitted centres lie 2.5–6.7 mm outboard of the
tape circle.  With the support equal to the table width no centre reproduces
h on S1002 for W3–W5 (the hollows come out 30–45 % too deep).

Tread perturbation
------------------
``perturb(profile, control_points, zone=(y0, y1))`` adds a cubic spline
through k equally spaced knots strictly inside the zone (the zone split into
k + 1 equal intervals), taking the values ``control_points`` [m] there and 0
with **zero slope** at both zone ends (clamped spline), and 0 outside.  The
perturbation is C2 inside the zone and C1 across its ends; it is linear in
the control points (the tread inversion's optimisation variables).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxrail.contact.profile import Profile

#: default centre of the hollow-wear bump [m]: the tape circle.
DEFAULT_CENTRE = 0.0


def bump(u: ArrayLike) -> Array:
    """C∞ compact bump b(u) = exp(1 - 1/(1 - u²)) on |u| < 1, 0 elsewhere; b(0) = 1.

    NaN-free in value and gradient everywhere (the branch is evaluated at a
    safe argument outside the support).
    """
    u = jnp.asarray(u)
    inside = jnp.abs(u) < 1.0
    u_safe = jnp.where(inside, u, 0.0)
    return jnp.where(inside, jnp.exp(1.0 - 1.0 / (1.0 - u_safe**2)), 0.0)


def wear_shape(y: ArrayLike, depth: ArrayLike, width: ArrayLike, centre: ArrayLike = DEFAULT_CENTRE) -> Array:
    """Radius reduction Δz(y) [m] of `hollow_wear` at lateral positions y [m]."""
    y = jnp.asarray(y)
    half = 0.5 * jnp.asarray(width, dtype=y.dtype)
    # width = 0 means no wear; keep the division finite
    half_safe = jnp.where(half > 0, half, 1.0)
    return jnp.where(half > 0, depth * bump((y - centre) / half_safe), 0.0)


def hollow_wear(wheel: Profile, depth: ArrayLike, width: ArrayLike, centre: ArrayLike = DEFAULT_CENTRE,
                name: str | None = None) -> Profile:
    """A hollow-worn copy of ``wheel``: material removed in a smooth bump on the tread.

    Args:
        wheel: a wheel `Profile` (tape-circle origin, z = r_nominal - r).
        depth: largest radius reduction [m] (at ``y = centre``), >= 0; 0 is the
            identity.  Negative values add material (allowed, e.g. for
            finite differences around 0).
        width: full lateral extent of the worn zone [m] (support of the bump).
        centre: lateral position of the deepest point [m]; default 0.0, the
            tape circle, where hollow wear concentrates ([Zhang2025] §2.1).
        name: label of the result (default: the wheel's name + " hollow").

    Returns:
        `Profile` on the same ``y`` points with ``z + Δz(y)`` (see module
        docstring).  Differentiable in ``depth``, ``width``, ``centre`` and the
        wheel's ``z``; C∞ in ``y``.

    Raises:
        ValueError: if ``wheel`` is not a wheel profile.
    """
    if wheel.kind != "wheel":
        raise ValueError(f"hollow_wear: needs a wheel profile, got kind={wheel.kind!r} ({wheel.name})")
    dz = wear_shape(wheel.y, depth, width, centre)
    return wheel.replace(z=wheel.z + dz, name=name or f"{wheel.name} hollow")


# ----------------------------------------------------------------- perturbation
def _clamped_spline_basis(yq: Array, y0, y1, k: int) -> Array:
    """(len(yq), k) matrix: value at yq of the clamped spline with unit value at knot j (zero ends)."""
    n = k + 2  # knots including both ends
    h = (y1 - y0) / (k + 1)
    # Knot second derivatives m = A^{-1} (6/h²) D v for unit vectors v (clamped ends, slope 0).
    A = np.diag(np.full(n, 4.0)) + np.diag(np.ones(n - 1), 1) + np.diag(np.ones(n - 1), -1)
    A[0, 0] = A[-1, -1] = 2.0
    D = np.zeros((n, n))
    D[0, :2] = (-1.0, 1.0)
    D[-1, -2:] = (1.0, -1.0)
    for i in range(1, n - 1):
        D[i, i - 1: i + 2] = (1.0, -2.0, 1.0)
    V = np.eye(n)[:, 1:-1]                          # knot values for each unit control point
    M_unit = np.linalg.solve(A, 6.0 * D @ V)        # times 1/h² below
    V, M = jnp.asarray(V, yq.dtype), jnp.asarray(M_unit, yq.dtype) / h**2
    t = (yq - y0) / h
    i = jnp.clip(jnp.floor(t).astype(jnp.int32), 0, n - 2)
    a = t - i                                       # local coordinate in [0, 1]
    b = 1.0 - a
    vi, vj, mi, mj = V[i], V[i + 1], M[i], M[i + 1]
    val = (b[:, None] * vi + a[:, None] * vj
           + (h**2 / 6.0) * ((b**3 - b)[:, None] * mi + (a**3 - a)[:, None] * mj))
    inside = (yq > y0) & (yq < y1)
    return jnp.where(inside[:, None], val, 0.0)


def perturbation(y: ArrayLike, control_points: ArrayLike, zone: tuple[float, float]) -> Array:
    """The `perturb` offset δz(y) [m] at lateral positions y [m]."""
    y = jnp.atleast_1d(jnp.asarray(y))
    c = jnp.asarray(control_points, dtype=jnp.result_type(y.dtype, float))
    if c.ndim != 1 or c.shape[0] < 1:
        raise ValueError(f"perturb: control_points must be a 1-D array of k >= 1 offsets, got shape {c.shape}")
    y0, y1 = zone
    if _concrete(y0) and _concrete(y1) and not float(y1) > float(y0):
        raise ValueError(f"perturb: zone must be (y0, y1) with y1 > y0, got {zone}")
    B = _clamped_spline_basis(y.reshape(-1).astype(c.dtype), y0, y1, c.shape[0])
    return (B @ c).reshape(y.shape)


def _concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def perturb(profile: Profile, control_points: ArrayLike, zone: tuple[float, float] = (-0.020, 0.040),
            name: str | None = None) -> Profile:
    """A copy of ``profile`` with a smooth spline offset added to ``z`` in a tread zone.

    Args:
        profile: wheel (or rail) `Profile`, unbatched.
        control_points: k vertical offsets [m] (positive = more ``z`` = smaller
            wheel radius) at the k equally spaced interior knots
            ``y0 + j (y1 - y0)/(k + 1)``, j = 1 … k.
        zone: (y0, y1) [m]; default (-0.020, 0.040), the S1002 tread from the
            flange root to the outer tread.  Zero offset and zero slope at both
            ends; no change outside.
        name: label of the result.

    Raises:
        ValueError: for a non-1-D or empty ``control_points`` or y1 <= y0.
    """
    dz = perturbation(profile.y, control_points, zone)
    return profile.replace(z=profile.z + dz, name=name or f"{profile.name} perturbed")


# ----------------------------------------------------------------- [Zhang2025]
#: [Zhang2025] Table 1: (label, wear width [m], wear depth H [m], hollow depth h [m]).
HOLLOW_WEAR_TABLE1 = (
    ("W1", 0.000, 0.00e-3, 0.00e-3),
    ("W2", 0.032, 0.32e-3, 0.17e-3),
    ("W3", 0.040, 0.61e-3, 0.31e-3),
    ("W4", 0.046, 0.96e-3, 0.52e-3),
    ("W5", 0.053, 1.26e-3, 0.64e-3),
)

#: (depth, width, centre) [m] for W1–W5 on the default `s1002()`, computed with
#: ``fit_hollow_wear_row(s1002(), *row[1:])`` (re-checked in tests/test_profiles.py).
_HOLLOW_WEAR_FIT = (
    (0.0, 0.0, 0.0),
    (0.000325503168, 0.038323850922, 0.002481105379),
    (0.000664958845, 0.047904813652, 0.006749962322),
    (0.001001725038, 0.055090535700, 0.005564504926),
    (0.001282292058, 0.063473878089, 0.004166513289),
)


def hollow_metrics(worn: Profile, reference: Profile, tread: tuple[float, float] = (-0.030, 0.060)) -> dict:
    """[Zhang2025]'s wear measures of a worn wheel against its unworn reference (NumPy, not traced).

    Returns a dict (metres):
        ``wear_depth`` H: radius loss at the tape circle y = 0, ``z_worn(0) - z_ref(0)``;
        ``hollow_depth`` h: largest rise of the radius outboard of a tread point,
        ``max_{y_B < y_A} r(y_A) - r(y_B)`` over the tread zone (0 for a new,
        outward-tapering tread);
        ``max_removed``: the largest radius loss anywhere;
        ``y_hollow`` (B) and ``y_crest`` (A) of the maximising pair.
    """
    y = np.linspace(*tread, 4001)
    zw = np.asarray(worn(y))
    zr = np.asarray(reference(y))
    H = float(np.asarray(worn(0.0)) - np.asarray(reference(0.0)))
    # r = r0 - z: rise of radius from B to A (A outboard) = z_B - z_A
    suffix_min = np.minimum.accumulate(zw[::-1])[::-1]
    rise = zw - suffix_min
    iB = int(np.argmax(rise))
    iA = iB + int(np.argmin(zw[iB:]))
    return {"wear_depth": H, "hollow_depth": float(rise[iB]), "max_removed": float(np.max(zw - zr)),
            "y_hollow": float(y[iB]), "y_crest": float(y[iA])}


def fit_hollow_wear_row(wheel: Profile, wear_width: float, wear_depth: float, hollow_depth: float,
                        width_factor: float | None = None, tol: float = 1e-9) -> tuple[float, float, float]:
    """(depth, width, centre) [m] of `hollow_wear` reproducing one [Zhang2025] Table 1 row on ``wheel``.

    The bump support is ``width = width_factor * wear_width`` (default
    `HOLLOW_WEAR_WIDTH_FACTOR`: Table 1's wear width read as the zone where more
    than 10 % of the largest depth is removed).  For each centre c >= 0 the
    depth follows from H exactly, ``depth = H / b(-c / (width/2))``; the
    centre is then found by bisection on the hollow depth h over
    0 <= c <= 0.4·width/2 (the outboard root).  NumPy-side, not traced.

    Raises:
        ValueError: if no centre in that range reproduces h.
    """
    if wear_width <= 0 or wear_depth <= 0:
        return 0.0, 0.0, DEFAULT_CENTRE
    width = (HOLLOW_WEAR_WIDTH_FACTOR if width_factor is None else width_factor) * wear_width
    half = 0.5 * width

    def params(c):
        return wear_depth / float(bump(-c / half)), c

    def g(c):
        d, _ = params(c)
        return hollow_metrics(hollow_wear(wheel, d, width, c), wheel)["hollow_depth"] - hollow_depth

    cs = np.linspace(0.0, 0.4 * half, 17)
    gs = [g(c) for c in cs]
    k = next((i for i in range(len(cs) - 1) if gs[i] * gs[i + 1] <= 0), None)
    if k is None:
        raise ValueError(f"fit_hollow_wear_row: no centre in [0, {0.4 * half:.4f}] m gives hollow depth "
                         f"{hollow_depth:.3e} m (range {min(gs) + hollow_depth:.3e} … {max(gs) + hollow_depth:.3e})")
    a, b, ga = cs[k], cs[k + 1], gs[k]
    while b - a > tol:
        m = 0.5 * (a + b)
        gm = g(m)
        if ga * gm <= 0:
            b = m
        else:
            a, ga = m, gm
    d, c = params(0.5 * (a + b))
    return float(d), float(width), float(c)


#: Support width of the bump per unit of Table 1 wear width: the C∞ bump exceeds
#: 10 % of its peak on |u| < sqrt(1 - 1/(1 + ln 10)) = 0.8349, so support = width / 0.8349.
HOLLOW_WEAR_WIDTH_FACTOR = float(1.0 / np.sqrt(1.0 - 1.0 / (1.0 + np.log(10.0))))


def hollow_wear_series(wheel: Profile | None = None, profiles: bool = False):
    """[Zhang2025] Table 1 (W1–W5) as `hollow_wear` parameters on S1002, or as worn profiles.

    Returns a list of five dicts ``{"label", "wear_width", "wear_depth",
    "hollow_depth", "depth", "width", "centre"}`` (metres; the first four from
    Table 1, the last three the `hollow_wear` arguments fitted on S1002 by
    `fit_hollow_wear_row`), or, with ``profiles=True``, the five worn `Profile`s
    of ``wheel`` (default `s1002()`).  [Zhang2025] uses an LMC tread, which is not
    available; on S1002 the fitted bumps reproduce H and h within 2 µm.
    Fitted for the default `s1002()` point set; for another wheel call
    `fit_hollow_wear_row` to refit.
    """
    rows = []
    for (label, W, H, h), (d, width, c) in zip(HOLLOW_WEAR_TABLE1, _HOLLOW_WEAR_FIT):
        rows.append({"label": label, "wear_width": W, "wear_depth": H, "hollow_depth": h,
                     "depth": d, "width": width, "centre": c})
    if not profiles:
        return rows
    if wheel is None:
        from jaxrail.contact.standard_profiles import s1002
        wheel = s1002()
    return [hollow_wear(wheel, r["depth"], r["width"], r["centre"], name=f"{wheel.name} {r['label']}") for r in rows]
