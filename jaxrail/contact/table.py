"""`ContactTable`: wheel/rail contact quantities as smooth functions of the
wheelset lateral shift y — what the vehicle model consumes.

A table holds arrays on a uniform y grid (SI units) and evaluates them between
the nodes with natural cubic splines (C2 in y, linear beyond the grid ends),
so ``table.at(y)`` is differentiable in y (and in the table's arrays) under
``jax.grad``/``jax.jacfwd``.  Across a node interval flagged as a contact-point
jump (``jump_left | jump_right``) the fields step by a monotone cubic Hermite
instead, and the splines on either side end naturally there: the table is C1
at those nodes and does not ring (a natural spline through the S1002/UIC60
jumps at y = ±0.18 mm reversed the slope of Δr at y = 0; see
`jaxrail._spline.stepped_second_derivatives`).  The one-sided second
derivatives are precomputed at construction (one tridiagonal solve per
field), so ``at`` costs O(1).

Sign conventions (see docs/conventions.md and docs/contact_geometry.md):

* ``y`` [m]: lateral shift of the wheelset relative to the track centre line,
  **positive to the left** (jaxrail axes: x forward, y left, z up).
* ``delta_r = r_left - r_right`` [m]: increases with y for a normal
  (positive-conicity) wheelset.  EN 15302 files use ``r_right - r_left``
  against a shift to the right; both describe the same function.
* ``contact_angle_left/right`` [rad]: inclination of the common tangent plane
  at the contact in the track frame, **positive when the contact normal
  (rail -> wheel) leans toward the track centre**, i.e. positive on the
  flange; about +1/40 on a new tread.
* ``roll`` [rad]: wheelset roll about +x, positive when the left wheel rises.
* ``z`` [m]: height of the axle centre above the rail-top plane minus the mean
  nominal radius.
* ``wheel_contact_*`` / ``rail_contact_*`` [m]: contact position in the local
  profile coordinates of `Profile` (positive toward the field side, wheel
  origin at the tape circle).
* ``y_contact_*`` [m]: lateral contact position in the track frame.
* ``curvature_wheel_*`` / ``curvature_rail_*`` [1/m]: transverse profile
  curvatures at the contact, **positive when the surface is convex toward the
  other body** (concave hollow-worn treads and flange roots are negative), as
  the Hertz ellipse needs.

Tabulated contact patch (optional ``patch``, a `ContactPatch`): per lateral shift and wheel,
the contact-ellipse semi-axes a (rolling direction) and b (lateral) [m] at the static
normal load N0 [N], Kalker's coefficients C11, C22, C23, C33 [-] and the static normal
penetration q0 [m], as other tools tabulate them (e.g. the RSGEO tables read by
`jaxrail.contact.load_rsgeo`).  When a table carries a patch, `jaxrail.VehicleModel` takes
a and b from it, scaled by (N/N0)^(1/3) (Hertz: the semi-axes grow with the cube root of the
load at fixed curvatures), and the creep coefficients from it, instead of computing the
Hertz ellipse from the curvatures and Kalker's coefficients from a/b in every evaluation.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from jaxrail._spline import stepped_second_derivatives

#: Fields interpolated by `ContactTable.at` (all float arrays on the y grid).
INTERPOLATED_FIELDS = (
    "delta_r", "r_left", "r_right", "contact_angle_left", "contact_angle_right", "roll", "z",
    "wheel_contact_left", "wheel_contact_right", "rail_contact_left", "rail_contact_right",
    "y_contact_left", "y_contact_right", "curvature_wheel_left", "curvature_wheel_right",
    "curvature_rail_left", "curvature_rail_right",
)


#: Fields of a tabulated contact patch (`ContactPatch`), left and right wheel.
PATCH_FIELDS = tuple(f"{q}_{side}" for q in ("a", "b", "c11", "c22", "c23", "c33", "normal_load", "penetration")
                     for side in ("left", "right"))


class PatchPoint(NamedTuple):
    """Tabulated contact-patch quantities at one lateral shift (or a batch); see `ContactPatch`."""

    a_left: Array
    a_right: Array
    b_left: Array
    b_right: Array
    c11_left: Array
    c11_right: Array
    c22_left: Array
    c22_right: Array
    c23_left: Array
    c23_right: Array
    c33_left: Array
    c33_right: Array
    normal_load_left: Array
    normal_load_right: Array
    penetration_left: Array
    penetration_right: Array


class ContactPatch(eqx.Module):
    """Contact-patch data tabulated on the y grid of a `ContactTable` (its ``patch``).

    Per wheel (``_left``/``_right``), shape (n,) or (..., n) for a batch:

    * ``a``, ``b`` [m]: semi-axes of the contact ellipse along the rolling direction and
      across it, at the static normal load ``normal_load``;
    * ``c11``, ``c22``, ``c23``, ``c33`` [-]: Kalker's linear creep coefficients
      (f11 = G a b C11, f22 = G a b C22, f23 = G (ab)^1.5 C23, f33 = G (ab)^2 C33);
    * ``normal_load`` N0 [N]: the static normal load the semi-axes belong to;
    * ``penetration`` q0 [m]: the static normal approach of wheel and rail at N0.

    Interpolated like the table's own fields (natural cubic splines, stepping across the
    table's jump intervals); ``spline_m`` holds the one-sided second derivatives.
    """

    a_left: Float[Array, " n"]
    a_right: Float[Array, " n"]
    b_left: Float[Array, " n"]
    b_right: Float[Array, " n"]
    c11_left: Float[Array, " n"]
    c11_right: Float[Array, " n"]
    c22_left: Float[Array, " n"]
    c22_right: Float[Array, " n"]
    c23_left: Float[Array, " n"]
    c23_right: Float[Array, " n"]
    c33_left: Float[Array, " n"]
    c33_right: Float[Array, " n"]
    normal_load_left: Float[Array, " n"]
    normal_load_right: Float[Array, " n"]
    penetration_left: Float[Array, " n"]
    penetration_right: Float[Array, " n"]
    spline_m: Float[Array, "k 2 n"]

    @classmethod
    def build(cls, y: Array, steps: Array, **fields: ArrayLike) -> "ContactPatch":
        """A patch on grid ``y`` from the `PATCH_FIELDS` arrays; ``steps`` (n - 1,) marks the
        jump intervals of the table.  ``ValueError`` naming the field for a missing, non-finite
        or out-of-range array (a, b, normal_load, penetration must be > 0; c11, c22 >= 0)."""
        missing = [f for f in PATCH_FIELDS if f not in fields]
        extra = [f for f in fields if f not in PATCH_FIELDS]
        if missing or extra:
            raise ValueError(f"ContactPatch: missing fields {missing}, unknown fields {extra}")
        arr = {k: jnp.broadcast_to(jnp.asarray(fields[k], dtype=y.dtype), y.shape) for k in PATCH_FIELDS}
        for k, v in arr.items():
            if not _concrete(v):
                continue
            vn = np.asarray(v)
            if not np.all(np.isfinite(vn)):
                raise ValueError(f"ContactPatch.{k} contains non-finite values")
            positive = k.startswith(("a_", "b_", "normal_load", "penetration"))
            if positive and not np.all(vn > 0):
                raise ValueError(f"ContactPatch.{k} must be > 0, got min {vn.min():.6g}")
            if k.startswith(("c11", "c22")) and not np.all(vn >= 0):
                raise ValueError(f"ContactPatch.{k} must be >= 0, got min {vn.min():.6g}")
        m = _second_derivatives(y, jnp.stack([arr[k] for k in PATCH_FIELDS]), steps)
        return cls(**arr, spline_m=m)

    def values(self) -> Array:
        """The fields stacked, shape (k, n) (or (..., k, n)), in `PATCH_FIELDS` order."""
        return jnp.stack([getattr(self, k) for k in PATCH_FIELDS], axis=-2)


class ContactPoint(NamedTuple):
    """Contact quantities at one lateral shift (or a batch of shifts); see `ContactTable`."""

    delta_r: Array
    r_left: Array
    r_right: Array
    contact_angle_left: Array
    contact_angle_right: Array
    roll: Array
    z: Array
    wheel_contact_left: Array
    wheel_contact_right: Array
    rail_contact_left: Array
    rail_contact_right: Array
    y_contact_left: Array
    y_contact_right: Array
    curvature_wheel_left: Array
    curvature_wheel_right: Array
    curvature_rail_left: Array
    curvature_rail_right: Array


class ContactTable(eqx.Module):
    """Contact geometry tabulated on a uniform grid of lateral shifts y.

    Build one with `jaxrail.contact.geometry` (from profiles),
    `ContactTable.from_conicity` (linear, constant conicity) or
    `ContactTable.from_conicity_function`.  All array fields have shape (n,)
    (or (..., n) for a batch produced under ``jax.vmap``).

    Diagnostic fields (not interpolated): ``two_point_left/right`` (a second
    contact within ``gap2_*`` <= tolerance), ``gap2_left/right`` [m] (vertical
    gap at the best secondary contact candidate), ``jump_left/right`` (the
    contact point jumps between node i and i+1 by more than the jump
    threshold), ``converged`` (the contact Newton solve met its tolerance).

    ``patch``: optional `ContactPatch` (tabulated semi-axes, Kalker coefficients, N0, q0;
    `jaxrail.contact.load_rsgeo`, `jaxrail.contact.tabulate_patch`), None otherwise.
    """

    y: Float[Array, " n"]
    delta_r: Float[Array, " n"]
    r_left: Float[Array, " n"]
    r_right: Float[Array, " n"]
    contact_angle_left: Float[Array, " n"]
    contact_angle_right: Float[Array, " n"]
    roll: Float[Array, " n"]
    z: Float[Array, " n"]
    wheel_contact_left: Float[Array, " n"]
    wheel_contact_right: Float[Array, " n"]
    rail_contact_left: Float[Array, " n"]
    rail_contact_right: Float[Array, " n"]
    y_contact_left: Float[Array, " n"]
    y_contact_right: Float[Array, " n"]
    curvature_wheel_left: Float[Array, " n"]
    curvature_wheel_right: Float[Array, " n"]
    curvature_rail_left: Float[Array, " n"]
    curvature_rail_right: Float[Array, " n"]
    gap2_left: Float[Array, " n"]
    gap2_right: Float[Array, " n"]
    two_point_left: Bool[Array, " n"]
    two_point_right: Bool[Array, " n"]
    jump_left: Bool[Array, " n"]
    jump_right: Bool[Array, " n"]
    converged: Bool[Array, " n"]
    r0_left: Float[Array, ""]
    r0_right: Float[Array, ""]
    spline_m: Float[Array, "k 2 n"]
    name: str = eqx.field(static=True, default="contact table")
    patch: ContactPatch | None = None

    def __check_init__(self):
        if not _concrete(self.y) or self.y.ndim != 1:
            return  # traced or batched: validated when built from concrete arrays
        yy = np.asarray(self.y)
        if yy.shape[0] < 4:
            raise ValueError(f"ContactTable.y needs at least 4 points, got {yy.shape[0]}")
        if not np.all(np.diff(yy) > 0):
            raise ValueError("ContactTable.y must be strictly increasing")

    # ----------------------------------------------------------------- build
    @classmethod
    def from_arrays(cls, y: ArrayLike, *, name: str = "contact table", r0_left: ArrayLike = 0.46,
                    r0_right: ArrayLike | None = None, patch: dict | None = None,
                    **fields: ArrayLike) -> "ContactTable":
        """Build a table from arrays on a uniform y grid; missing diagnostics default to False/inf.

        Required keyword arrays: every name in `INTERPOLATED_FIELDS`.  ``patch``: optional
        dict of the `PATCH_FIELDS` arrays (tabulated contact patch, see `ContactPatch`).
        """
        y = jnp.asarray(y, dtype=jnp.result_type(float))
        yn = np.asarray(y) if _concrete(y) else None
        if yn is not None and yn.ndim == 1 and yn.shape[0] > 2:
            steps = np.diff(yn)
            if not np.allclose(steps, steps[0], rtol=1e-6, atol=1e-12):
                raise ValueError("ContactTable.y must be a uniform grid")
        missing = [f for f in INTERPOLATED_FIELDS if f not in fields]
        if missing:
            raise ValueError(f"ContactTable.from_arrays is missing fields: {missing}")
        arr = {k: jnp.broadcast_to(jnp.asarray(v, dtype=y.dtype), y.shape) for k, v in fields.items()}
        for k, v in arr.items():
            if k in INTERPOLATED_FIELDS and _concrete(v) and not np.all(np.isfinite(np.asarray(v))):
                raise ValueError(f"ContactTable.{k} contains non-finite values")
        false = jnp.zeros(y.shape, bool)
        jump_left = jnp.asarray(fields.get("jump_left", false), bool)
        jump_right = jnp.asarray(fields.get("jump_right", false), bool)
        stacked = jnp.stack([arr[k] for k in INTERPOLATED_FIELDS])
        m = _second_derivatives(y, stacked, (jump_left | jump_right)[..., :-1])
        r0_left = jnp.asarray(r0_left, dtype=y.dtype)
        r0_right = r0_left if r0_right is None else jnp.asarray(r0_right, dtype=y.dtype)
        patch_mod = None if patch is None else ContactPatch.build(y, (jump_left | jump_right)[..., :-1], **patch)
        return cls(
            y=y, **{k: arr[k] for k in INTERPOLATED_FIELDS},
            gap2_left=arr.get("gap2_left", jnp.full(y.shape, jnp.inf, y.dtype)),
            gap2_right=arr.get("gap2_right", jnp.full(y.shape, jnp.inf, y.dtype)),
            two_point_left=jnp.asarray(fields.get("two_point_left", false), bool),
            two_point_right=jnp.asarray(fields.get("two_point_right", false), bool),
            jump_left=jump_left, jump_right=jump_right,
            converged=jnp.asarray(fields.get("converged", jnp.ones(y.shape, bool)), bool),
            r0_left=r0_left, r0_right=r0_right, spline_m=m, name=name, patch=patch_mod,
        )

    @classmethod
    def from_conicity(cls, lam: ArrayLike, *, r0: ArrayLike = 0.46, e0: ArrayLike = 0.7465,
                      contact_angle: ArrayLike | None = None, epsilon: ArrayLike = 0.0,
                      rail_curvature: ArrayLike = 1.0 / 0.300, y_max: float = 0.020, n: int = 81,
                      name: str | None = None) -> "ContactTable":
        """Linear contact of a coned wheelset with constant equivalent conicity ``lam``.

        Used by the linear studies of [EMU-wear] and [Li-yaw] (conicity 0.04 ... 0.41).
        With lateral shift y (left positive) and half contact distance ``e0``:

            r_left  = r0 + lam*y,   r_right = r0 - lam*y,   delta_r = 2*lam*y,
            roll    = lam*y/e0      (axle tilt from the radius difference),
            z       = epsilon*y^2/(2 e0)   (axle rise, consistent with the contact angles:
                      dz/dy = (tan d_l - tan d_r)/2, so the gravitational stiffness of a
                      constrained wheelset is W epsilon/e0),
            delta_l = delta0 + epsilon*y/e0,  delta_r = delta0 - epsilon*y/e0,

        where ``delta0 = contact_angle`` (default ``atan(lam)``, the cone angle)
        and ``epsilon`` is Wickens' contact-angle parameter (0 for knife-edge
        rails).  Contact points stay at the tape circle (wheel) and crown
        (rail); wheel curvature 0, rail curvature ``rail_curvature`` (1/m).
        ``lam`` and the other numbers are differentiable leaves.
        """
        lam = jnp.asarray(lam, dtype=jnp.result_type(float))
        if _concrete(lam) and not np.all(np.asarray(lam) >= 0):
            raise ValueError(f"ContactTable.from_conicity: lam must be >= 0, got {lam}")
        if _concrete(jnp.asarray(e0)) and not np.all(np.asarray(e0) > 0):
            raise ValueError("ContactTable.from_conicity: e0 must be > 0")
        y = jnp.linspace(-y_max, y_max, n, dtype=lam.dtype)
        delta0 = jnp.arctan(lam) if contact_angle is None else jnp.asarray(contact_angle, lam.dtype)
        zero = jnp.zeros_like(y)
        fields = dict(
            delta_r=2.0 * lam * y, r_left=r0 + lam * y, r_right=r0 - lam * y,
            contact_angle_left=delta0 + epsilon * y / e0, contact_angle_right=delta0 - epsilon * y / e0,
            roll=lam * y / e0, z=epsilon * y ** 2 / (2 * e0), wheel_contact_left=zero, wheel_contact_right=zero,
            rail_contact_left=zero, rail_contact_right=zero,
            y_contact_left=e0 + y, y_contact_right=-e0 + y,
            curvature_wheel_left=zero, curvature_wheel_right=zero,
            curvature_rail_left=zero + rail_curvature, curvature_rail_right=zero + rail_curvature,
        )
        label = name or (f"conicity {float(lam):.3f}" if _concrete(lam) and lam.ndim == 0 else "linear conicity")
        return cls.from_arrays(y, name=label, r0_left=r0, r0_right=r0, **fields)

    @classmethod
    def from_conicity_function(cls, amplitudes: ArrayLike, conicities: ArrayLike, *, r0: ArrayLike = 0.46,
                               e0: ArrayLike = 0.7465, y_max: float = 0.010, n: int = 201,
                               iterations: int = 6, name: str = "conicity function") -> "ContactTable":
        """A table whose EN 15302 conicity function matches ``conicities`` at ``amplitudes`` [m].

        Starts from the secant construction ``delta_r(y) = 2*lam(|y|)*y`` (lam
        interpolated by a natural cubic spline in the amplitude, constant
        beyond the given range) and applies ``iterations`` multiplicative
        corrections ``delta_r(y) <- delta_r(y) * lam_target(|y|)/lam_EN(|y|)``,
        which converge to the target for smooth conicity functions.  Radii
        and roll follow as in `from_conicity` with the local secant conicity.
        """
        from jaxrail._spline import CubicSpline
        from jaxrail.contact.conicity import equivalent_conicity

        amps = jnp.asarray(amplitudes, dtype=jnp.result_type(float))
        lams = jnp.asarray(conicities, dtype=amps.dtype)
        if amps.ndim != 1 or amps.shape != lams.shape or amps.shape[0] < 3:
            raise ValueError("from_conicity_function needs 1-D amplitudes and conicities of equal length >= 3")
        target = CubicSpline.fit(amps, lams)
        y = jnp.linspace(-y_max, y_max, n, dtype=amps.dtype)
        a_abs = jnp.clip(jnp.abs(y), amps[0], amps[-1])
        lam_y = target(a_abs)
        delta_r = 2.0 * lam_y * y
        mask = (jnp.abs(y) >= amps[0]) & (jnp.abs(y) <= min(float(amps[-1]), 0.9 * y_max))
        for _ in range(iterations):
            lam_en = equivalent_conicity((y, delta_r), jnp.where(mask, jnp.abs(y), amps[0]))
            ratio = jnp.where(mask & (lam_en > 1e-6), lam_y / jnp.where(lam_en > 1e-6, lam_en, 1.0), 1.0)
            delta_r = delta_r * ratio
        half = 0.5 * delta_r
        zero = jnp.zeros_like(y)
        lam_sec = jnp.where(jnp.abs(y) > 0, half / jnp.where(jnp.abs(y) > 0, y, 1.0), lam_y)
        fields = dict(
            delta_r=delta_r, r_left=r0 + half, r_right=r0 - half,
            contact_angle_left=jnp.arctan(lam_sec), contact_angle_right=jnp.arctan(lam_sec),
            roll=half / e0, z=zero, wheel_contact_left=zero, wheel_contact_right=zero,
            rail_contact_left=zero, rail_contact_right=zero, y_contact_left=e0 + y, y_contact_right=-e0 + y,
            curvature_wheel_left=zero, curvature_wheel_right=zero,
            curvature_rail_left=zero + 1.0 / 0.3, curvature_rail_right=zero + 1.0 / 0.3,
        )
        return cls.from_arrays(y, name=name, r0_left=r0, r0_right=r0, **fields)

    # ---------------------------------------------------------------- access
    @property
    def n(self) -> int:
        return self.y.shape[-1]

    @property
    def e0(self) -> Array:
        """Half the lateral distance between the two contact points at y = 0 [m]."""
        mid = self.at(0.0)
        return 0.5 * (mid.y_contact_left - mid.y_contact_right)

    @property
    def has_jumps(self) -> Array:
        return jnp.any(self.jump_left) | jnp.any(self.jump_right)

    @property
    def has_two_point_contact(self) -> Array:
        return jnp.any(self.two_point_left) | jnp.any(self.two_point_right)

    def at(self, y: ArrayLike) -> ContactPoint:
        """All interpolated quantities at lateral shift(s) ``y`` [m] (cubic spline; C1 at
        the ends of the jump intervals, C2 elsewhere).

        Differentiable in ``y`` (``jax.grad(lambda y: table.at(y).delta_r)``)
        and in the table's arrays.  Beyond the grid the quantities are extended
        linearly; build the table with a wide enough ``y_max``.
        """
        yq = jnp.asarray(y, dtype=self.y.dtype)
        values = jnp.stack([getattr(self, k) for k in INTERPOLATED_FIELDS])  # (k, n)
        out = _evaluate_uniform(self.y, values, self.spline_m, yq)
        return ContactPoint(*out)

    @property
    def has_patch(self) -> bool:
        """True when the table carries tabulated contact-patch data (`ContactPatch`)."""
        return self.patch is not None

    def patch_at(self, y: ArrayLike) -> PatchPoint:
        """Tabulated contact-patch quantities at lateral shift(s) ``y`` [m] (same splines as
        `at`); ``ValueError`` when the table has no patch."""
        if self.patch is None:
            raise ValueError(f"ContactTable {self.name!r} has no tabulated contact patch (patch=None)")
        yq = jnp.asarray(y, dtype=self.y.dtype)
        return PatchPoint(*_evaluate_uniform(self.y, self.patch.values(), self.patch.spline_m, yq))

    def __call__(self, y: ArrayLike) -> ContactPoint:
        return self.at(y)

    def delta_r_at(self, y: ArrayLike) -> Array:
        """Δr(y) = r_left - r_right [m] (cheaper than `at` when only Δr is needed)."""
        yq = jnp.asarray(y, dtype=self.y.dtype)
        i = INTERPOLATED_FIELDS.index("delta_r")
        return _evaluate_uniform(self.y, self.delta_r[None], self.spline_m[i:i + 1], yq)[0]

    @property
    def valid(self) -> Array:
        """True where every node of the table converged (a bool per table of a batch).

        A table built under ``jit``/``vmap`` from bad inputs (gauge, flange back, cant) has
        ``valid`` False; `equivalent_conicity`, `characterise` and `VehicleModel` refuse it
        (NaN and ``valid=False`` under tracing, ``ValueError`` with concrete tables)."""
        return jnp.all(self.converged, axis=-1)

    def check_converged(self, owner: str = "ContactTable") -> None:
        """``ValueError`` naming how many nodes did not converge (concrete tables; traced pass)."""
        check_table_converged(self, owner)

    def summary(self) -> dict:
        """Plain-Python summary for CLI/reporting (concrete tables only)."""
        return {
            "name": self.name,
            "n": int(self.n),
            "y_range_mm": (float(self.y[0] * 1e3), float(self.y[-1] * 1e3)),
            "jumps": int(np.sum(np.asarray(self.jump_left)) + np.sum(np.asarray(self.jump_right))),
            "two_point_nodes": int(np.sum(np.asarray(self.two_point_left) | np.asarray(self.two_point_right))),
            "all_converged": bool(np.all(np.asarray(self.converged))),
            "patch": self.patch is not None,
        }


def check_table_converged(table, owner: str, hint: str = "") -> None:
    """Raise a ``ValueError`` when a concrete table has unconverged nodes (name, count, cause)."""
    conv = getattr(table, "converged", None)
    if conv is None:
        return
    if not _concrete(conv):     # traced: a status through jaxrail._validate.traced_valid
        from jaxrail._validate import note_traced
        note_traced(conv)
        return
    c = np.asarray(conv)
    bad = int(np.size(c) - np.count_nonzero(c))
    if bad:
        raise ValueError(
            f"{owner}: contact table {getattr(table, 'name', '')!r} has {bad} of {np.size(c)} nodes that did not "
            f"converge, so its delta_r, angles and curvatures are meaningless{hint}; likely cause: the gauge, "
            f"flange_back or cant given to geometry (the wheels must sit on the rails: gauge - flange_back is "
            f"about 0.07 m for standard track), or profiles that do not touch")


def _concrete(x) -> bool:
    import jax

    return not isinstance(x, jax.core.Tracer)


def _second_derivatives(y: Array, values: Array, steps: Array) -> Array:
    """(k, 2, n) one-sided knot second derivatives (`stepped_second_derivatives`) of the
    k fields, stepping across the intervals ``steps`` (n - 1,) that hold a jump."""
    import jax

    return jax.vmap(lambda v: stepped_second_derivatives(y, v, steps))(values)


def _evaluate_uniform(x: Array, values: Array, m: Array, xq: Array) -> Array:
    """Evaluate k piecewise cubics (values (k, n), one-sided second derivatives m (k, 2, n)
    of `jaxrail._spline.stepped_second_derivatives`) on uniform knots x at xq.

    Returns shape (k, *xq.shape); linear extrapolation beyond the ends.
    """
    n = x.shape[-1]
    h = x[1] - x[0]
    xc = jnp.clip(xq, x[0], x[-1])
    i = jnp.clip(jnp.floor((xc - x[0]) / h).astype(jnp.int32), 0, n - 2)
    t = (xc - x[i]) / h
    u = 1.0 - t
    y0, y1 = values[:, i], values[:, i + 1]
    m0, m1 = m[:, 0, i], m[:, 1, i + 1]
    h26 = h * h / 6.0
    val = u * y0 + t * y1 + h26 * ((u**3 - u) * m0 + (t**3 - t) * m1)
    d1 = (y1 - y0) / h + h / 6.0 * (-(3.0 * u * u - 1.0) * m0 + (3.0 * t * t - 1.0) * m1)
    return val + d1 * (xq - xc)
