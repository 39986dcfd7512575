"""Vehicle parameters as `equinox.Module` pytrees.

Every number is a differentiable, vmappable float leaf (SI units); topology and switches
(number of bogies, axles per bogie, yaw-damper layout, which DOFs exist) are static.
Construction validates concrete values and raises ``ValueError`` naming the field.

Geometry convention (see docs/model.md): positions are given in the track frame of the
vehicle at rest on level straight track — x forward from the carbody centre, y to the
left, z up from the top of rail.  Force elements are "bushings": a point in space, fixed
to the two bodies it joins, with stiffness and damping along the track axes x, y, z.

Update parameters with ``eqx.tree_at`` or ``params.replace(path=value)``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxrail._validate import validate
from jaxrail.vehicle._checks import as_leaf, check, concrete

__all__ = [
    "Wheelset", "BogieFrame", "Carbody", "PrimarySuspension", "BumpStop", "Damper", "SecondarySuspension",
    "YawDamper", "ContactSettings", "Smoothing", "VehicleParams", "YAW_DAMPER_LAYOUTS",
    "YAW_DAMPER_LAYOUT_COEFFICIENTS",
    "series_stiffness", "joint_stiffness_for_series", "yaw_lateral_damping_ratio", "yaw_stiffness",
    "load_vehicle", "save_vehicle",
]

YAW_DAMPER_LAYOUTS = ("OI", "OO", "SS", "ASS")
#: The four named layouts as the coefficients (w, s_y, a) of the ``"general"`` layout
#: (`YawDamper`): w = 0 mirror-symmetric / 1 point-symmetric, s_y = +1 / -1 the sign of the
#: lateral offset of the carbody end, a = 0 frame end / 1 carbody end at the reference point.
YAW_DAMPER_LAYOUT_COEFFICIENTS = {"OI": (0.0, 1.0, 0.0), "OO": (0.0, -1.0, 0.0),
                                  "SS": (1.0, 1.0, 0.0), "ASS": (1.0, 1.0, 1.0)}
def _leaf():
    return eqx.field(converter=as_leaf)


def _check_fields(obj: eqx.Module, positive=(), nonnegative=(), **bounds) -> None:
    owner = type(obj).__name__
    for name in (*positive, *nonnegative, *bounds):
        v = getattr(obj, name)
        if v is not None and concrete(v) is not None and np.ndim(v) != 0:
            raise ValueError(f"{owner}.{name} must be a scalar, got shape {np.shape(v)}")
    for name in positive:
        check(owner, name, getattr(obj, name), positive=True)
    for name in nonnegative:
        check(owner, name, getattr(obj, name), nonnegative=True)
    for name, (lo, hi) in bounds.items():
        check(owner, name, getattr(obj, name), low=lo, high=hi)


class _Replace:
    def replace(self, **changes: Any):
        """Copy with fields replaced; nested fields as ``"primary__ky"`` (double underscore)."""
        out = self
        for key, value in changes.items():
            path = key.split("__")
            out = eqx.tree_at(lambda p, path=path: _get(p, path), out, as_leaf(value)
                              if not isinstance(value, eqx.Module) else value)
        return validate(out)   # tree_at skips __check_init__: the same checks as a constructor

    def validate(self):
        """Run every construction check on this tree (after ``eqx.tree_at`` changes);
        returns self.  ``ValueError`` naming the field, e.g. a negative mass."""
        return validate(self)


def _get(obj, path):
    for p in path:
        obj = getattr(obj, p)
    return obj


class Wheelset(eqx.Module, _Replace):
    """Rigid wheelset: mass [kg], inertias [kg m^2] about x (roll), y (spin) and z (yaw),
    nominal rolling radius ``radius`` [m] (used to place the axle; the contact table's own
    nominal radii r0_left/right enter the creepages)."""

    mass: Float[Array, ""] = _leaf()
    roll_inertia: Float[Array, ""] = _leaf()
    spin_inertia: Float[Array, ""] = _leaf()
    yaw_inertia: Float[Array, ""] = _leaf()
    radius: Float[Array, ""] = _leaf()

    def __check_init__(self):
        _check_fields(self, positive=("mass", "roll_inertia", "spin_inertia", "yaw_inertia", "radius"))


class BogieFrame(eqx.Module, _Replace):
    """Bogie frame: mass [kg], inertias [kg m^2], centre-of-gravity height above rail [m]."""

    mass: Float[Array, ""] = _leaf()
    roll_inertia: Float[Array, ""] = _leaf()
    pitch_inertia: Float[Array, ""] = _leaf()
    yaw_inertia: Float[Array, ""] = _leaf()
    cg_height: Float[Array, ""] = _leaf()

    def __check_init__(self):
        _check_fields(self, positive=("mass", "roll_inertia", "pitch_inertia", "yaw_inertia", "cg_height"))


class Carbody(BogieFrame):
    """Carbody: mass [kg], inertias [kg m^2], centre-of-gravity height above rail [m]."""


class Damper(eqx.Module, _Replace):
    """Hydraulic damper with a bilinear (unloading) characteristic, optionally in series with
    a spring (Maxwell element).

    Force-velocity law F(v) (smoothed, width ``Smoothing.damper_velocity``):
    F = c v for |v| <= v_u, F = sign(v) [c v_u + c2 (|v| - v_u)] beyond, where
    c = ``damping`` [N s/m], c2 = ``unloaded_damping`` [N s/m] and v_u = ``unload_velocity``
    [m/s] (the unloading force is c v_u).  ``series_stiffness`` [N/m] is the stiffness of the
    mounting seats, joints and oil in series ([EMU-wear] eq. 7), used where the element is a
    Maxwell element (yaw and lateral dampers); ``height`` [m] its height above rail.
    """

    damping: Float[Array, ""] = _leaf()
    unloaded_damping: Float[Array, ""] = _leaf()
    unload_velocity: Float[Array, ""] = _leaf()
    series_stiffness: Float[Array, ""] = _leaf()
    height: Float[Array, ""] = _leaf()

    def __check_init__(self):
        _check_fields(self, positive=("unload_velocity", "series_stiffness", "height"),
                      nonnegative=("damping", "unloaded_damping"))

    @classmethod
    def linear(cls, damping, *, series_stiffness=1e9, height=0.5) -> "Damper":
        """A linear damper (no unloading), stiff series spring by default."""
        return cls(damping, damping, 1.0, series_stiffness, height)

    @property
    def unloading_force(self) -> Array:
        return self.damping * self.unload_velocity


class PrimarySuspension(eqx.Module, _Replace):
    """Primary suspension per axlebox (two per wheelset, at y = +-``semi_spacing``).

    kx, ky, kz [N/m] stiffnesses and cx, cy [N s/m] dampings along x, y, z; ``vertical_damper``
    the vertical damper (bilinear, no series spring); ``height`` [m] height of the element
    point above rail.  Axlebox lateral clearance: the lateral force is
    ky d + k_c D(d), D a smoothed dead band of half-width ``lateral_clearance`` [m]
    ([Loco-hunting]: 0.5 mm with k_c = ``clearance_stiffness`` = 5.1 MN/m; eq. 7).
    """

    kx: Float[Array, ""] = _leaf()
    ky: Float[Array, ""] = _leaf()
    kz: Float[Array, ""] = _leaf()
    cx: Float[Array, ""] = _leaf()
    cy: Float[Array, ""] = _leaf()
    vertical_damper: Damper
    semi_spacing: Float[Array, ""] = _leaf()
    height: Float[Array, ""] = _leaf()
    lateral_clearance: Float[Array, ""] = eqx.field(converter=as_leaf, default=0.0)
    clearance_stiffness: Float[Array, ""] = eqx.field(converter=as_leaf, default=0.0)

    def __check_init__(self):
        _check_fields(self, positive=("kx", "kz", "semi_spacing", "height"),
                      nonnegative=("ky", "cx", "cy", "lateral_clearance", "clearance_stiffness"))
        v = concrete(self.ky), concrete(self.clearance_stiffness)
        if v[0] is not None and v[1] is not None and np.all(v[0] + v[1] <= 0):
            raise ValueError("PrimarySuspension: ky + clearance_stiffness must be > 0 (wheelset unrestrained)")


class BumpStop(eqx.Module, _Replace):
    """Progressive lateral bump stop between frame and carbody.

    Free over |d| < ``clearance`` [m]; beyond, the force follows the table
    (``deflections`` [m] measured beyond the clearance, increasing from 0; ``forces`` [N]),
    linearly interpolated and smoothed, extended with the last slope.
    """

    clearance: Float[Array, ""] = _leaf()
    deflections: Float[Array, " n"] = _leaf()
    forces: Float[Array, " n"] = _leaf()

    def __check_init__(self):
        _check_fields(self, positive=("clearance",))
        d, f = concrete(self.deflections), concrete(self.forces)
        if d is not None and (d.ndim != 1 or d.size < 2 or d[0] != 0 or np.any(np.diff(d) <= 0)):
            raise ValueError("BumpStop.deflections must be 1-D, start at 0 and increase")
        if f is not None and d is not None and (f.shape != d.shape or np.any(np.diff(f) < 0) or f[0] != 0):
            raise ValueError("BumpStop.forces must match deflections, start at 0 and not decrease")

    @classmethod
    def linear(cls, clearance, stiffness) -> "BumpStop":
        return cls(clearance, jnp.array([0.0, 0.1]), jnp.array([0.0, 0.1 * stiffness]))


class SecondarySuspension(eqx.Module, _Replace):
    """Secondary suspension per bogie: two air springs at y = +-``semi_spacing``.

    kx, ky, kz [N/m] per air spring (kx may be 0 where yaw elements carry the longitudinal
    stiffness); ``vertical_damper`` (one per side, bilinear);
    ``lateral_damper`` (one per bogie at the centre, Maxwell); ``bending_stiffness``
    [N m/rad] yaw stiffness between frame and carbody (per bogie);
    ``antiroll_stiffness`` [N m/rad] anti-roll bar (per bogie); ``bump_stop``; ``height``
    [m] of the air-spring element point above rail.
    """

    kx: Float[Array, ""] = _leaf()
    ky: Float[Array, ""] = _leaf()
    kz: Float[Array, ""] = _leaf()
    vertical_damper: Damper
    lateral_damper: Damper
    bump_stop: BumpStop
    semi_spacing: Float[Array, ""] = _leaf()
    height: Float[Array, ""] = _leaf()
    bending_stiffness: Float[Array, ""] = eqx.field(converter=as_leaf, default=0.0)
    antiroll_stiffness: Float[Array, ""] = eqx.field(converter=as_leaf, default=0.0)
    lateral_damper_maxwell: bool = eqx.field(static=True, default=True)

    def __check_init__(self):
        _check_fields(self, positive=("ky", "kz", "semi_spacing", "height"),
                      nonnegative=("kx", "bending_stiffness", "antiroll_stiffness"))


class YawDamper(eqx.Module, _Replace):
    """Longitudinal (yaw) dampers between bogie frame and carbody, Maxwell elements.

    Each bogie has one damper per side.  The frame end sits at
    (x_bogie + s_f ``frame_offset``, +-``semi_spacing``, ``damper.height``); the damper has plan
    length ``length`` [m] and lateral installation angle ``angle`` [rad] ([Li-yaw]
    A_csx), so its carbody end lies at a longitudinal distance length cos(angle) and a
    lateral distance length sin(angle) from the frame end.  ``layout`` (static) fixes the
    directions ([Li-yaw] Fig. 2), with the convention that for OI/OO the carbody ends
    point toward the carbody centre:

    * ``"OI"`` opening inward: mirror-symmetric about the bogie centreline, the pair opens
      (spreads apart) toward the carbody centre;
    * ``"OO"`` opening outward: mirror-symmetric, the pair opens away from the carbody centre;
    * ``"SS"`` skew-symmetric (point-symmetric about the bogie centre), frame ends near the
      bogie's transverse centreline;
    * ``"ASS"`` anti-skew-symmetric: point-symmetric, carbody ends near the transverse centreline.
    * ``"general"``: the layout as data, ``coefficients`` = (w, s_y, a) (array leaf, shape
      (3,)): per damper (side sigma = +-1, t = +1 toward the carbody centre) the longitudinal
      direction e_x = w sigma + (1 - w) t, the lateral direction e_y = s_y sigma; the frame end
      at (x_bogie + e_x (``frame_offset`` - a L cos(angle)), sigma b) and the carbody end
      (e_x L cos(angle), e_y L sin(angle)) from it.  `YAW_DAMPER_LAYOUT_COEFFICIENTS` gives
      the four named layouts (OI (0, 1, 0), OO (0, -1, 0), SS (1, 1, 0), ASS (1, 1, 1)) with
      the same end points; `generalised` converts.  Models that differ only in their
      coefficients share one compilation and stack into one batch (a layout study compiles
      once instead of four times); other coefficient values have no physical meaning.
      ``coefficients`` must be None for the named layouts.

    Two identities of this geometry (tested): OO at angle alpha is OI at -alpha, and at
    alpha = 0 the four layouts have the same eigenvalues (the damper lies along x, and the
    longitudinal position of its end points does not enter its elongation to first order;
    a damper that points the other way only flips the sign of its force state).

    The extra lateral force and torque of an inclined damper ([Li-yaw] §6.1, eq. 14) are
    not added by hand: they follow from the 3-D geometry of the element.

    ``maxwell`` (static, default True): the damper in series with
    ``damper.series_stiffness`` (one internal force state per damper).  ``maxwell=False``
    makes the element a plain Kelvin element, no internal state: the damper force plus a
    parallel spring ``stiffness`` [N/m] on the element's length change (e.g. the
    longitudinal secondary springs and dampers of the DYTSI car, MODEL.md §3.1).
    ``stiffness`` must be 0 for a Maxwell element.
    """

    damper: Damper
    semi_spacing: Float[Array, ""] = _leaf()
    length: Float[Array, ""] = _leaf()
    angle: Float[Array, ""] = _leaf()
    frame_offset: Float[Array, ""] = eqx.field(converter=as_leaf, default=0.0)
    layout: str = eqx.field(static=True, default="OI")
    stiffness: Float[Array, ""] = eqx.field(converter=as_leaf, default=0.0)
    maxwell: bool = eqx.field(static=True, default=True)
    coefficients: Float[Array, " 3"] | None = eqx.field(
        converter=lambda v: None if v is None else as_leaf(v), default=None)

    def __check_init__(self):
        if self.layout not in (*YAW_DAMPER_LAYOUTS, "general"):
            raise ValueError(f"YawDamper.layout must be one of {(*YAW_DAMPER_LAYOUTS, 'general')}, "
                             f"got {self.layout!r}")
        if self.layout == "general":
            if self.coefficients is None or np.shape(self.coefficients) != (3,):
                raise ValueError("YawDamper.coefficients must have shape (3,) (w, s_y, a) for layout 'general', "
                                 f"got {None if self.coefficients is None else np.shape(self.coefficients)}")
            c = concrete(self.coefficients)
            if c is not None and not np.all(np.isfinite(c)):
                raise ValueError(f"YawDamper.coefficients must be finite, got {c}")
        elif self.coefficients is not None:
            raise ValueError(f"YawDamper.coefficients is only used by layout 'general' (layout is {self.layout!r}); "
                             "leave it None, or call generalised()")
        _check_fields(self, positive=("semi_spacing", "length"), nonnegative=("stiffness",), angle=(-0.5, 0.5))
        k = concrete(self.stiffness)
        if self.maxwell and k is not None and np.any(k != 0):
            raise ValueError("YawDamper.stiffness must be 0 for a Maxwell element (maxwell=True); "
                             "a parallel spring needs maxwell=False")


    def generalised(self) -> "YawDamper":
        """The same dampers with ``layout="general"`` and the coefficients of this layout
        (`YAW_DAMPER_LAYOUT_COEFFICIENTS`): the same end points, the layout as data."""
        if self.layout == "general":
            return self
        return dataclasses.replace(self, layout="general",
                                   coefficients=YAW_DAMPER_LAYOUT_COEFFICIENTS[self.layout])


class ContactSettings(eqx.Module, _Replace):
    """Wheel/rail contact settings (the friction coefficient belongs to the creep law).

    ``shear_modulus`` G [Pa],
    ``poisson`` nu, ``young`` E [Pa] of steel; ``flange_stiffness`` [N/m] and
    ``flange_clearance`` [m]: an optional smoothed lateral spring acting on |y| beyond the
    clearance (a safety net beyond the contact table's range; 0 disables it).
    """

    shear_modulus: Float[Array, ""] = eqx.field(converter=as_leaf, default=8.0e10)
    poisson: Float[Array, ""] = eqx.field(converter=as_leaf, default=0.28)
    young: Float[Array, ""] = eqx.field(converter=as_leaf, default=2.1e11)
    flange_stiffness: Float[Array, ""] = eqx.field(converter=as_leaf, default=0.0)
    flange_clearance: Float[Array, ""] = eqx.field(converter=as_leaf, default=0.009)

    def __check_init__(self):
        _check_fields(self, positive=("shear_modulus", "young", "flange_clearance"),
                      nonnegative=("flange_stiffness",), poisson=(0.0, 0.5))


class Smoothing(eqx.Module, _Replace):
    """Smoothing widths of the non-smooth elements (all C-infinity replacements).

    ``clearance`` [m]: width of the softplus dead bands (axlebox clearance, bump stop,
    flange spring); ``damper_velocity`` [m/s]: width of the smoothed bilinear damper
    characteristics; ``load`` [N]: softplus floor of the wheel normal loads.
    """

    clearance: Float[Array, ""] = eqx.field(converter=as_leaf, default=2e-4)
    damper_velocity: Float[Array, ""] = eqx.field(converter=as_leaf, default=2e-3)
    load: Float[Array, ""] = eqx.field(converter=as_leaf, default=100.0)

    def __check_init__(self):
        _check_fields(self, positive=("clearance", "damper_velocity", "load"))


class VehicleParams(eqx.Module, _Replace):
    """A complete vehicle: bodies, suspensions, topology and failure factors.

    Topology (static): ``len(bogie_positions)`` bogies, ``len(axle_positions)`` axles per
    bogie.  ``bogie_positions`` [m]: x of each bogie centre from the carbody centre, front
    first (e.g. [+8.75, -8.75]); ``axle_positions`` [m]: x of each axle from its bogie
    centre, front first (e.g. [+1.25, -1.25]; Co-Co [+1.8, 0, -2.0]).

    Failure factors (default 1) multiply element strengths, per element, e.g. one of the
    yaw dampers failed ([EMU-wear] §5.3.2): ``yaw_damper_factor`` shape (n_bogies, 2)
    [bogie, side (0 left, 1 right)]; ``lateral_damper_factor`` (n_bogies,);
    ``primary_factor`` (n_bogies, n_axles, 2) on the primary stiffnesses.
    ``yaw_damper=None``: no yaw dampers (e.g. Manchester vehicle 1, which has a secondary
    bending stiffness instead).
    """

    wheelset: Wheelset
    frame: BogieFrame
    carbody: Carbody
    primary: PrimarySuspension
    secondary: SecondarySuspension
    yaw_damper: YawDamper | None
    bogie_positions: Float[Array, " nb"] = _leaf()
    axle_positions: Float[Array, " na"] = _leaf()
    contact: ContactSettings = eqx.field(default_factory=ContactSettings)
    smoothing: Smoothing = eqx.field(default_factory=Smoothing)
    yaw_damper_factor: Float[Array, "nb 2"] | None = None
    lateral_damper_factor: Float[Array, " nb"] | None = None
    primary_factor: Float[Array, "nb na 2"] | None = None
    gravity: Float[Array, ""] = eqx.field(converter=as_leaf, default=9.81)
    name: str = eqx.field(static=True, default="vehicle")

    def __post_init__(self):
        nb, na = self.n_bogies, self.n_axles_per_bogie
        dt = jnp.result_type(float)
        if self.yaw_damper_factor is None:
            self.yaw_damper_factor = jnp.ones((nb, 2), dt)
        if self.lateral_damper_factor is None:
            self.lateral_damper_factor = jnp.ones((nb,), dt)
        if self.primary_factor is None:
            self.primary_factor = jnp.ones((nb, na, 2), dt)
        self.yaw_damper_factor = as_leaf(self.yaw_damper_factor)
        self.lateral_damper_factor = as_leaf(self.lateral_damper_factor)
        self.primary_factor = as_leaf(self.primary_factor)

    def __check_init__(self):
        if self.bogie_positions.ndim != 1 or self.bogie_positions.shape[0] < 1:
            raise ValueError("VehicleParams.bogie_positions must be a 1-D array with >= 1 bogie")
        if self.axle_positions.ndim != 1 or self.axle_positions.shape[0] < 1:
            raise ValueError("VehicleParams.axle_positions must be a 1-D array with >= 1 axle")
        for name in ("bogie_positions", "axle_positions"):
            v = concrete(getattr(self, name))
            if v is not None and v.size > 1 and np.any(np.diff(v) >= 0):
                raise ValueError(f"VehicleParams.{name} must be strictly decreasing (front first)")
        nb, na = self.n_bogies, self.n_axles_per_bogie
        for name, shape in (("yaw_damper_factor", (nb, 2)), ("lateral_damper_factor", (nb,)),
                            ("primary_factor", (nb, na, 2))):
            if getattr(self, name).shape != shape:
                raise ValueError(f"VehicleParams.{name} must have shape {shape}, got {getattr(self, name).shape}")
            check("VehicleParams", name, getattr(self, name), low=0.0)
        check("VehicleParams", "gravity", self.gravity, positive=True)

    # ------------------------------------------------------------ topology
    @property
    def n_bogies(self) -> int:
        return int(self.bogie_positions.shape[0])

    @property
    def n_axles_per_bogie(self) -> int:
        return int(self.axle_positions.shape[0])

    @property
    def n_wheelsets(self) -> int:
        return self.n_bogies * self.n_axles_per_bogie

    def wheelset_positions(self) -> Array:
        """x [m] of every wheelset from the carbody centre, front first, shape (n_wheelsets,)."""
        return (self.bogie_positions[:, None] + self.axle_positions[None, :]).reshape(-1)

    @property
    def total_mass(self) -> Array:
        """Vehicle mass [kg]."""
        return (self.carbody.mass + self.n_bogies * self.frame.mass + self.n_wheelsets * self.wheelset.mass)

    def static_axle_load(self) -> Array:
        """Static axle load [N] (vehicle weight shared equally by the axles)."""
        return self.total_mass * self.gravity / self.n_wheelsets


# ---------------------------------------------------------------- design formulas ([EMU-wear])
def series_stiffness(rubber_joint: ArrayLike, mounting_seat: ArrayLike, oil: ArrayLike) -> Array:
    """Series stiffness of a yaw damper, [EMU-wear] eq. 7 [N/m]:
    kncsx = ks kj ko / (2 kj ko + 2 ks ko + kj ks)  (ks rubber joints, kj seat, ko oil).

    The factor 2 counts the two rubber joints and two seats of a damper."""
    ks, kj, ko = map(as_leaf, (rubber_joint, mounting_seat, oil))
    return ks * kj * ko / (2 * kj * ko + 2 * ks * ko + kj * ks)


def joint_stiffness_for_series(series: ArrayLike, rubber_joint: ArrayLike, oil: ArrayLike) -> Array:
    """Inverse of `series_stiffness` for the mounting-seat stiffness kj [N/m] ([EMU-wear] eq. 8,
    rederived from eq. 7: kj = 2 k ks ko / (ks ko - 2 k ko - k ks); the printed eq. 8 has a
    typo in the first denominator term)."""
    k, ks, ko = map(as_leaf, (series, rubber_joint, oil))
    return 2 * k * ks * ko / (ks * ko - 2 * k * ko - k * ks)


def yaw_lateral_damping_ratio(yaw_damping: ArrayLike, lateral_damping: ArrayLike, n_yaw: int = 2,
                              n_lateral: int = 1) -> Array:
    """RYL = (2 m csx + n csy)/csy, [EMU-wear] eq. 10 (m yaw dampers and n lateral dampers per bogie)."""
    csx, csy = as_leaf(yaw_damping), as_leaf(lateral_damping)
    return (2 * n_yaw * csx + n_lateral * csy) / csy


def yaw_stiffness(primary_kx: ArrayLike, series: ArrayLike) -> Array:
    """YS = kpx kncsx / (kpx + kncsx), [EMU-wear] eq. 11 [N/m]."""
    kpx, k = as_leaf(primary_kx), as_leaf(series)
    return kpx * k / (kpx + k)


# ---------------------------------------------------------------- TOML I/O
def _to_plain(obj):
    if obj is None:
        return None
    if isinstance(obj, eqx.Module):
        out = {}
        for f in obj.__dataclass_fields__.values():
            v = getattr(obj, f.name)
            out[f.name] = _to_plain(v)
        out["__type__"] = type(obj).__name__
        return out
    if isinstance(obj, (str, bool)):
        return obj
    a = np.asarray(obj)
    return a.tolist() if a.ndim else float(a)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v))


def _write_table(lines: list[str], prefix: str, d: dict) -> None:
    scalars = {k: v for k, v in d.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in d.items() if isinstance(v, dict)}
    if prefix:
        lines.append(f"[{prefix}]")
    for k, v in scalars.items():
        if v is None:                      # an optional field left out (its default is None)
            continue
        lines.append(f"{k} = {_toml_value(v)}")
    lines.append("")
    for k, v in tables.items():
        _write_table(lines, f"{prefix}.{k}" if prefix else k, v)


def save_vehicle(params: VehicleParams, path: str | Path) -> Path:
    """Write ``params`` to a TOML file (SI units) readable by `load_vehicle`."""
    lines: list[str] = ["# jaxrail vehicle parameters, SI units", ""]
    plain = _to_plain(params)
    if plain.get("yaw_damper") is None:
        plain.pop("yaw_damper")
    _write_table(lines, "", plain)
    path = Path(path)
    path.write_text("\n".join(lines))
    return path


_TYPES = {c.__name__: c for c in (Wheelset, BogieFrame, Carbody, PrimarySuspension, BumpStop, Damper,
                                  SecondarySuspension, YawDamper, ContactSettings, Smoothing, VehicleParams)}


def _from_plain(d: dict):
    d = dict(d)
    cls = _TYPES[d.pop("__type__")]
    kwargs = {"yaw_damper": None} if cls is VehicleParams else {}
    for k, v in d.items():
        kwargs[k] = _from_plain(v) if isinstance(v, dict) else (v if isinstance(v, (str, bool))
                                                                 else np.asarray(v, float))
    return cls(**kwargs)


def load_vehicle(path: str | Path) -> VehicleParams:
    """Read a vehicle written by `save_vehicle` (validated on construction)."""
    with open(path, "rb") as fh:
        return _from_plain(tomllib.load(fh))


_ = math  # noqa
