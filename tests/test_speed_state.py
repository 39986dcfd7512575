"""Forward speed as a state (`VehicleModel(..., speed_state=True)`, [Loco-hunting]'s DELR).

V̇ = Σ F_x,i (1 − r_i/r0) / (m_total + Σ I_s/r0²) (docs/model.md, "Forward speed as a
state"): zero on the centred vehicle, a loss −Σ f11 ξ² / m_eff for an offset one (F_x =
−f11 ξ, ξ = 1 − r/r0 without yaw rate), and a hunting vehicle slows down (DELR < 0).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrail as jr
import jaxrail.metrics as M
from jaxrail.contact import ContactTable


@pytest.fixture(scope="module")
def model():
    p = jr.vehicles.coco_locomotive().replace(contact__flange_stiffness=20e6)
    return jr.VehicleModel(p, ContactTable.from_conicity(0.4, r0=0.525), config="lateral", speed_state=True)


def _offset_state(model, y, v):
    x = np.asarray(model.equilibrium_state(model.inputs(v)), float).copy()
    for i in range(model.n_wheelsets):
        x[model.state_names.index(f"wheelset{i}.y")] = y
    return jnp.asarray(x)


def test_speed_rate_is_the_virtual_work_of_the_creep_forces(model):
    v = 50.0
    args = model.inputs(v)
    iv = model.state_names.index("vehicle.speed")
    x0 = _offset_state(model, 0.0, v)
    assert float(x0[iv]) == v
    assert abs(float(model.rhs(0.0, x0, args)[iv])) < 1e-12          # centred: no loss
    x = _offset_state(model, 2e-3, v)
    ev = model._evaluate(0.0, x, args)
    wr = ev["wr"]
    r0 = 0.525
    xi = np.asarray(wr.xi)
    # no yaw rate: the creepage is the rolling-radius slip 1 - r/r0, +-lambda y / r0 (linear cone)
    np.testing.assert_allclose(xi, 1.0 - np.asarray(wr.rolling_radius) / r0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.abs(xi), 0.4 * 2e-3 / r0, rtol=1e-9)
    p = model.params
    m_eff = float(p.total_mass) + model.n_wheelsets * float(p.wheelset.spin_inertia) / r0 ** 2
    vdot = float(ev["xdot"][iv])
    np.testing.assert_allclose(vdot, float(np.sum(np.asarray(wr.Fx) * xi)) / m_eff, rtol=1e-12)
    # F_x = -f11 xi with f11 > 0: a loss, even and quadratic in the offset.  (Sigma F_x, the
    # old rate, is (f11,L - f11,R) lambda y / r0 from the unequal wheel loads: -3.6 kN here,
    # 120 times the virtual work's -29 N.)
    assert vdot < 0
    ev_m = model._evaluate(0.0, _offset_state(model, -2e-3, v), args)
    np.testing.assert_allclose(float(ev_m["xdot"][iv]), vdot, rtol=1e-9)
    ev2 = model._evaluate(0.0, _offset_state(model, 1e-3, v), args)
    np.testing.assert_allclose(float(ev2["xdot"][iv]) / vdot, 0.25, rtol=4e-2)


def test_a_hunting_vehicle_slows_down_and_a_centred_one_does_not(model):
    v0 = 100.0    # far above this locomotive's linear critical speed on a 0.4 cone
    sols = [jr.simulate(model, None, v0, 3.0, x0=_offset_state(model, y, v0), outputs=("speed", "wheelset0_y"),
                        save_states=False) for y in (0.0, 3e-3)]
    for s in sols:
        assert int(s.status) == 0
    still, hunting = (np.asarray(s.outputs["speed"]) for s in sols)
    np.testing.assert_allclose(still, v0, rtol=0, atol=1e-9)
    assert np.ptp(np.asarray(sols[1].outputs["wheelset0_y"])[-200:]) > 5e-4    # still hunting at the end
    assert hunting[-1] < v0 - 2e-4          # measured 4e-4 m/s in 3 s (0.4-0.9 mm cycle)
    assert np.all(np.diff(hunting[::20]) < 1e-9)         # monotone (100 ms samples)
    assert float(M.delr(jnp.asarray(hunting), 0.005)) < 0


def test_amplitude_crossing_interpolates_the_first_fall_below_the_threshold():
    """The decreasing-speed method's critical speed (`amplitude_crossing`, used by
    `decreasing_speed_method` and notebook 10): linear between the two windows around the
    first fall, NaN when the amplitude never falls or starts below, batched over rows."""
    from jaxrail.simulate import amplitude_crossing

    v = jnp.array([100.0, 90.0, 80.0, 70.0, 60.0])
    a = jnp.array([[10.0, 9.0, 4.0, 0.5, 0.2],      # 3.0 crossed between 80 (4.0) and 70 (0.5): 77.14
                   [10.0, 9.0, 8.0, 7.0, 6.0],      # never below
                   [1.0, 0.5, 0.2, 0.1, 0.0],       # below from the start
                   [10.0, 9.0, 4.0, 0.5, 5.0]])     # regrows after the fall: the first fall counts
    got = np.asarray(amplitude_crossing(a, v, 3.0))
    np.testing.assert_allclose(got[[0, 3]], 80.0 - 10.0 * (4.0 - 3.0) / (4.0 - 0.5), rtol=1e-14)
    assert np.isnan(got[1]) and np.isnan(got[2])
    np.testing.assert_allclose(float(amplitude_crossing(a[0], v, 3.0)), got[0], rtol=0)
