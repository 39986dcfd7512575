"""Track layout: straight track and circular curves with transitions (`Track`).

A `Track` is an `equinox.Module`; ``track(s)`` returns the `TrackState` at the
distance s [m].  It is jit-able, vmap-safe over s and over batches of tracks
(a straight track is a curve of zero curvature, so straights and curves of
one kind batch together), differentiable in s and in every numeric leaf, and
C2 in s everywhere.

Layout of a curve (distances along the track from ``start``)::

    straight | entry transition | circular body  | exit transition | straight
             s0                 s1               s2                s3
             s1 = s0 + transition, s2 = s1 + length, s3 = s2 + transition

Curvature and cant angle follow the same trapezoid P(s) in [0, 1]: linear
ramps over the transitions (a clothoid with a linear cant ramp), constant in
the body, zero on the straights.  The four corners of the trapezoid are
rounded over ±``smoothing`` metres by the C2 compact ramp of
`jaxrail.track._ramp` (the curvature's first derivative is continuous and its
second derivative is bounded), so the body is exactly constant on
[s1 + smoothing, s2 - smoothing] and the ramps exactly linear on
[s0 + smoothing, s1 - smoothing].

Signs: curvature is + for a curve to the LEFT (centre on +y); the cant raises
the outer rail, so the roll angle (+ when the left rail is higher) is
negative in a left curve and positive in a right curve.

Cant ("superelevation") is given in metres: the height of the outer rail over
the inner one, measured over the rail-centre distance ``rail_distance``
(1.5 m by default for standard gauge); the cant angle is
arcsin(cant / rail_distance).  ``cant_angle`` [rad] may be given instead.

Quasi-static helpers (g = 9.81 m/s^2, R > 0, cant h >= 0 on the outer rail,
speed v > 0):

* equilibrium (balancing) cant     h_eq = e v^2 / (g R)
* cant deficiency                  h_d  = h_eq - h            (+ = deficiency, - = excess)
* quasi-static lateral acceleration a_q = v^2 / R - g sin(phi), phi = arcsin(h / e),
  in the track plane, + toward the OUTSIDE of the curve (uncompensated)
* equilibrium speed                v_eq = sqrt(g R sin(phi))
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from jaxrail.track._checks import check, check_le
from jaxrail.track._ramp import ramp, ramp_curvature, ramp_step
from jaxrail.track.irregularity import Irregularity
from jaxrail.track.state import TrackState

#: gravitational acceleration used by the quasi-static helpers [m/s^2]
GRAVITY = 9.81
#: default rail-centre distance (standard gauge) [m]
RAIL_DISTANCE = 1.5


def _f(x) -> Array:
    return jnp.asarray(x, dtype=jnp.result_type(float, x))


class Track(eqx.Module):
    """Layout (straight or one curve with transitions) plus an optional irregularity.

    Build with `straight` or `curve` rather than directly.

    Attributes:
        curvature_body: signed curvature in the circular body [1/m] (+ left).
        roll_body: signed cant angle in the body [rad] (+ left rail higher).
        start: s0, start of the entry transition [m].
        transition: length of each transition (clothoid, linear cant ramp) [m].
        length: length of the circular body [m].
        smoothing: half-width of the rounding at the four corners [m].
        rail_distance: rail-centre distance e [m] (cross level [m] / e = roll [rad]).
        irregularity: `Irregularity` or None (smooth track).
    """

    curvature_body: Array
    roll_body: Array
    start: Array
    transition: Array
    length: Array
    smoothing: Array
    rail_distance: Array
    irregularity: Irregularity | None = None

    def __check_init__(self):
        check(self.transition, "Track.transition", positive=True)
        check(self.length, "Track.length", nonnegative=True)
        check(self.smoothing, "Track.smoothing", positive=True)
        check(self.rail_distance, "Track.rail_distance", positive=True)
        check(self.start, "Track.start")
        check(self.curvature_body, "Track.curvature_body")
        check(self.roll_body, "Track.roll_body")
        check_le(self.smoothing, 0.5 * jnp.asarray(self.transition), "Track.smoothing must be <= transition / 2")
        if self.irregularity is not None and not isinstance(self.irregularity, Irregularity):
            raise TypeError(f"Track.irregularity must be an Irregularity or None, got {type(self.irregularity)}")

    @property
    def end(self) -> Array:
        """s3, end of the exit transition [m]."""
        return self.start + 2.0 * self.transition + self.length

    def profile(self, s: ArrayLike) -> tuple[Array, Array]:
        """Trapezoid P(s) in [0, 1] (0 on straights, 1 in the body) and dP/ds [1/m]."""
        s = _f(s)
        s0 = self.start
        s1 = s0 + self.transition
        s2 = s1 + self.length
        s3 = s2 + self.transition
        w = self.smoothing
        p = (ramp(s - s0, w) - ramp(s - s1, w) - ramp(s - s2, w) + ramp(s - s3, w)) / self.transition
        dp = (ramp_step(s - s0, w) - ramp_step(s - s1, w) - ramp_step(s - s2, w) + ramp_step(s - s3, w))
        return p, dp / self.transition

    def profile_d2(self, s: ArrayLike) -> Array:
        """d2P/ds2 [1/m^2] (nonzero only within ±smoothing of the corners)."""
        s = _f(s)
        s0 = self.start
        s1 = s0 + self.transition
        s2 = s1 + self.length
        s3 = s2 + self.transition
        w = self.smoothing
        d2 = (ramp_curvature(s - s0, w) - ramp_curvature(s - s1, w) - ramp_curvature(s - s2, w)
              + ramp_curvature(s - s3, w))
        return d2 / self.transition

    def cant(self, s: ArrayLike) -> Array:
        """Superelevation of the layout at s [m], signed like the roll (+ left rail higher)."""
        p, _ = self.profile(s)
        return self.rail_distance * jnp.sin(self.roll_body * p)

    def __call__(self, s: ArrayLike) -> TrackState:
        """`TrackState` at the scalar distance s [m] (vmap for many s)."""
        s = _f(s)
        p, dp = self.profile(s)
        curv, curv_ds = self.curvature_body * p, self.curvature_body * dp
        roll, roll_ds = self.roll_body * p, self.roll_body * dp
        if self.irregularity is None:
            z = jnp.zeros_like(p)
            a = da = lv = dlv = xl = dxl = g = dg = z
        else:
            v, d = self.irregularity(s)
            a, lv, xl, g = v[0], v[1], v[2], v[3]
            da, dlv, dxl, dg = d[0], d[1], d[2], d[3]
        return TrackState(alignment=a, alignment_ds=da, level=lv, level_ds=dlv,
                          roll=roll + xl / self.rail_distance, roll_ds=roll_ds + dxl / self.rail_distance,
                          gauge=g, gauge_ds=dg, curvature=curv, curvature_ds=curv_ds)

    def shifted(self, ds: ArrayLike) -> "Track":
        """The same track with its origin moved ``ds`` metres forward: ``track.shifted(ds)(s)
        == track(s + ds)`` for the layout and the irregularity (``start`` and the
        irregularity's grid and window moved by -ds).  A run that starts from the state of
        another run at the distance ds [m] continues on the same track with s = 0 there."""
        d = _f(ds)
        irr = None if self.irregularity is None else self.irregularity.shifted(d)
        return Track(self.curvature_body, self.roll_body, self.start - d, self.transition, self.length,
                     self.smoothing, self.rail_distance, irr)

    def with_irregularity(self, irregularity: Irregularity | None) -> "Track":
        """The same layout with another irregularity (or None for smooth track)."""
        return Track(self.curvature_body, self.roll_body, self.start, self.transition, self.length,
                     self.smoothing, self.rail_distance, irregularity)


def straight(irregularity: Irregularity | None = None, *, rail_distance: ArrayLike = RAIL_DISTANCE) -> Track:
    """Straight (tangent) track, optionally with an `Irregularity`.

    Represented as a curve of zero curvature and cant, so it batches (vmap)
    together with curves.
    """
    return Track(_f(0.0), _f(0.0), _f(0.0), _f(1.0), _f(0.0), _f(0.25), _f(rail_distance), irregularity)


def cant_to_angle(cant: ArrayLike, rail_distance: ArrayLike = RAIL_DISTANCE) -> Array:
    """Cant angle [rad] of a superelevation ``cant`` [m] over the rail-centre distance [m]."""
    return jnp.arcsin(_f(cant) / _f(rail_distance))


def angle_to_cant(angle: ArrayLike, rail_distance: ArrayLike = RAIL_DISTANCE) -> Array:
    """Superelevation [m] over the rail-centre distance [m] of a cant angle [rad]."""
    return _f(rail_distance) * jnp.sin(_f(angle))


def equilibrium_cant(radius: ArrayLike, speed: ArrayLike, rail_distance: ArrayLike = RAIL_DISTANCE) -> Array:
    """Balancing cant h_eq = e v^2 / (g R) [m] for radius R [m] > 0 and speed v [m/s]."""
    return _f(rail_distance) * _f(speed) ** 2 / (GRAVITY * _f(radius))


def cant_deficiency(radius: ArrayLike, cant: ArrayLike, speed: ArrayLike,
                    rail_distance: ArrayLike = RAIL_DISTANCE) -> Array:
    """Cant deficiency h_d = e v^2 / (g R) - h [m]; + = deficiency, - = cant excess.

    ``cant`` h [m] >= 0 is the superelevation of the outer rail, R > 0 [m], v [m/s].
    Equals e a_q / g with a_q from `quasi_static_acceleration`.
    """
    return equilibrium_cant(radius, speed, rail_distance) - _f(cant)


def quasi_static_acceleration(radius: ArrayLike, cant: ArrayLike, speed: ArrayLike,
                              rail_distance: ArrayLike = RAIL_DISTANCE) -> Array:
    """Uncompensated lateral acceleration a_q = v^2 / R - g sin(phi) [m/s^2], phi = arcsin(h / e).

    In the track plane, + toward the OUTSIDE of the curve (what passengers feel
    as a push outward); R > 0 [m], cant h [m] on the outer rail, v [m/s].
    """
    return _f(speed) ** 2 / _f(radius) - GRAVITY * _f(cant) / _f(rail_distance)


def track_plane_acceleration(curvature: ArrayLike, roll: ArrayLike, speed: ArrayLike) -> Array:
    """Signed quasi-static lateral acceleration v^2 kappa + g sin(roll) [m/s^2] along +y (left).

    Uses the `TrackState` signs (kappa + in a left curve, roll + with the left
    rail higher).  It is the lateral acceleration the wheel/rail forces must
    supply along the track plane's +y axis; it equals +a_q in a left curve
    and -a_q in a right curve (the cos(roll) factor on v^2 kappa is dropped, as
    in a_q).
    """
    return _f(speed) ** 2 * _f(curvature) + GRAVITY * jnp.sin(_f(roll))


def equilibrium_speed(radius: ArrayLike, cant: ArrayLike, rail_distance: ArrayLike = RAIL_DISTANCE) -> Array:
    """Speed [m/s] at which the cant h [m] balances the curve: v_eq = sqrt(g R h / e)."""
    return jnp.sqrt(GRAVITY * _f(radius) * _f(cant) / _f(rail_distance))


def curve(radius: ArrayLike, cant: ArrayLike | None = None, *, length: ArrayLike, transition: ArrayLike,
          direction: str = "left", speed: ArrayLike | None = None, cant_deficiency: ArrayLike | None = None,
          cant_angle: ArrayLike | None = None, rail_distance: ArrayLike = RAIL_DISTANCE,
          smoothing: ArrayLike | None = None, irregularity: Irregularity | None = None,
          start: ArrayLike = 100.0) -> Track:
    """Circular curve with clothoid transitions and linear cant ramps.

    Args:
        radius: radius R of the circular body [m], > 0.
        cant: superelevation h of the outer rail [m] over ``rail_distance``
            (e.g. 0.150 for 150 mm), 0 <= h < e.  Alternatives (give exactly
            one of ``cant``, ``cant_angle``, ``speed``):
        cant_angle: cant angle [rad] instead of ``cant``.
        speed: design speed v [m/s]; the cant is then set to the balancing cant
            minus ``cant_deficiency`` [m] (default 0): h = e v^2/(g R) - h_d.
        length: length of the circular body [m], >= 0.
        transition: length of each (entry and exit) transition [m], > 0.
        direction: ``'left'`` (curvature +1/R, roll -phi) or ``'right'``
            (curvature -1/R, roll +phi).
        rail_distance: rail-centre distance e [m] (1.5 m for standard gauge).
        smoothing: half-width [m] of the rounded corners of the curvature and
            cant diagrams; default 0.1 * transition; 0 < smoothing <= transition/2
            (and <= length/2 for the body to reach 1/R exactly).
        irregularity: optional `Irregularity` superposed on the layout.
        start: distance of the start of the entry transition [m] (default 100).

    Raises:
        ValueError: naming the field, for concrete invalid inputs.
    """
    if direction not in ("left", "right"):
        raise ValueError(f"curve: direction must be 'left' or 'right', got {direction!r}")
    given = [name for name, v in (("cant", cant), ("cant_angle", cant_angle), ("speed", speed)) if v is not None]
    if len(given) != 1:
        raise ValueError(f"curve: give exactly one of cant, cant_angle or speed (got {given or 'none'})")
    if cant_deficiency is not None and speed is None:
        raise ValueError("curve: cant_deficiency needs speed")
    check(radius, "curve.radius", positive=True)
    check(rail_distance, "curve.rail_distance", positive=True)
    check(transition, "curve.transition", positive=True)
    check(length, "curve.length", nonnegative=True)
    e = _f(rail_distance)
    if cant is not None:
        check(cant, "curve.cant", nonnegative=True)
        check_le(cant, e, "curve.cant must be < rail_distance")
        angle = cant_to_angle(cant, e)
    elif cant_angle is not None:
        check(cant_angle, "curve.cant_angle", nonnegative=True)
        check_le(cant_angle, jnp.pi / 2, "curve.cant_angle must be < pi/2")
        angle = _f(cant_angle)
    else:
        check(speed, "curve.speed", positive=True)
        check(cant_deficiency, "curve.cant_deficiency")
        h = equilibrium_cant(radius, speed, e) - (0.0 if cant_deficiency is None else _f(cant_deficiency))
        check(h, "curve.cant (from speed and cant_deficiency)", nonnegative=True)
        check_le(h, e, "curve.cant (from speed and cant_deficiency) must be < rail_distance")
        angle = cant_to_angle(h, e)
    sign = 1.0 if direction == "left" else -1.0
    w = 0.1 * _f(transition) if smoothing is None else _f(smoothing)
    return Track(sign / _f(radius), -sign * angle, _f(start), _f(transition), _f(length), w, e, irregularity)
