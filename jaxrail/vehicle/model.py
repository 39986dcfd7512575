"""Equations of motion of a complete railway vehicle: ``VehicleModel.rhs(t, x, args)``.

The model (docs/model.md writes every equation):

* Bodies: wheelsets (lateral y and yaw psi free; vertical z and roll phi follow the
  rigid wheel/rail contact constraint of the `ContactTable`), bogie frames and carbody
  (y, z, phi, theta, psi in ``config="full"``; y, phi, psi in ``config="lateral"``).
  Coordinates are relative to the ideal (design) track centreline at each body's
  nominal position; the reference frame travels with the carbody centre.
* Pose map: q -> (n_bodies, 6) poses (x, y, z, phi, theta, psi).  Wheelset z and phi are
  ``z_rail(s) + z_table(y_rel)`` and ``roll_rail(s) + roll_table(y_rel)`` with
  y_rel = y - alignment(s).  Because the constraint is part of the pose map, the
  lateral components of the normal contact forces (gravitational stiffness, flange
  force) follow exactly by virtual work: Q_y = F_y + F_z dz/dy + M_x dphi/dy.
* Force elements: 3-D bushings at points in space (small-angle kinematics by default, the
  exact rotation matrices with ``kinematics="exact"``), with
  vertical static preloads balancing gravity; bilinear (unloading) dampers; Maxwell yaw
  and lateral dampers (force as an internal state in kN); smoothed axlebox clearance,
  progressive bump stops; anti-roll bar and secondary bending stiffness.  Generalised
  forces are Q = -J^T f with J from ``jax.vjp`` of the element kinematics, so the elastic
  forces derive from a potential (energy-consistent by construction).
* Wheel/rail: normal loads from the quasi-static vertical and roll balance of each
  wheelset; nonlinear creepages (longitudinal, lateral, spin incl. curvature and
  yaw rate); Hertz ellipse from the table's curvatures; any `CreepLaw`; gyroscopic
  moments of the spinning wheelset.
* Track input (``args.track``): alignment, level, roll (cant + cross level) and gauge as
  functions of distance; curvature and its rate give centripetal and yaw pseudo-forces.
"""

from __future__ import annotations

from typing import Any, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxrail._linalg import solve_small
from jaxrail._smooth import softplus
from jaxrail.contact.creep import CreepLaw, Polach
from jaxrail.contact.hertz import hertz_ellipse
from jaxrail._validate import validate
from jaxrail.contact.table import (INTERPOLATED_FIELDS, ContactPoint, ContactTable, PatchPoint, _evaluate_uniform,
                                   check_table_converged)
from jaxrail.vehicle.elements import (bilinear_damper_force, bilinear_damper_velocity, dead_band,
                                      dead_band_potential, progressive_stop_force, progressive_stop_potential,
                                      rotation_hessian, rotation_matrix)
from jaxrail.vehicle.inputs import RunInputs
from jaxrail.vehicle.layout import StateLayout
from jaxrail.vehicle.params import VehicleParams

__all__ = ["VehicleModel", "WheelRailState", "CONFIGS", "NORMAL_CONTACTS", "KINEMATICS"]

CONFIGS = ("full", "lateral")
NORMAL_CONTACTS = ("constraint", "elastic")
KINEMATICS = ("exact", "small_angle")
_BODY_DOFS = {"full": ("y", "z", "phi", "theta", "psi"), "lateral": ("y", "phi", "psi")}
_POSE_INDEX = {"x": 0, "y": 1, "z": 2, "phi": 3, "theta": 4, "psi": 5}
_KN = 1.0e3  # internal damper forces are states in kN


class WheelRailState(eqx.Module):
    """Wheel/rail quantities of every wheel, shape (n_wheelsets, 2) [left, right] (SI).

    Q vertical wheel load [N] (>= 0 in contact; negative before the softplus floor means
    lift-off), Y lateral wheel/rail force on the wheel in the rail plane [N] (+ left; the
    plane rolled by cant and cross level),
    N normal load [N], creepages xi, eta, spin [-, -, 1/m], creep forces Fx, Fy [N] and spin
    moment Mz [N m] in the contact frames, contact angle [rad], lateral contact position on
    the wheel profile [m] (the profile's y, toward the field side) and on the rail,
    semi-axes a, b [m], wear number T-gamma [N], y_rel the wheelset shift relative to the
    rails [m] (shape (n_wheelsets,)), rolling_radius r [m] of each wheel at its contact.
    """

    Q: Array
    Y: Array
    N: Array
    xi: Array
    eta: Array
    spin: Array
    Fx: Array
    Fy: Array
    Mz: Array
    contact_angle: Array
    wheel_contact: Array
    rail_contact: Array
    a: Array
    b: Array
    wear_number: Array
    y_rel: Array
    rolling_radius: Array


def _stack_tables(tables: Sequence[ContactTable]) -> ContactTable:
    shapes = {t.y.shape for t in tables}
    if len(shapes) != 1:
        raise ValueError("VehicleModel: per-wheelset contact tables must have the same number of nodes")
    leaves = [jax.tree.flatten(t)[0] for t in tables]
    treedef = jax.tree.structure(tables[0])
    return jax.tree.unflatten(treedef, [jnp.stack(xs) for xs in zip(*leaves)])


class VehicleModel(eqx.Module):
    """A railway vehicle as one smooth ODE right-hand side.

    Args:
        params: `VehicleParams` (e.g. ``jaxrail.vehicles.high_speed_car()``).
        contact: a `ContactTable` used by every wheelset, or a sequence of one table per
            wheelset (front first; same number of nodes), e.g. worn and new wheels.
        creep: a creep law (default ``Polach()``); ``mu`` lives in the law.
        config: ``"full"`` (frames and carbody with y, z, phi, theta, psi) or ``"lateral"``
            (y, phi, psi only: [Zhang2025]'s 17-DOF set plus damper states).
        speed_state: forward speed (and distance) as states, decelerated by the
            longitudinal creep forces (for DELR, [Loco-hunting] eq. 6).
        gauge_irregularity: evaluate left/right contact at y_rel -+ gauge/2 (two table
            look-ups per wheelset) so gauge irregularities act.
        hertz_method: ``"fast"`` (default, smooth fit, 6e-6 relative) or ``"exact"``.
        spin_moment: apply the creep law's spin moment Mz to the wheelsets (default True;
            False reproduces codes that leave it out, e.g. DYTSI, MODEL.md §4.5).
        normal_contact: ``"constraint"`` (default: wheelset z and roll follow the table's
            rigid-contact z(y), roll(y); normal loads from the quasi-static balance) or
            ``"elastic"`` (wheelset z and roll are coordinates; each normal load follows from
            the penetration, N = N0 (1 + dq/q0)^1.5 with the table patch's N0(y), q0(y), as
            DYTSI does, MODEL.md §4.2; needs a table with a `ContactPatch`).  docs/model.md
            lists where the two differ.
        kinematics: ``"small_angle"`` (default: the bushing deflections linear in the body
            poses, d = B P with the constant connection Jacobian B at the nominal poses, the
            geometric stiffness G of the static preloads as a constant matrix, the yaw
            dampers' lengths exact; `prepare` builds B and G once) or ``"exact"`` (exact
            rotation matrices, forces mapped back with the transposed Jacobian of that map;
            about twice the cost of an rhs evaluation).  The two have the same linearisation
            at the centred equilibrium (measured 1e-17 relative); on German-low track at
            300 km/h the accelerations' RMS agree to 3e-5.  docs/model.md §3a states the
            terms the small-angle form drops and the measurements behind the default.

    Contact patch: when the table carries a `jaxrail.contact.ContactPatch` (e.g.
    `jaxrail.contact.load_rsgeo`), the semi-axes are the tabulated ones scaled by
    (N/N0)^(1/3) and the creep coefficients the tabulated C11, C22, C23, C33; otherwise the
    Hertz ellipse from the table's curvatures and Kalker's coefficients from a/b.

    State: ``x = [q, q_dot, internal]`` (`layout`, `state_names`); internal states are the
    Maxwell damper forces in kN (yaw dampers per bogie and side, then lateral dampers),
    then speed and distance when ``speed_state``.
    """

    params: VehicleParams
    contact: ContactTable
    creep: CreepLaw
    floor_height: Float[Array, ""]
    config: str = eqx.field(static=True, default="full")
    speed_state: bool = eqx.field(static=True, default=False)
    gauge_irregularity: bool = eqx.field(static=True, default=False)
    per_wheelset_tables: bool = eqx.field(static=True, default=False)
    hertz_method: str = eqx.field(static=True, default="fast")
    spin_moment: bool = eqx.field(static=True, default=True)
    normal_contact: str = eqx.field(static=True, default="constraint")
    kinematics: str = eqx.field(static=True, default="small_angle")

    def __init__(self, params: VehicleParams, contact: ContactTable | Sequence[ContactTable],
                 creep: CreepLaw | None = None, *, config: str = "full", speed_state: bool = False,
                 gauge_irregularity: bool = False, hertz_method: str = "fast", floor_height: ArrayLike = 1.2,
                 spin_moment: bool = True, normal_contact: str = "constraint", kinematics: str = "small_angle"):
        if not isinstance(params, VehicleParams):
            raise TypeError(f"VehicleModel.params must be VehicleParams, got {type(params).__name__}")
        if config not in CONFIGS:
            raise ValueError(f"VehicleModel.config must be one of {CONFIGS}, got {config!r}")
        if isinstance(contact, ContactTable):
            self.contact = contact
            self.per_wheelset_tables = contact.y.ndim == 2
            if self.per_wheelset_tables and contact.y.shape[0] != params.n_wheelsets:
                raise ValueError("VehicleModel.contact: stacked tables must have one table per wheelset")
        else:
            tables = list(contact)
            if len(tables) != params.n_wheelsets or not all(isinstance(t, ContactTable) for t in tables):
                raise ValueError(f"VehicleModel.contact: give one ContactTable or {params.n_wheelsets} "
                                 "tables (one per wheelset)")
            self.contact = _stack_tables(tables)
            self.per_wheelset_tables = True
        check_table_converged(self.contact, "VehicleModel.contact")
        validate(params)
        if creep is None:
            creep = Polach()
        if not isinstance(creep, CreepLaw):
            raise TypeError(f"VehicleModel.creep must be a CreepLaw, got {type(creep).__name__}")
        self.params = params
        self.creep = creep
        self.config = config
        self.speed_state = bool(speed_state)
        self.gauge_irregularity = bool(gauge_irregularity)
        self.hertz_method = hertz_method
        self.spin_moment = bool(spin_moment)
        if normal_contact not in NORMAL_CONTACTS:
            raise ValueError(f"VehicleModel.normal_contact must be one of {NORMAL_CONTACTS}, got {normal_contact!r}")
        if normal_contact == "elastic" and self.contact.patch is None:
            raise ValueError("VehicleModel.normal_contact='elastic' needs a contact table with a tabulated patch "
                             "(N0, q0): use contact.load_rsgeo or contact.tabulate_patch")
        self.normal_contact = normal_contact
        if kinematics not in KINEMATICS:
            raise ValueError(f"VehicleModel.kinematics must be one of {KINEMATICS}, got {kinematics!r}")
        self.kinematics = kinematics
        self.floor_height = jnp.asarray(floor_height, dtype=jnp.result_type(float))

    def validate(self) -> "VehicleModel":
        """Run every construction check again (parameters, creep law, contact table),
        e.g. after ``eqx.tree_at``; returns self.  ``simulate`` and the stability
        functions call it on concrete models."""
        validate(self)
        check_table_converged(self.contact, "VehicleModel.contact")
        return self

    # ================================================================ layout
    @property
    def n_wheelsets(self) -> int:
        return self.params.n_wheelsets

    @property
    def n_bogies(self) -> int:
        return self.params.n_bogies

    @property
    def body_names(self) -> tuple[str, ...]:
        return (tuple(f"wheelset{i}" for i in range(self.n_wheelsets))
                + tuple(f"frame{j}" for j in range(self.n_bogies)) + ("carbody",))

    def _coordinates(self) -> list[tuple[str, str]]:
        coords = []
        ws = ("y", "z", "phi", "psi") if self.normal_contact == "elastic" else ("y", "psi")
        for i in range(self.n_wheelsets):
            coords += [(f"wheelset{i}", d) for d in ws]
        for j in range(self.n_bogies):
            coords += [(f"frame{j}", d) for d in _BODY_DOFS[self.config]]
        coords += [("carbody", d) for d in _BODY_DOFS[self.config]]
        return coords

    @property
    def n_yaw_dampers(self) -> int:
        """Internal force states of the yaw dampers: 2 per bogie for Maxwell elements, else 0."""
        yd = self.params.yaw_damper
        return 0 if yd is None or not yd.maxwell else 2 * self.n_bogies

    @property
    def n_lateral_maxwell(self) -> int:
        return self.n_bogies if self.params.secondary.lateral_damper_maxwell else 0

    def _internal(self) -> list[tuple[str, str]]:
        out = []
        for j in range(self.n_yaw_dampers // 2):
            out += [(f"yaw_damper{j}{side}", "force_kN") for side in ("L", "R")]
        for j in range(self.n_lateral_maxwell):
            out.append((f"lateral_damper{j}", "force_kN"))
        if self.speed_state:
            out += [("vehicle", "speed"), ("vehicle", "distance")]
        return out

    @property
    def layout(self) -> StateLayout:
        """Named state layout (positions, velocities, internal states)."""
        return StateLayout.build(self._coordinates(), self._internal())

    @property
    def n_states(self) -> int:
        return 2 * len(self._coordinates()) + len(self._internal())

    @property
    def state_names(self) -> tuple[str, ...]:
        return self.layout.names

    def replace(self, **changes: Any) -> "VehicleModel":
        """Copy with parameters replaced, e.g. ``model.replace(primary__kx=1e7)``."""
        return eqx.tree_at(lambda m: m.params, self, self.params.replace(**changes))

    def inputs(self, speed: ArrayLike, track: Any = None, s0: ArrayLike = 0.0) -> RunInputs:
        """Running conditions (the ``args`` of `rhs`): speed [m/s] or a speed profile, track."""
        return RunInputs(speed=speed, track=track, s0=jnp.asarray(s0, dtype=jnp.result_type(float)))

    def equilibrium_state(self, args: RunInputs | None = None) -> Array:
        """The nominal state: zero displacements (the static equilibrium on straight track,
        preloads balance gravity), zero damper forces; speed and distance from ``args``.

        With ``normal_contact="elastic"`` it is the rigid-contact position, where each wheel
        carries the table's N0(0) rather than its share of the weight; the static equilibrium
        lies a few 1e-8 m away (`jaxrail.stability.equilibrium`)."""
        x = jnp.zeros(self.n_states, dtype=jnp.result_type(float))
        if self.speed_state:
            v0 = jnp.asarray(30.0) if args is None else args.speed_at(0.0)
            s0 = jnp.asarray(0.0) if args is None else args.s0
            x = x.at[-2].set(v0).at[-1].set(s0)
        return x

    # ================================================================ geometry
    def _static_geometry(self):
        """Nominal CG positions (n_bodies, 3), masses and inertias (n_bodies, 6) in pose space."""
        p = self.params
        xw = p.wheelset_positions()
        nw, nb = self.n_wheelsets, self.n_bogies
        dt = xw.dtype
        cg = jnp.concatenate([
            jnp.stack([xw, jnp.zeros(nw, dt), jnp.full(nw, p.wheelset.radius, dt)], axis=1),
            jnp.stack([p.bogie_positions, jnp.zeros(nb, dt), jnp.full(nb, p.frame.cg_height, dt)], axis=1),
            jnp.stack([jnp.zeros((), dt), jnp.zeros((), dt), p.carbody.cg_height])[None],
        ])
        w, f, c = p.wheelset, p.frame, p.carbody
        inertia = jnp.concatenate([
            jnp.tile(jnp.stack([w.mass, w.mass, w.mass, w.roll_inertia, w.spin_inertia, w.yaw_inertia]), (nw, 1)),
            jnp.tile(jnp.stack([f.mass, f.mass, f.mass, f.roll_inertia, f.pitch_inertia, f.yaw_inertia]), (nb, 1)),
            jnp.stack([c.mass, c.mass, c.mass, c.roll_inertia, c.pitch_inertia, c.yaw_inertia])[None],
        ])
        return cg, inertia

    def coordinate_inertia(self) -> Array:
        """Diagonal inertia [kg or kg m^2] of each generalised coordinate, in layout order
        (the mass matrix of `rhs`, which is diagonal)."""
        _, inertia = self._static_geometry()
        bi, pi = self._q_index()
        return inertia[bi, pi]

    def _q_index(self):
        """Static map from reduced coordinates to pose entries: (body index, pose index)."""
        names = self.body_names
        bi, pi = [], []
        for body, dof in self._coordinates():
            bi.append(names.index(body))
            pi.append(_POSE_INDEX[dof])
        return np.asarray(bi), np.asarray(pi)

    def _track_state(self, args: RunInputs, s: Array):
        """Track quantities at distance(s) s (zeros for ideal straight track)."""
        names = ("alignment", "alignment_ds", "level", "level_ds", "roll", "roll_ds", "gauge", "gauge_ds",
                 "curvature", "curvature_ds")
        if args is None or args.track is None:
            z = jnp.zeros_like(s)
            return {k: z for k in names}
        ts = jax.vmap(args.track)(jnp.atleast_1d(s))
        return {k: jnp.reshape(getattr(ts, k), jnp.shape(s)) for k in names}

    def _evaluate_fields(self, point_type, values: Array, spline_m: Array, y_left: Array, y_right: Array):
        """Tabulated fields of every wheelset as ``point_type`` tuples: the left wheel's at
        y_left, the right wheel's at y_right (one spline evaluation, as `ContactTable.at`)."""
        yg = self.contact.y
        at = lambda g, v, m, y: point_type(*_evaluate_uniform(g, v, m, jnp.asarray(y, g.dtype)))  # noqa: E731
        if self.per_wheelset_tables:
            at = jax.vmap(at)
        left = at(yg, values, spline_m, y_left)
        right = left if y_right is y_left else at(yg, values, spline_m, y_right)
        return left, right

    def _contact_at(self, y_left: Array, y_right: Array, values: Array):
        """Contact quantities of every wheelset: left fields at y_left, right at y_right.

        ``values``: the table's interpolated fields stacked once (`prepare`)."""
        tab = self.contact
        cl, cr = self._evaluate_fields(ContactPoint, values, tab.spline_m, y_left, y_right)
        if self.per_wheelset_tables:
            r0l, r0r = tab.r0_left, tab.r0_right
        else:
            r0l = jnp.broadcast_to(tab.r0_left, y_left.shape)
            r0r = jnp.broadcast_to(tab.r0_right, y_left.shape)
        return cl, cr, r0l, r0r

    def _patch(self, N: Array, r: Array, curv_w: Array, curv_r: Array, pt):
        """Semi-axes a, b [m] (n_wheelsets, 2) and the Kalker coefficients (or None).

        From the table's `ContactPatch` when it has one: the tabulated semi-axes scaled by
        (N/N0)^(1/3) and the tabulated C11, C22, C23, C33; otherwise the Hertz ellipse from
        the curvatures (Kalker's coefficients then follow from a/b in the creep law)."""
        cs = self.params.contact
        if pt is None:
            hz = hertz_ellipse(N, wheel_radius=r, wheel_curvature=curv_w, rail_curvature=curv_r, E=cs.young,
                               nu=cs.poisson, method=self.hertz_method)
            return hz.a, hz.b, None
        two = _two_wheels(*pt)
        # the load floored as hertz_ellipse floors it (softplus, 1e-3 N): a, b > 0 on a lifted wheel
        scale = jnp.cbrt(softplus(N, 1e-3) / two("normal_load"))
        kalker = tuple(two(q) for q in ("c11", "c22", "c23", "c33"))
        return two("a") * scale, two("b") * scale, kalker

    def _table_height_at_centre(self) -> Array:
        """Axle height z_table(0) of each wheelset's table: the nominal (zero) height."""
        tab = self.contact
        i = INTERPOLATED_FIELDS.index("z")
        one = lambda t: _evaluate_uniform(t.y, t.z[None], t.spline_m[i:i + 1], jnp.zeros((), t.y.dtype))[0]  # noqa
        if self.per_wheelset_tables:
            return jax.vmap(one)(tab)
        return one(tab)

    def _track_inputs(self, args: RunInputs, s: Array):
        """The track under the vehicle at carbody distance s [m]: ``(at the carbody centre,
        at each wheelset)``, the `_track_state` dictionaries the poses need (one evaluation of
        the track at all n_wheelsets + 1 points)."""
        at = self._track_state(args, jnp.concatenate([jnp.reshape(s, (1,)), s + self.params.wheelset_positions()]))
        return {k: v[0] for k, v in at.items()}, {k: v[1:] for k, v in at.items()}

    def _poses(self, q: Array, s: Array, args: RunInputs, geo=None):
        """Body poses (n_bodies, 6) from coordinates q at carbody distance s.

        Also returns the wheelset-relative quantities needed by the contact.  ``geo``: the
        parameter-only quantities of `prepare` (computed here when None)."""
        return self._poses_on(q, self._track_inputs(args, s), geo)

    def _poses_on(self, q: Array, track, geo=None):
        """`_poses` on given track inputs (`_track_inputs`): `_evaluate` differentiates the
        track once along s (its rate V d/ds) and linearises only this map in (q, track)."""
        if geo is None:
            geo = self.prepare()
        p = self.params
        nw = self.n_wheelsets
        bi, pi = self._q_index()
        n_bodies = nw + self.n_bogies + 1
        xw = p.wheelset_positions()
        xb = p.bogie_positions
        x_all = jnp.concatenate([xw, xb, jnp.zeros((1,), xw.dtype)])
        # ideal curve: offset and heading of the design centreline at each body (Taylor about s)
        tr0, trw = track
        kap, kap_ds = tr0["curvature"], tr0["curvature_ds"]
        y_curve = kap * x_all ** 2 / 2 + kap_ds * x_all ** 3 / 6
        psi_curve = kap * x_all + kap_ds * x_all ** 2 / 2
        P = jnp.zeros((n_bodies, 6), q.dtype).at[bi, pi].add(q)
        P = P.at[:, 1].add(y_curve).at[:, 5].add(psi_curve)
        # wheelsets: constraint from the contact table
        y_w = P[:nw, 1] - y_curve[:nw]
        # the rail plane is rolled by phi_t (cant + cross level) about the centreline: the
        # shift along the plane is u = y + r0 phi_t - alignment, and the axle rises by u phi_t
        r0w = p.wheelset.radius
        y_rel = y_w - trw["alignment"] + r0w * trw["roll"]
        if self.gauge_irregularity:
            yl, yr = y_rel - trw["gauge"] / 2, y_rel + trw["gauge"] / 2
        else:
            yl = yr = y_rel
        cl, cr, r0l, r0r = self._contact_at(yl, yr, geo["table_values"])
        if self.gauge_irregularity:
            z_tab, roll_tab = (cl.z + cr.z) / 2, (cl.roll + cr.roll) / 2
        else:
            z_tab, roll_tab = cl.z, cl.roll
        z_tab = z_tab - geo["z0_table"]
        z_rail = trw["level"] + y_rel * trw["roll"]
        aux = dict(y_rel=y_rel, y_left=yl, y_right=yr, cl=cl, cr=cr, r0l=r0l, r0r=r0r, track_w=trw, track_c=tr0)
        if self.normal_contact == "elastic":
            # z, roll are coordinates (absolute, on the rolled rail plane); their departures
            # from the rigid-contact position give the penetrations
            P = P.at[:nw, 2].add(z_rail).at[:nw, 3].add(trw["roll"])
            aux["dz_contact"] = P[:nw, 2] - (z_rail + z_tab)
            aux["droll_contact"] = P[:nw, 3] - (trw["roll"] + roll_tab)
        else:
            P = P.at[:nw, 2].set(z_rail + z_tab).at[:nw, 3].set(trw["roll"] + roll_tab)
        return P, aux

    # ================================================================ elements
    def _element_points(self):
        """Static connectivity and nominal points of all translational elements."""
        p = self.params
        nw, nb, na = self.n_wheelsets, self.n_bogies, p.n_axles_per_bogie
        xw = p.wheelset_positions()
        b1, b2 = p.primary.semi_spacing, p.secondary.semi_spacing
        iw = np.arange(nw)
        jb = np.repeat(np.arange(nb), na)                     # bogie of each wheelset
        frame_of = nw + jb
        # primary bushings: wheelset (A) - frame (B), two per wheelset [left, right]
        prim_A = np.repeat(iw, 2)
        prim_B = np.repeat(frame_of, 2)
        side = jnp.tile(jnp.array([1.0, -1.0], xw.dtype), nw)
        prim_loc = jnp.stack([jnp.repeat(xw, 2), side * b1, jnp.full(2 * nw, p.primary.height, xw.dtype)], axis=1)
        # secondary air springs: frame (A) - carbody (B), two per bogie
        sec_A = np.repeat(nw + np.arange(nb), 2)
        sec_B = np.full(2 * nb, nw + nb)
        side_b = jnp.tile(jnp.array([1.0, -1.0], xw.dtype), nb)
        sec_loc = jnp.stack([jnp.repeat(p.bogie_positions, 2), side_b * b2,
                             jnp.full(2 * nb, p.secondary.height, xw.dtype)], axis=1)
        # lateral damper and bump stop: frame - carbody at the bogie centre
        lat_loc = jnp.stack([p.bogie_positions, jnp.zeros(nb, xw.dtype),
                             jnp.full(nb, p.secondary.lateral_damper.height, xw.dtype)], axis=1)
        return dict(prim=(prim_A, prim_B, prim_loc), sec=(sec_A, sec_B, sec_loc),
                    lat=(nw + np.arange(nb), np.full(nb, nw + nb), lat_loc))

    def _yaw_damper_ends(self):
        """Frame-end and carbody-end points (2 nb, 3) of the yaw dampers [bogie, side]."""
        yd = self.params.yaw_damper
        xb = self.params.bogie_positions
        nb = self.n_bogies
        sig = jnp.tile(jnp.array([1.0, -1.0], xb.dtype), nb)            # side: +1 left
        xbr = jnp.repeat(xb, 2)
        toward_centre = -jnp.sign(xbr) + (xbr == 0)                     # +1 for a rear bogie
        lc, ls = yd.length * jnp.cos(yd.angle), yd.length * jnp.sin(yd.angle)
        h = jnp.full(2 * nb, yd.damper.height, xb.dtype)
        b = yd.semi_spacing
        if yd.layout in ("OI", "OO"):
            spread = 1.0 if yd.layout == "OI" else -1.0
            pf = jnp.stack([xbr + toward_centre * yd.frame_offset, sig * b, h], axis=1)
            pc = pf + jnp.stack([toward_centre * lc, spread * sig * ls, 0 * h], axis=1)
        elif yd.layout == "general":                                     # the layout as data
            w, s_y, a = yd.coefficients[0], yd.coefficients[1], yd.coefficients[2]
            e_x = w * sig + (1.0 - w) * toward_centre
            pf = jnp.stack([xbr + e_x * (yd.frame_offset - a * lc), sig * b, h], axis=1)
            pc = pf + jnp.stack([e_x * lc, s_y * sig * ls, 0 * h], axis=1)
        elif yd.layout == "SS":
            pf = jnp.stack([xbr + sig * yd.frame_offset, sig * b, h], axis=1)
            pc = pf + jnp.stack([sig * lc, sig * ls, 0 * h], axis=1)
        else:  # ASS
            pc = jnp.stack([xbr + sig * yd.frame_offset, sig * (b + ls), h], axis=1)
            pf = pc - jnp.stack([sig * lc, sig * ls, 0 * h], axis=1)
        return pf, pc

    def _preloads(self, cg):
        """Static vertical preloads [N] of primary (2 nw,) and secondary (2 nb,) springs.

        Minimum-norm load shares satisfying vertical force and pitch-moment balance of the
        carbody (over the bogies) and of each frame (over its axles); split equally between
        the two sides."""
        p = self.params
        g = p.gravity
        xb = p.bogie_positions
        nb, na = self.n_bogies, p.n_axles_per_bogie

        def share(total, x, x_cg):
            n = x.shape[0]
            if n == 1:
                return jnp.atleast_1d(total)
            A = jnp.stack([jnp.ones_like(x), x])
            rhs = jnp.stack([total, total * x_cg])
            return A.T @ solve_small(A @ A.T, rhs)

        bogie_loads = share(p.carbody.mass * g, xb, jnp.zeros((), xb.dtype))          # (nb,)
        frame_total = bogie_loads + p.frame.mass * g
        axle_loads = jax.vmap(lambda T: share(T, p.axle_positions, jnp.zeros((), xb.dtype)))(frame_total)
        return jnp.repeat(axle_loads.reshape(-1) / 2, 2), jnp.repeat(bogie_loads / 2, 2)

    def _kinematics(self, P: Array, geo, yaw_ends: bool = False) -> dict[str, Array]:
        """Deflections of all elements for body poses P (n_bodies, 6).

        ``yaw_ends``: the yaw dampers' relative end displacements (2 nb, 3) ("yaw_rel") in place
        of their elongations ("yaw"), for the small-angle matrices."""
        cg = geo["cg"]
        R = jax.vmap(rotation_matrix)(P[:, 3], P[:, 4], P[:, 5])          # (n_bodies, 3, 3)
        t = P[:, :3]

        def point(body, loc):  # displaced position of the point `loc` fixed to `body`
            r = loc - cg[body]
            return cg[body] + t[body] + jnp.einsum("eij,ej->ei", R[body], r)

        def bushing(group):
            A, B, loc = geo["points"][group]
            return point(A, loc) - point(B, loc)

        out = dict(prim=bushing("prim"), sec=bushing("sec"), lat=bushing("lat")[:, 1], z_cg=t[:, 2])
        nw, nb = self.n_wheelsets, self.n_bogies
        frames = nw + np.arange(nb)
        out["rel_yaw"] = P[frames, 5] - P[-1, 5]
        out["rel_roll"] = P[frames, 3] - P[-1, 3]
        if self.params.yaw_damper is not None:
            pf, pc = geo["yaw_ends"]
            fb = np.repeat(frames, 2)
            cb = np.full(2 * nb, nw + nb)
            vec = point(cb, pc) - point(fb, pf)
            if yaw_ends:
                out["yaw_rel"] = vec - (pc - pf)
            else:
                L0 = jnp.linalg.norm(pc - pf, axis=1)
                out["yaw"] = jnp.linalg.norm(vec, axis=1) - L0
        return out

    def _deflection_layout(self, yaw_ends: bool = False) -> tuple[tuple[str, tuple[int, ...]], ...]:
        """Static names and shapes of the deflections `_kinematics` returns (the rows of the
        small-angle connection Jacobian B; with ``yaw_ends`` the yaw dampers' relative end
        displacements (2 nb, 3) in place of their elongations)."""
        nw, nb = self.n_wheelsets, self.n_bogies
        lay = [("prim", (2 * nw, 3)), ("sec", (2 * nb, 3)), ("lat", (nb,)), ("z_cg", (nw + nb + 1,)),
               ("rel_yaw", (nb,)), ("rel_roll", (nb,))]
        if self.params.yaw_damper is not None:
            lay.append(("yaw_rel", (2 * nb, 3)) if yaw_ends else ("yaw", (2 * nb,)))
        return tuple(lay)

    def _pack(self, d: dict[str, Array], yaw_ends: bool = False) -> Array:
        """Deflections (or element forces) as one vector in `_deflection_layout` order."""
        return jnp.concatenate([jnp.reshape(d[k], (-1,)) for k, _ in self._deflection_layout(yaw_ends)])

    def _unpack(self, v: Array, yaw_ends: bool = False) -> dict[str, Array]:
        out, i = {}, 0
        for k, shape in self._deflection_layout(yaw_ends):
            n = int(np.prod(shape))
            out[k] = jnp.reshape(v[i:i + n], shape)
            i += n
        return out

    def _small_angle_matrices(self, geo) -> tuple[Array, Array]:
        """Connection Jacobian B (n_rows, 6 n_bodies) and geometric stiffness
        G = d^2 (f0 . d)/dP^2 (6 n_bodies, 6 n_bodies) of the exact kinematics at the nominal
        poses P = 0, f0 the element forces at rest (the static preloads).

        B's rows are the bushing deflections and, for the yaw dampers, the relative
        displacement of their two ends (their elongation, a length, stays exact).  With these,
        pose forces -(B^T f + G P) have the exact model's linearisation about P = 0
        (docs/model.md, "Small-angle kinematics")."""
        n_bodies = self.n_wheelsets + self.n_bogies + 1
        dt = geo["cg"].dtype
        P0 = jnp.zeros(6 * n_bodies, dt)
        poses = lambda Pf: jnp.reshape(Pf, (n_bodies, 6))  # noqa: E731
        B = jax.jacfwd(lambda Pf: self._pack(self._kinematics(poses(Pf), geo, yaw_ends=True), yaw_ends=True))(P0)
        d0 = self._unpack(jnp.zeros(sum(int(np.prod(s)) for _, s in self._deflection_layout()), dt))
        internal0 = jnp.zeros(self.n_yaw_dampers + self.n_lateral_maxwell, dt)
        f0 = self._element_forces(d0, d0, internal0, geo)[0]
        return B, self._preload_geometric_stiffness(f0, geo)

    def _preload_geometric_stiffness(self, f0: dict[str, Array], geo) -> Array:
        """G = d^2 (f0 . d)/dP^2 at P = 0 (6 n_bodies, 6 n_bodies), written out.

        Only the bushings (primary, secondary, lateral) bend their deflection with the
        rotations: for a point at arm r from the CG of body b, d^2 (R r)_k / dw_a dw_b =
        sum_j r_j T[k, j, a, b] (`rotation_hessian`), and the element force f0 acts with + on
        body A and - on body B; the other deflections (CG heights, relative roll and yaw) are
        linear in P, and the yaw dampers are unloaded at rest (their length stays exact).
        Equal to the autodiff Hessian to rounding (tests/test_small_angle.py)."""
        nw, nb = self.n_wheelsets, self.n_bogies
        n_bodies = nw + nb + 1
        cg = geo["cg"]
        T = jnp.asarray(rotation_hessian(), cg.dtype)
        blocks = jnp.zeros((n_bodies, 3, 3), cg.dtype)
        for group in ("prim", "sec", "lat"):
            A, B, loc = geo["points"][group]
            f = f0[group]
            if f.ndim == 1:                       # the lateral element: a force along y
                f = jnp.stack([jnp.zeros_like(f), f, jnp.zeros_like(f)], axis=1)
            blocks = blocks.at[A].add(jnp.einsum("ek,ej,kjab->eab", f, loc - cg[A], T))
            blocks = blocks.at[B].add(-jnp.einsum("ek,ej,kjab->eab", f, loc - cg[B], T))
        G = jnp.zeros((n_bodies, 6, n_bodies, 6), cg.dtype)
        body = np.arange(n_bodies)
        G = G.at[body, 3:, body, 3:].set(blocks)
        return jnp.reshape(G, (6 * n_bodies, 6 * n_bodies))

    def _small_angle_deflections(self, P: Array, Pdot: Array, geo):
        """Deflections and rates with the small-angle kinematics: ``(d, dd, yaw_unit)``.

        d = B P and d_dot = B P_dot (one product); each yaw damper's elongation is the exact
        length of its end-to-end vector (p_c - p_f) + B_yaw P, minus L0, with rate u . B_yaw P_dot
        (u the unit vector, returned for the force map `_small_angle_pose_forces`)."""
        v = geo["B"] @ jnp.stack([P.reshape(-1), Pdot.reshape(-1)], axis=1)
        d, dd = self._unpack(v[:, 0], yaw_ends=True), self._unpack(v[:, 1], yaw_ends=True)
        unit = None
        if self.params.yaw_damper is not None:
            pf, pc = geo["yaw_ends"]
            vec = (pc - pf) + d.pop("yaw_rel")
            length = jnp.linalg.norm(vec, axis=1)
            unit = vec / length[:, None]
            d["yaw"] = length - jnp.linalg.norm(pc - pf, axis=1)
            dd["yaw"] = jnp.sum(unit * dd.pop("yaw_rel"), axis=1)
        return d, dd, unit

    def _small_angle_pose_forces(self, forces: dict[str, Array], P: Array, unit, geo) -> Array:
        """B^T f + G P (n_bodies, 6): the element forces mapped to the poses (the yaw damper
        forces along their unit vectors)."""
        f = dict(forces)
        if unit is not None:
            f["yaw_rel"] = f.pop("yaw")[:, None] * unit
        return jnp.reshape(geo["B"].T @ self._pack(f, yaw_ends=True) + geo["G"] @ P.reshape(-1), P.shape)

    def prepare(self) -> dict:
        """The parts of `rhs` that depend only on the parameters and tables, not on (t, x, args).

        Nominal CGs and inertias, element points, yaw-damper ends, static preloads, the
        tables' nominal axle heights and their interpolated fields stacked for one spline
        evaluation.  `rhs`, `signals` and `wheel_rail` compute them when ``prepared`` is None;
        `jaxrail.simulate` computes them once per run and passes them in (bit-for-bit identical
        results; in the batched solve no measurable speed-up, bench_model: 9.7 vs 9.5 µs per
        evaluation at batch 1024, as XLA already hoists most of it).  Differentiable in the
        parameters like everything else.
        """
        geo = self._geometry()
        geo["z0_table"] = self._table_height_at_centre()
        tab = self.contact
        geo["table_values"] = jnp.stack([getattr(tab, k) for k in INTERPOLATED_FIELDS], axis=-2)
        if tab.patch is not None:
            geo["patch_values"] = tab.patch.values()
        if self.kinematics == "small_angle":
            geo["B"], geo["G"] = self._small_angle_matrices(geo)
        return geo

    def _geometry(self):
        cg, inertia = self._static_geometry()
        geo = dict(cg=cg, inertia=inertia, points=self._element_points())
        if self.params.yaw_damper is not None:
            geo["yaw_ends"] = self._yaw_damper_ends()
        geo["preload_prim"], geo["preload_sec"] = self._preloads(cg)
        return geo

    def _element_forces(self, d, dd, internal, geo):
        """Element forces (same structure as the deflections) and internal-state rates."""
        p = self.params
        sm = p.smoothing
        pr, se = p.primary, p.secondary
        dt = d["prim"].dtype
        nb = self.n_bogies
        fac_p = p.primary_factor.reshape(-1)                                      # (2 nw,) [ws, side]
        # primary bushings
        k_p = jnp.stack([pr.kx, pr.ky, pr.kz])
        c_p = jnp.stack([pr.cx, pr.cy, jnp.zeros((), dt)])
        vd = pr.vertical_damper
        f_prim = fac_p[:, None] * (k_p * d["prim"]) + c_p * dd["prim"]
        f_prim = f_prim.at[:, 1].add(fac_p * pr.clearance_stiffness
                                     * dead_band(d["prim"][:, 1], pr.lateral_clearance, sm.clearance))
        f_prim = f_prim.at[:, 2].add(bilinear_damper_force(dd["prim"][:, 2], vd.damping, vd.unloaded_damping,
                                                           vd.unload_velocity, sm.damper_velocity))
        f_prim = f_prim.at[:, 2].add(geo["preload_prim"])
        # secondary air springs + vertical dampers
        k_s = jnp.stack([se.kx, se.ky, se.kz])
        sv = se.vertical_damper
        f_sec = k_s * d["sec"]
        f_sec = f_sec.at[:, 2].add(bilinear_damper_force(dd["sec"][:, 2], sv.damping, sv.unloaded_damping,
                                                         sv.unload_velocity, sm.damper_velocity))
        f_sec = f_sec.at[:, 2].add(geo["preload_sec"])
        # lateral: bump stop (+ plain or Maxwell damper)
        bs = se.bump_stop
        f_lat = progressive_stop_force(d["lat"], bs.clearance, bs.deflections, bs.forces, sm.clearance)
        ld = se.lateral_damper
        rates = []
        n_yd = self.n_yaw_dampers
        f_yaw = None
        if p.yaw_damper is not None and not p.yaw_damper.maxwell:    # Kelvin: spring + damper
            yd = p.yaw_damper.damper
            F = p.yaw_damper.stiffness * d["yaw"] + bilinear_damper_force(
                dd["yaw"], yd.damping, yd.unloaded_damping, yd.unload_velocity, sm.damper_velocity)
            f_yaw = p.yaw_damper_factor.reshape(-1) * F
        elif p.yaw_damper is not None:
            yd = p.yaw_damper.damper
            F = internal[:n_yd] * _KN
            v_dash = bilinear_damper_velocity(F, yd.damping, yd.unloaded_damping, yd.unload_velocity,
                                              sm.damper_velocity)
            rates.append(yd.series_stiffness * (dd["yaw"] - v_dash) / _KN)
            f_yaw = p.yaw_damper_factor.reshape(-1) * F
        if se.lateral_damper_maxwell:
            F = internal[n_yd:n_yd + nb] * _KN
            v_dash = bilinear_damper_velocity(F, ld.damping, ld.unloaded_damping, ld.unload_velocity,
                                              sm.damper_velocity)
            rates.append(ld.series_stiffness * (dd["lat"] - v_dash) / _KN)
            f_lat = f_lat + p.lateral_damper_factor * F
        else:
            f_lat = f_lat + p.lateral_damper_factor * bilinear_damper_force(
                dd["lat"], ld.damping, ld.unloaded_damping, ld.unload_velocity, sm.damper_velocity)
        forces = dict(prim=f_prim, sec=f_sec, lat=f_lat, z_cg=geo["inertia"][:, 0] * p.gravity,
                      rel_yaw=se.bending_stiffness * d["rel_yaw"], rel_roll=se.antiroll_stiffness * d["rel_roll"])
        if f_yaw is not None:
            forces["yaw"] = f_yaw
        rate = jnp.concatenate(rates) if rates else jnp.zeros((0,), dt)
        return forces, rate

    # ================================================================ wheel/rail
    def _wheel_rail(self, P, Pdot, W_nc, aux, V, dz_dy, dphi_dy, f_flange_sides, geo):
        """Contact forces on the wheelsets: pose-space wrench (nw, 6) and WheelRailState.

        ``f_flange_sides`` = (left, right) magnitudes [N] of the flange safety spring (already
        in ``W_nc``), only for the reported Y."""
        p = self.params
        nw = self.n_wheelsets
        cs = p.contact
        cl, cr = aux["cl"], aux["cr"]
        trw = aux["track_w"]
        r0 = (aux["r0l"] + aux["r0r"]) / 2
        y_rel = aux["y_rel"]
        # rates relative to the rails
        xw = p.wheelset_positions()
        tr0 = aux["track_c"]
        y_curve_dot = V * (tr0["curvature_ds"] * xw ** 2 / 2)
        ydot_rel = Pdot[:nw, 1] - y_curve_dot - V * trw["alignment_ds"]
        psi_rel = P[:nw, 5] - (tr0["curvature"] * xw + tr0["curvature_ds"] * xw ** 2 / 2) - trw["alignment_ds"]
        yaw_rate = Pdot[:nw, 5] - V * (tr0["curvature_ds"] * xw) + V * trw["curvature"]  # absolute yaw rate
        roll_rate = Pdot[:nw, 3]
        # normal loads from the quasi-static vertical and roll balance of each wheelset
        rl, rr = cl.r_left, cr.r_right
        a_l, a_r = cl.y_contact_left - y_rel, cr.y_contact_right - y_rel
        dl, dr = cl.contact_angle_left, cr.contact_angle_right
        Omega = V / r0
        M_gyro_x = p.wheelset.spin_inertia * Omega * yaw_rate
        Fz, Fy, Mx = W_nc[:, 2], W_nc[:, 1], W_nc[:, 3] + M_gyro_x
        delta = jnp.stack([dl, dr], axis=1)
        r = jnp.stack([rl, rr], axis=1)
        arm = jnp.stack([a_l, a_r], axis=1)
        sgn = jnp.array([-1.0, 1.0], r.dtype)  # n_L = (0, -sin, cos), n_R = (0, +sin, cos)
        pt = None
        if self.contact.patch is not None:
            pt = self._evaluate_fields(PatchPoint, geo["patch_values"], self.contact.patch.spline_m,
                                       aux["y_left"], aux["y_right"])
        elastic = self.normal_contact == "elastic"
        if elastic:
            phi_t = trw["roll"][:, None]
            N, normal_wrench = _elastic_normal_loads(_two_wheels(*pt), delta, sgn, phi_t, r, arm,
                                                     aux["dz_contact"][:, None], aux["droll_contact"][:, None])
            Q = N * jnp.cos(delta)
            Qpos = Q
        else:
            rbar = (rl + rr) / 2
            QL = (-Mx + rbar * Fy + a_r * Fz) / (a_l - a_r)
            QR = -Fz - QL
            Q = jnp.stack([QL, QR], axis=1)
            Qpos = softplus(Q, p.smoothing.load)
            N = Qpos / jnp.cos(delta)
        # creepages (contact frames x, t, n; n into the wheel)
        xi = 1.0 - r / r0[:, None] - arm * yaw_rate[:, None] / V
        if elastic:
            # slip of the wheel's contact point relative to the rail, projected on the tangent
            # t = (0, cos d, -sgn sin d): z and roll are free (MODEL.md §4.3)
            roll_rate_rel = roll_rate - V * trw["roll_ds"]
            v_y = (ydot_rel - V * psi_rel)[:, None] + r * roll_rate_rel[:, None]
            v_z = (Pdot[:nw, 2] - V * trw["level_ds"])[:, None] + arm * roll_rate_rel[:, None]
            eta = (v_y * jnp.cos(delta) - sgn * v_z * jnp.sin(delta)) / V
        else:
            eta = ((ydot_rel / V - psi_rel)[:, None] + r * roll_rate[:, None] / V) / jnp.cos(delta)
        spin = (yaw_rate[:, None] * jnp.cos(delta) + sgn * Omega[:, None] * jnp.sin(delta)) / V
        # Hertz ellipse and creep law
        curv_w = jnp.stack([cl.curvature_wheel_left, cr.curvature_wheel_right], axis=1)
        curv_r = jnp.stack([cl.curvature_rail_left, cr.curvature_rail_right], axis=1)
        a_c, b_c, kalker = self._patch(N, r, curv_w, curv_r, pt)
        cf = self.creep(creepages=(xi, eta, spin), normal_load=N, a=a_c, b=b_c, G=cs.shear_modulus,
                        nu=cs.poisson, speed=V, kalker=kalker)
        Mz = cf.Mz if self.spin_moment else jnp.zeros_like(cf.Mz)
        # wrench on the wheelset about its centre (track frame)
        ty = jnp.cos(delta)
        tz = -sgn * jnp.sin(delta)          # t_L = (0, cos, sin), t_R = (0, cos, -sin)
        ny, nz = sgn * jnp.sin(delta), jnp.cos(delta)
        Fx_w = cf.Fx
        Fy_w = cf.Fy * ty
        Fz_w = cf.Fy * tz
        rho_y, rho_z = arm, -r
        Mx_w = rho_y * Fz_w - rho_z * Fy_w
        My_w = rho_z * Fx_w + Mz * ny
        Mz_w = -rho_y * Fx_w + Mz * nz
        wrench = jnp.stack([Fx_w.sum(1), Fy_w.sum(1), Fz_w.sum(1), Mx_w.sum(1), My_w.sum(1), Mz_w.sum(1)], axis=1)
        if elastic:
            wrench = wrench + normal_wrench
        # gyroscopic moments of the spinning wheelset (workless)
        wrench = wrench.at[:, 3].add(M_gyro_x).at[:, 5].add(-p.wheelset.spin_inertia * Omega * roll_rate)
        # lateral wheel/rail force on the wheel (track frame): normal + creep.  The total
        # lateral normal force of a wheelset follows from virtual work on the constraint
        # (the normal forces do no work): Y_n = F_z dz/dy + M_x dphi/dy; it is split between
        # the wheels as -Q_L tan d_L + c and Q_R tan d_R + c with a common correction c.
        # The normal forces balance the vertical force and roll moment of everything else,
        # the creep forces' own vertical and roll parts included (the tangent planes are
        # tilted by the contact angles), so those reach Y through the constraint as well.
        Yn_split = -Qpos * jnp.tan(delta) * jnp.array([1.0, -1.0], r.dtype)
        if elastic:       # the normal forces are explicit: no constraint correction
            corr = jnp.zeros_like(Yn_split[:, 0])
        else:
            Yn_total = (Fz + Fz_w.sum(1)) * dz_dy + (Mx + Mx_w.sum(1)) * dphi_dy
            corr = (Yn_total - Yn_split.sum(1)) / 2
        # the flange safety spring is a rail force on the flanging wheel (left for y_rel > 0)
        Y_flange = -jnp.stack([f_flange_sides[0], -f_flange_sides[1]], axis=1)
        Y_h = Yn_split + corr[:, None] + Fy_w + Y_flange
        # report Y in the (rolled) rail plane, as measured: Y = Y_h cos(phi_t) + Q sin(phi_t)
        phi_t = trw["roll"][:, None]
        Y = Y_h * jnp.cos(phi_t) + Qpos * jnp.sin(phi_t)
        wr = WheelRailState(Q=Q, Y=Y, N=N, xi=xi, eta=eta, spin=spin, Fx=cf.Fx, Fy=cf.Fy, Mz=Mz,
                            contact_angle=delta,
                            wheel_contact=jnp.stack([cl.wheel_contact_left, cr.wheel_contact_right], axis=1),
                            rail_contact=jnp.stack([cl.rail_contact_left, cr.rail_contact_right], axis=1),
                            a=a_c, b=b_c, wear_number=cf.wear_number, y_rel=y_rel, rolling_radius=r)
        return wrench, wr

    # ================================================================ rhs
    def _split(self, x):
        nq = len(self._coordinates())
        return x[:nq], x[nq:2 * nq], x[2 * nq:]

    def _speed_distance(self, t, x, args):
        if self.speed_state:
            return x[-2], x[-1]
        return args.speed_at(t), args.distance_at(t)

    def _evaluate(self, t, x, args, prepared=None):
        """Everything at (t, x): accelerations, internal rates, wheel/rail state, poses.

        The stages run under `jax.named_scope` (track, poses, deflections, element_forces,
        pose_forces, wheel_rail, generalised_forces), so a profile (``jax.profiler``, or the
        op names of the compiled HLO) names the stage an operation belongs to."""
        p = self.params
        q, qd, internal = self._split(x)
        V, s = self._speed_distance(t, x, args)
        geo = self.prepare() if prepared is None else prepared
        nw = self.n_wheelsets
        bi, pi = self._q_index()

        # the track under the vehicle and its rate (moving at ds/dt = V), traced once; then one
        # linearisation of the pose map in (q, track) gives the poses, their rates and,
        # transposed, the map of forces to q (the track's own derivative is not replayed)
        with jax.named_scope("track"):
            track, track_rate = jax.jvp(lambda s_: self._track_inputs(args, s_), (s,), (V,))
        with jax.named_scope("poses"):
            P, pose_jvp, aux = jax.linearize(lambda q_, tr_: self._poses_on(q_, tr_, geo), q, track, has_aux=True)
            no_track = jax.tree.map(jnp.zeros_like, track)
            Pdot = pose_jvp(qd, track_rate)
        small = self.kinematics == "small_angle"
        with jax.named_scope("deflections"):
            if small:      # d = B P, d_dot = B P_dot; pose forces B^T f + G P below
                d, dd, yaw_unit = self._small_angle_deflections(P, Pdot, geo)
            else:
                kin = lambda P_: self._kinematics(P_, geo)  # noqa: E731
                d, kin_vjp = jax.vjp(kin, P)
                dd = jax.jvp(kin, (P,), (Pdot,))[1]
        with jax.named_scope("element_forces"):
            forces, internal_rate = self._element_forces(d, dd, internal, geo)
        # flange safety spring on the wheelset shift relative to the rails (pose-space y)
        cs = p.contact
        sm = p.smoothing
        f_flange_sides = (cs.flange_stiffness * softplus(aux["y_rel"] - cs.flange_clearance, sm.clearance),
                          cs.flange_stiffness * softplus(-aux["y_rel"] - cs.flange_clearance, sm.clearance))
        f_flange = f_flange_sides[0] - f_flange_sides[1]      # = k_f dead_band(y_rel)
        with jax.named_scope("pose_forces"):
            if small:
                W_el = self._small_angle_pose_forces(forces, P, yaw_unit, geo)
            else:
                (W_el,) = kin_vjp(forces)
        W_nc = -W_el                                                  # non-contact pose forces
        W_nc = W_nc.at[:nw, 1].add(-f_flange)
        # curve pseudo-forces (centripetal, yaw rate change) in the moving frame
        tr0 = aux["track_c"]
        x_all = jnp.concatenate([p.wheelset_positions(), p.bogie_positions, jnp.zeros((1,), x.dtype)])
        kap_b = tr0["curvature"] + tr0["curvature_ds"] * x_all
        inert = geo["inertia"]
        W_nc = W_nc.at[:, 1].add(-inert[:, 1] * V ** 2 * kap_b)
        W_nc = W_nc.at[:, 5].add(-inert[:, 5] * V ** 2 * tr0["curvature_ds"])
        # constraint slopes dz/dy, dphi/dy of every wheelset (each pose depends on its own y)
        iy = self.layout.select(body_kind="wheelset", dof="y", kind="position")
        e_y = jnp.zeros_like(q).at[iy].set(1.0)
        slopes = pose_jvp(e_y, no_track)
        with jax.named_scope("wheel_rail"):
            wrench, wr = self._wheel_rail(P, Pdot, W_nc[:nw], aux, V, slopes[:nw, 2], slopes[:nw, 3],
                                          f_flange_sides, geo)
        W = W_nc.at[:nw].add(wrench)
        # map pose-space forces to the coordinates (constraint included)
        with jax.named_scope("generalised_forces"):
            if small:
                # the transposed pose map written out: each coordinate moves its own pose entry,
                # and a wheelset's y also its z and roll (the constraint slopes)
                Qgen = W[bi, pi].at[iy].add(W[:nw, 2] * slopes[:nw, 2] + W[:nw, 3] * slopes[:nw, 3])
            else:
                (Qgen,) = jax.linear_transpose(lambda dq: pose_jvp(dq, no_track), q)(W)
        mass = inert[bi, pi]
        qdd = Qgen / mass
        rates = [qd, qdd, internal_rate]
        if self.speed_state:
            # generalised force on the distance s with the spin locked to Omega = V / r0: the
            # contact point of wheel i moves forward at V (1 - r_i / r0) (+ the yaw term, which
            # belongs to the yaw coordinate), so the virtual work is sum F_x,i (1 - r_i/r0) ds.
            # (sum F_x alone omits the work of the torque that keeps Omega = V / r0, and
            # lets a hunting vehicle gain speed; docs/model.md, "Forward speed as a state".)
            r0 = (aux["r0l"] + aux["r0r"]) / 2
            m_eff = p.total_mass + jnp.sum(p.wheelset.spin_inertia / r0 ** 2)
            vdot = jnp.sum(wr.Fx * (1.0 - wr.rolling_radius / r0[:, None])) / m_eff
            rates.append(jnp.stack([vdot, V]))
        return dict(xdot=jnp.concatenate(rates), wr=wr, P=P, Pdot=Pdot, qdd=qdd, V=V, s=s, aux=aux,
                    forces=forces, d=d, geo=geo)

    def rhs(self, t: ArrayLike, x: Float[Array, " n"], args: RunInputs, *,
            prepared: dict | None = None) -> Float[Array, " n"]:
        """dx/dt at time t [s] for state x (see `layout`) under running conditions ``args``.

        ``prepared``: optional ``self.prepare()`` computed once outside a loop (same result)."""
        return self._evaluate(t, x, args, prepared)["xdot"]

    def wheel_rail(self, t: ArrayLike, x: Array, args: RunInputs, *,
                   prepared: dict | None = None) -> WheelRailState:
        """Wheel/rail forces, creepages and contact positions at (t, x)."""
        return self._evaluate(t, x, args, prepared)["wr"]

    # ================================================================ outputs
    def signals(self, t: ArrayLike, x: Array, args: RunInputs, *,
                prepared: dict | None = None) -> dict[str, Array]:
        """Named output signals at (t, x) (SI units), for `jaxrail.simulate` and metrics.

        * ``carbody_{front,middle,rear}_{ay,az}``: carbody floor accelerations [m/s^2] above
          the front bogie centre, the carbody centre and the rear bogie centre, at
          ``floor_height``, in the track-tangent frame (lateral includes V^2 kappa, no gravity).
        * ``frame{j}_ay_axle{k}``: bogie-frame lateral acceleration above the left axlebox of
          axle k (GB/T 5599 measuring point).
        * ``wheel{i}_{left,right}_{Y,Q}`` [N], ``wheelset{i}_sum_Y`` [N], ``wheelset{i}_y``
          (relative to the rails) [m], ``wheel{i}_{left,right}_{contact_y,wear_number}``.
        """
        return self.outputs(t, x, args, prepared=prepared)[0]

    def outputs(self, t: ArrayLike, x: Array, args: RunInputs, *,
                prepared: dict | None = None) -> tuple[dict[str, Array], WheelRailState]:
        """``(signals(t, x, args), wheel_rail(t, x, args))`` from one evaluation of the model
        (what `jaxrail.simulate` saves: one wheel/rail evaluation per save point, not two)."""
        ev = self._evaluate(t, x, args, prepared)
        return self._signals_from(ev, x), ev["wr"]

    def _signals_from(self, ev: dict, x: Array) -> dict[str, Array]:
        """The `signals` dictionary from one `_evaluate` result."""
        p = self.params
        P, qdd, wr = ev["P"], ev["qdd"], ev["wr"]
        bi, pi = self._q_index()
        n_bodies = P.shape[0]
        A = jnp.zeros((n_bodies, 6), x.dtype).at[bi, pi].add(qdd)
        cg = ev["geo"]["cg"]
        kap = ev["aux"]["track_c"]["curvature"]
        V = ev["V"]
        out: dict[str, Array] = {}
        c = n_bodies - 1
        xb = p.bogie_positions
        for name, xp in (("front", xb[0]), ("middle", jnp.zeros((), x.dtype)), ("rear", xb[-1])):
            dz = self.floor_height - cg[c, 2]
            out[f"carbody_{name}_ay"] = A[c, 1] + A[c, 5] * xp - A[c, 3] * dz + V ** 2 * kap
            out[f"carbody_{name}_az"] = A[c, 2] - A[c, 4] * xp
        nw = self.n_wheelsets
        na = p.n_axles_per_bogie
        for j in range(self.n_bogies):
            f = nw + j
            for k in range(na):
                dx = p.axle_positions[k]
                dz = p.primary.height - cg[f, 2]
                out[f"frame{j}_ay_axle{k}"] = A[f, 1] + A[f, 5] * dx - A[f, 3] * dz + V ** 2 * kap
        for i in range(nw):
            for si, sname in enumerate(("left", "right")):
                out[f"wheel{i}_{sname}_Y"] = wr.Y[i, si]
                out[f"wheel{i}_{sname}_Q"] = wr.Q[i, si]
                out[f"wheel{i}_{sname}_contact_y"] = wr.wheel_contact[i, si]
                out[f"wheel{i}_{sname}_wear_number"] = wr.wear_number[i, si]
            out[f"wheelset{i}_sum_Y"] = wr.Y[i, 0] + wr.Y[i, 1]
            out[f"wheelset{i}_y"] = wr.y_rel[i]
        out["speed"] = V
        out["distance"] = ev["s"]
        return out

    def energy(self, x: Array, args: RunInputs | None = None) -> Array:
        """Mechanical energy [J]: kinetic + elastic (incl. preloads) + gravity + Maxwell springs.

        Relative to the nominal state.  Exact for the conservative part of the model: with
        creep and damping removed it is constant along trajectories (straight, ideal track)."""
        if self.normal_contact == "elastic":
            raise ValueError("VehicleModel.energy: not available with normal_contact='elastic' (the contact "
                             "potential is not modelled)")
        p = self.params
        q, qd, internal = self._split(x)
        geo = self.prepare()
        bi, pi = self._q_index()
        s = jnp.zeros((), x.dtype)
        P, aux = self._poses(q, s, args, geo)
        P0, _ = self._poses(jnp.zeros_like(q), s, args, geo)
        if self.kinematics == "small_angle":
            Pf = P.reshape(-1)
            d = self._small_angle_deflections(P, jnp.zeros_like(P), geo)[0]
        else:
            d = self._kinematics(P, geo)
        sm = p.smoothing
        pr, se = p.primary, p.secondary
        fac = p.primary_factor.reshape(-1)
        k_p = jnp.stack([pr.kx, pr.ky, pr.kz])
        e = jnp.sum(0.5 * fac[:, None] * k_p * d["prim"] ** 2) + jnp.sum(geo["preload_prim"] * d["prim"][:, 2])
        e += jnp.sum(fac * pr.clearance_stiffness * dead_band_potential(d["prim"][:, 1], pr.lateral_clearance,
                                                                        sm.clearance))
        k_s = jnp.stack([se.kx, se.ky, se.kz])
        e += jnp.sum(0.5 * k_s * d["sec"] ** 2) + jnp.sum(geo["preload_sec"] * d["sec"][:, 2])
        bs = se.bump_stop
        e += jnp.sum(progressive_stop_potential(d["lat"], bs.clearance, bs.deflections, bs.forces, sm.clearance))
        e += jnp.sum(0.5 * se.bending_stiffness * d["rel_yaw"] ** 2 + 0.5 * se.antiroll_stiffness * d["rel_roll"] ** 2)
        e += jnp.sum(geo["inertia"][:, 0] * p.gravity * (P[:, 2] - P0[:, 2]))
        cs = p.contact
        e += jnp.sum(cs.flange_stiffness * dead_band_potential(aux["y_rel"], cs.flange_clearance, sm.clearance))
        n_yd = self.n_yaw_dampers
        if p.yaw_damper is not None and not p.yaw_damper.maxwell:
            e += jnp.sum(p.yaw_damper_factor.reshape(-1) * 0.5 * p.yaw_damper.stiffness * d["yaw"] ** 2)
        elif p.yaw_damper is not None:
            F = internal[:n_yd] * _KN
            e += jnp.sum(p.yaw_damper_factor.reshape(-1) * 0.5 * F ** 2 / p.yaw_damper.damper.series_stiffness)
        if se.lateral_damper_maxwell:
            F = internal[n_yd:n_yd + self.n_bogies] * _KN
            e += jnp.sum(p.lateral_damper_factor * 0.5 * F ** 2 / se.lateral_damper.series_stiffness)
        if self.kinematics == "small_angle":
            e += 0.5 * Pf @ (geo["G"] @ Pf)
        mass = geo["inertia"][bi, pi]
        e += 0.5 * jnp.sum(mass * qd ** 2)
        return e


def _two_wheels(pl: PatchPoint, pr: PatchPoint):
    """``q -> (n_wheelsets, 2)`` array of a patch quantity, [left, right]."""
    return lambda q: jnp.stack([getattr(pl, f"{q}_left"), getattr(pr, f"{q}_right")], axis=1)


def _elastic_normal_loads(two, delta, sgn, phi_t, r, arm, dz, droll):
    """Normal loads [N] (nw, 2) and their wrench on the wheelsets (nw, 6), elastic contact.

    The wheel's contact point at rho = (0, arm, -r) (rail-plane frame, rolled by the track
    roll phi_t) moves by (0, -droll rho_z, dz + droll rho_y) when the wheelset leaves its
    rigid-contact position by dz [m] (up) and droll [rad]; the penetration grows by
    dq = -n . that displacement, n = (0, sgn sin(delta - sgn phi_t), cos(delta - sgn phi_t))
    the contact normal (rail to wheel), and N = N0 (1 + dq/q0)^1.5 (Hertz; MODEL.md §4.2),
    with 1 + dq/q0 floored smoothly at 0 (loss of contact; softplus of width 1e-3)."""
    ang = delta - sgn * phi_t
    ny, nz = sgn * jnp.sin(ang), jnp.cos(ang)
    c, s = jnp.cos(phi_t), jnp.sin(phi_t)
    rho_y, rho_z = arm * c + r * s, arm * s - r * c
    dq = -(ny * (-droll * rho_z) + nz * (dz + droll * rho_y))
    N = two("normal_load") * softplus(1.0 + dq / two("penetration"), 1e-3) ** 1.5
    Fy, Fz = N * ny, N * nz
    Mx = rho_y * Fz - rho_z * Fy
    zero = jnp.zeros_like(Fy[:, 0])
    return N, jnp.stack([zero, Fy.sum(1), Fz.sum(1), Mx.sum(1), zero, zero], axis=1)
