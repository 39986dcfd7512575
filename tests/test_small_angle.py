"""Small-angle kinematics (``VehicleModel(kinematics="small_angle")``, the default; issue 22
item 3) against the exact kinematics of the same vehicle.

References: the exact model's Jacobian at the centred equilibrium (the two must share
their linearisation, docs/model.md §3a), its critical speed, a 20 s run of the full car on
German-low irregularities at 300 km/h, the quasi-static curving balance of
tests/test_simulate.py, the energy balance (the small-angle forces derive from
V(B P) + ½ Pᵀ G P) and central finite differences for the parameter gradient through
the connection Jacobian B.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrail as jr
from jaxrail import stability as st
from jaxrail.contact import ContactTable
from jaxrail.metrics.filters import butter_sos, sosfilt
from jaxrail.simulate import SUCCESS

from test_vehicle_model import ZeroCreep, _random_state

LIN = eqx.filter_jit(lambda m, v: st.linearize(m, v))


def _pair(params, table, **kw):
    return (jr.VehicleModel(params, table, kinematics="exact", **kw),
            jr.VehicleModel(params, table, kinematics="small_angle", **kw))


@pytest.mark.parametrize("preset, config", [(jr.vehicles.high_speed_car, "full"),
                                            (jr.vehicles.coco_locomotive, "lateral")],
                         ids=["high_speed_car-full", "coco_locomotive-lateral"])
def test_jacobian_at_centred_equilibrium_equals_exact(preset, config):
    """Same linearisation: B and the preload geometric stiffness G hold every first-order
    term of the exact kinematics (measured 1e-17 relative on all four presets, both
    configs; two cover the two- and three-axle bogies here)."""
    p = preset()
    exact, small = _pair(p, jr.vehicles.default_contact(p), config=config)
    A, As = np.asarray(LIN(exact, 50.0)), np.asarray(LIN(small, 50.0))
    assert np.max(np.abs(As - A)) < 1e-8 * np.max(np.abs(A))
    # and the preloads matter: without G the vertical/roll rows would differ
    assert np.max(np.abs(np.asarray(small.prepare()["G"]))) > 1e4


@pytest.mark.parametrize("preset", [jr.vehicles.high_speed_car, jr.vehicles.coco_locomotive,
                                    jr.vehicles.manchester_vehicle1], ids=lambda f: f.__name__)
def test_geometric_stiffness_equals_autodiff_hessian(preset):
    """G written out with `rotation_hessian` equals the Hessian of f0 . d(P) of the exact
    kinematics by autodiff (jacfwd of grad) at P = 0: measured bit for bit."""
    p = preset()
    m = jr.VehicleModel(p, ContactTable.from_conicity(0.2, r0=float(p.wheelset.radius)), kinematics="small_angle")
    geo = m.prepare()
    n_bodies = m.n_wheelsets + m.n_bogies + 1
    flat = lambda Pf: m._pack(m._kinematics(Pf.reshape(n_bodies, 6), geo))  # noqa: E731
    P0 = jnp.zeros(6 * n_bodies)
    d0 = m._unpack(jnp.zeros_like(flat(P0)))
    f0 = m._pack(m._element_forces(d0, d0, jnp.zeros(m.n_yaw_dampers + m.n_lateral_maxwell), geo)[0])
    G = np.asarray(jax.jacfwd(jax.grad(lambda Pf: jnp.dot(f0, flat(Pf))))(P0))
    assert np.max(np.abs(G)) > 1e4                     # N m/rad: the preloads' roll and pitch stiffness
    np.testing.assert_allclose(np.asarray(geo["G"]), G, rtol=0, atol=1e-12 * np.max(np.abs(G)))
    # and B is the exact kinematics' Jacobian (bushing rows)
    B_exact = np.asarray(jax.jacfwd(flat)(P0))
    n_bushing = 3 * (2 * m.n_wheelsets + 2 * m.n_bogies)
    np.testing.assert_allclose(np.asarray(geo["B"])[:n_bushing], B_exact[:n_bushing], rtol=0, atol=1e-15)


def test_critical_speed_equals_exact():
    """Linear critical speed of the lateral high-speed car on a 0.3 conicity: within 0.1 %
    of the exact kinematics' (the same Jacobians: measured equal to 1e-10)."""
    p = jr.vehicles.high_speed_car()
    tab = ContactTable.from_conicity(0.3, r0=float(p.wheelset.radius), name="linear conicity")
    exact, small = _pair(p, tab, config="lateral")
    r, rs = st.critical_speed(exact, bracket=(20.0, 400.0)), st.critical_speed(small, bracket=(20.0, 400.0))
    assert int(r.status) == st.CS_NEWTON and int(rs.status) == st.CS_NEWTON, rs.message
    assert abs(float(rs.speed) - float(r.speed)) < 1e-3 * float(r.speed)
    assert abs(float(rs.frequency) - float(r.frequency)) < 1e-3 * float(r.frequency)


def test_high_speed_run_on_german_low_matches_exact():
    """Full car, S1002/UIC60, German low, 300 km/h, 20 s: RMS of the carbody floor
    accelerations and of the 0.5-10 Hz band-passed frame accelerations within 1 % of the
    exact kinematics' (after the first 2 s)."""
    p = jr.vehicles.high_speed_car()
    exact, small = _pair(p, jr.vehicles.default_contact(p))
    v, t_final = 300 / 3.6, 20.0
    track = jr.track.straight(irregularity=jr.track.irregularity("german-low", v * t_final + 100.0, seed=0))
    names = tuple(f"carbody_{w}_{a}" for w in ("front", "middle", "rear") for a in ("ay", "az")) + tuple(
        f"frame{j}_ay_axle0" for j in range(2))
    sos = butter_sos(4, (0.5, 10.0), 200.0, "bandpass")
    rms = {}
    for m in (exact, small):
        sol = jr.simulate(m, track, v, t_final, saveat=0.005, outputs=names, save_states=False)
        assert int(sol.status) == SUCCESS
        for n in names:
            x = np.asarray(sol.signal(n))
            if n.startswith("frame"):
                x = np.asarray(sosfilt(sos, x))
            rms[m.kinematics, n] = np.sqrt(np.mean(x[400:] ** 2))
    for n in names:
        assert rms["exact", n] > 0.01      # m/s^2: the irregularities do excite every signal
        np.testing.assert_allclose(rms["small_angle", n], rms["exact", n], rtol=0.01, err_msg=n)


def test_curving_balance_R1200():
    """Steady curving on R1200 m at 50 m/s without cant: the rails carry the centripetal
    force of the whole vehicle, sum_i SumY_i = M v^2/R (tests/test_simulate.py's check,
    tolerance 2e-3), with the small-angle kinematics (the curve's headings, up to
    0.0075 rad, are then small angles too)."""
    p = jr.vehicles.high_speed_car().replace(contact__flange_stiffness=20e6)
    m = jr.VehicleModel(p, ContactTable.from_conicity(0.3, r0=0.43), config="lateral", kinematics="small_angle")
    v, R = 50.0, 1200.0
    trk = jr.track.curve(R, 0.0, length=400.0, transition=60.0, start=10.0, direction="left")
    sol = jr.simulate(m, trk, v, 6.0, saveat=0.01, save_states=False,
                      outputs=tuple(f"wheelset{i}_sum_Y" for i in range(4)) + ("carbody_middle_ay",))
    assert int(sol.status) == SUCCESS
    win = np.asarray(sol.ts) >= 5.0
    total = sum(np.asarray(sol.signal(f"wheelset{i}_sum_Y"))[win].mean() for i in range(4))
    np.testing.assert_allclose(total / float(p.total_mass), v ** 2 / R, rtol=2e-3)
    np.testing.assert_allclose(np.asarray(sol.signal("carbody_middle_ay"))[win].mean(), v ** 2 / R, rtol=0.01)


def test_energy_is_conserved_without_creep_and_dampers():
    """The small-angle pose forces are the gradient of V(B P) + ½ Pᵀ G P (`energy`): with
    creep and every damper removed, dE/dt = ∇E · rhs = 0 at random states (to rounding),
    as for the exact kinematics; with the dampers it is negative."""
    p = jr.vehicles.high_speed_car()
    tab = ContactTable.from_conicity(0.15, r0=float(p.wheelset.radius), epsilon=2.0)
    cons = p.replace(yaw_damper_factor=jnp.zeros((2, 2)), lateral_damper_factor=jnp.zeros(2))
    cons = eqx.tree_at(lambda q: (q.primary.vertical_damper, q.secondary.vertical_damper, q.primary.cx,
                                  q.primary.cy), cons,
                       (jr.vehicle.Damper(0.0, 0.0, 1.0, 1e9, 0.5), jr.vehicle.Damper(0.0, 0.0, 1.0, 1e9, 1.0),
                        0.0, 0.0))

    @eqx.filter_jit
    def power(m, x):
        args = m.inputs(50.0)
        e, g = jax.value_and_grad(lambda x: m.energy(x, args))(x)
        return e, g @ m.rhs(0.0, x, args)

    for params, conservative in ((cons, True), (p, False)):
        m = jr.VehicleModel(params, tab, ZeroCreep(), kinematics="small_angle")
        x = _random_state(m, 3, 2e-3)
        if conservative:
            x = x.at[-m.n_yaw_dampers - m.n_lateral_maxwell:].set(0.0)
        e, dedt = (float(v) for v in power(m, x))
        assert e > 0
        if conservative:
            assert abs(dedt) < 1e-9 * e            # 1/s: rounding of a ~1e4 J/s sum of terms
        else:
            assert dedt < -1e-3 * e


def test_gradient_through_connection_jacobian_matches_fd():
    """The connection Jacobian depends on the geometry: d rhs/d(secondary semi-spacing and
    yaw-damper angle) by `jax.jacfwd` through `prepare` equals central differences."""
    p = jr.vehicles.high_speed_car()
    tab = ContactTable.from_conicity(0.2, r0=float(p.wheelset.radius))
    base = jr.VehicleModel(p, tab, kinematics="small_angle")
    x = _random_state(base, 5, 1e-3)
    args = base.inputs(60.0)
    where = lambda m: (m.params.secondary.semi_spacing, m.params.yaw_damper.angle)  # noqa: E731

    @jax.jit
    def f(theta):
        return eqx.tree_at(where, base, (theta[0], theta[1])).rhs(0.0, x, args)

    theta = jnp.asarray([float(p.secondary.semi_spacing), 0.1])
    J = np.asarray(jax.jacfwd(f)(theta))
    h = np.array([1e-6, 1e-6])
    fd = np.stack([(np.asarray(f(theta.at[i].add(h[i]))) - np.asarray(f(theta.at[i].add(-h[i])))) / (2 * h[i])
                   for i in range(2)], axis=1)
    scale = np.max(np.abs(fd), axis=0)
    assert np.all(scale > 0)
    np.testing.assert_allclose(J, fd, rtol=0, atol=1e-5 * scale.max())


def test_unknown_kinematics_is_refused():
    p = jr.vehicles.high_speed_car()
    with pytest.raises(ValueError, match="VehicleModel.kinematics"):
        jr.VehicleModel(p, ContactTable.from_conicity(0.2, r0=0.43), kinematics="linear")
