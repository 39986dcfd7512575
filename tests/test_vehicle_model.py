"""Vehicle model (issue 4): equilibrium, energy, symmetry, analytic references, elements,
derivatives, batching and parameter validation."""

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrail as jr
from jaxrail.contact import ContactTable, KalkerLinear
from jaxrail.contact.creep import CreepForces, CreepLaw
from jaxrail.vehicle import (Damper, VehicleModel, joint_stiffness_for_series, load_vehicle, save_vehicle,
                             series_stiffness, yaw_lateral_damping_ratio, yaw_stiffness)
from jaxrail.vehicle.elements import bilinear_damper_force, bilinear_damper_velocity

PRESETS = [jr.vehicles.high_speed_car, jr.vehicles.manchester_vehicle1, jr.vehicles.coco_locomotive,
           jr.vehicles.bobo_locomotive]


class ZeroCreep(CreepLaw):
    """Creep forces replaced by zero (for the passive-energy check)."""

    def __call__(self, creepages, normal_load, a, b, G, nu, mu=None, speed=None, kalker=None):
        z = jnp.zeros_like(creepages[0] * normal_load)
        return CreepForces(z, z, z, z, z)

    def _forces(self, **kw):  # pragma: no cover - never called
        raise AssertionError


def _linear_table(params, lam=0.18, eps=0.0):
    return ContactTable.from_conicity(lam, r0=float(params.wheelset.radius), epsilon=eps)


def _random_state(model, seed, scale=1e-3):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=model.n_states)
    lay = model.layout
    sc = np.where(np.asarray(lay.kinds) == "internal", 1.0, scale)       # damper forces in kN
    sc = np.where(np.asarray(lay.kinds) == "velocity", 10 * scale, sc)
    return jnp.asarray(x * sc)


# ------------------------------------------------------------------ static equilibrium
@pytest.mark.parametrize("preset", PRESETS, ids=lambda f: f.__name__)
def test_static_equilibrium_and_wheel_loads(preset):
    params = preset()
    model = VehicleModel(params, _linear_table(params))
    args = model.inputs(40.0)
    x0 = model.equilibrium_state(args)
    xdot, wr = eqx.filter_jit(lambda m, x: (m.rhs(0.0, x, args), m.wheel_rail(0.0, x, args)))(model, x0)
    assert float(jnp.max(jnp.abs(xdot))) < 1e-9
    weight = float(params.total_mass * params.gravity)
    np.testing.assert_allclose(float(wr.Q.sum()), weight, rtol=1e-10)
    np.testing.assert_allclose(np.asarray(wr.Q.sum(axis=1)), float(params.static_axle_load()), rtol=1e-9)
    np.testing.assert_allclose(np.asarray(wr.Q[:, 0]), np.asarray(wr.Q[:, 1]), rtol=1e-12)


def test_state_counts_and_layout():
    hsc = jr.vehicles.high_speed_car()
    tab = _linear_table(hsc)
    full = VehicleModel(hsc, tab)
    lat = VehicleModel(hsc, tab, config="lateral")
    # full: 4 x (y, psi) + 2 frames x 5 + carbody 5 = 23 coordinates; 4 yaw + 2 lateral dampers
    assert full.n_states == 2 * 23 + 6
    # [Zhang2025]'s 17-DOF lateral set (+ damper states)
    assert lat.layout.n_coordinates == 17 and lat.n_states == 2 * 17 + 6
    assert full.state_names[0] == "wheelset0.y" and "carbody.theta_dot" in full.state_names
    assert full.layout.index("yaw_damper1R.force_kN") == 2 * 23 + 3
    assert len(full.layout.select(body_kind="wheelset", dof="psi", kind="position")) == 4
    assert VehicleModel(jr.vehicles.coco_locomotive(), tab).layout.n_coordinates == 6 * 2 + 15
    man = VehicleModel(jr.vehicles.manchester_vehicle1(), tab)
    assert man.layout.n_internal == 0 and man.n_states == 2 * 23       # no yaw dampers, plain lateral damper


# ------------------------------------------------------------------ passive energy
def _rk4(f, x, dt, n):
    def step(x, _):
        k1 = f(x); k2 = f(x + dt / 2 * k1); k3 = f(x + dt / 2 * k2); k4 = f(x + dt * k3)
        return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), x
    return jax.lax.scan(step, x, None, length=n)[1]


def test_passive_energy_never_increases():
    """Creep forces replaced by zero, straight ideal track: E(t) is non-increasing with the
    dampers, and constant (to integration accuracy) with every damper removed."""
    hsc = jr.vehicles.high_speed_car()
    tab = _linear_table(hsc, lam=0.15, eps=2.0)
    model = VehicleModel(hsc, tab, ZeroCreep(), config="lateral")
    args = model.inputs(50.0)
    x0 = _random_state(model, 1, scale=2e-3)

    @eqx.filter_jit
    def energies(model, x0):
        traj = _rk4(lambda x: model.rhs(0.0, x, args), x0, 2e-4, 2500)
        return jax.vmap(model.energy)(traj)

    e = np.asarray(energies(model, x0))
    assert e[0] > 0
    assert np.all(np.diff(e) <= 1e-9 * e[0])          # never increases
    assert e[-1] < 0.9 * e[0]                          # and the dampers do dissipate
    # conservative variant: no dampers at all (Maxwell states frozen at zero force)
    p = hsc.replace(yaw_damper_factor=jnp.zeros((2, 2)), lateral_damper_factor=jnp.zeros(2))
    p = eqx.tree_at(lambda q: (q.primary.vertical_damper, q.secondary.vertical_damper), p,
                    (Damper(0.0, 0.0, 1.0, 1e9, 0.5), Damper(0.0, 0.0, 1.0, 1e9, 1.0)))
    cons = VehicleModel(p, tab, ZeroCreep(), config="lateral")
    x0c = x0.at[-6:].set(0.0)
    ec = np.asarray(energies(cons, x0c))
    assert np.max(np.abs(ec - ec[0])) < 1e-6 * ec[0]


# ------------------------------------------------------------------ mirror symmetry
def _mirror(model):
    """Matrix of the lateral mirror y -> -y on the state (y, phi, psi and their rates flip;
    yaw dampers swap sides; lateral damper forces flip)."""
    lay = model.layout
    n = model.n_states
    M = np.zeros((n, n))
    for i, (name, body, dof, kind) in enumerate(zip(lay.names, lay.bodies, lay.dofs, lay.kinds)):
        if kind in ("position", "velocity"):
            M[i, i] = -1.0 if dof in ("y", "phi", "psi") else 1.0
        elif body.startswith("yaw_damper"):
            other = body[:-1] + ("R" if body.endswith("L") else "L")
            M[i, lay.index(f"{other}.{dof}")] = 1.0
        elif body.startswith("lateral_damper"):
            M[i, i] = -1.0
        else:
            M[i, i] = 1.0
    return jnp.asarray(M)


def test_mirror_symmetry_on_straight_track():
    """rhs(M x) = M rhs(x) for random states (so mirrored initial states give mirrored
    trajectories), with the nonlinear S1002/UIC60 table and Polach creep."""
    hsc = jr.vehicles.high_speed_car()
    model = VehicleModel(hsc, jr.vehicles.default_contact(hsc, n=121))
    M = _mirror(model)
    args = model.inputs(70.0)
    f = eqx.filter_jit(model.rhs)
    for seed in range(3):
        x = _random_state(model, seed)
        lhs = f(0.0, M @ x, args)
        rhs = M @ f(0.0, x, args)
        np.testing.assert_allclose(np.asarray(lhs), np.asarray(rhs), rtol=1e-7, atol=1e-9 * float(jnp.max(jnp.abs(rhs))))


# ------------------------------------------------------------------ idealised configurations
def _critical_speed_bisection(model, lo=5.0, hi=400.0, n=60):
    @jax.jit
    def maxre(v):
        A = jax.jacfwd(lambda x: model.rhs(0.0, x, model.inputs(v)))(jnp.zeros(4))
        return jnp.max(jnp.linalg.eigvals(A).real)
    for _ in range(n):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if float(maxre(mid)) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("factory", [jr.vehicles.single_wheelset, jr.vehicles.restrained_bogie])
def test_idealised_critical_speeds_match_analytic(factory):
    model = factory()
    vc = _critical_speed_bisection(model)
    np.testing.assert_allclose(vc, float(model.analytic_critical_speed()), rtol=1e-3)


def test_free_rigid_bogie_unstable_at_all_speeds():
    model = jr.vehicles.restrained_bogie(ky=0.0, kpsi=0.0)
    for v in (1.0, 10.0, 50.0, 200.0):
        A = jax.jacfwd(lambda x: model.rhs(0.0, x, model.inputs(v)))(jnp.zeros(4))
        assert float(jnp.max(jnp.linalg.eigvals(A).real)) > 0


# ------------------------------------------------------------------ Maxwell damper
def test_maxwell_complex_stiffness():
    """Simulated harmonic response of the Maxwell element F' = k (l' - v(F)) equals the
    analytic complex stiffness c i w / (1 + i w c/k) in the linear range."""
    c, k = 2.0e6, 8.0e6                 # corner frequency k/c = 4 rad/s
    eps = 2e-3
    for w in (1.0, 4.0, 20.0):
        amp = 1e-5                      # small: far below the unloading velocity
        dt = 2 * math.pi / w / 4000
        n_per = 4000
        t = jnp.arange(8 * n_per) * dt

        def rate(F, ti):
            ldot = -amp * w * jnp.sin(w * ti)     # l = amp cos(w t)
            return k * (ldot - bilinear_damper_velocity(F, c, 0.05 * c, 0.05, eps))

        def step(F, ti):
            k1 = rate(F, ti); k2 = rate(F + dt / 2 * k1, ti + dt / 2)
            k3 = rate(F + dt / 2 * k2, ti + dt / 2); k4 = rate(F + dt * k3, ti + dt)
            return F + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), F
        _, F = jax.lax.scan(step, jnp.zeros(()), t)
        tt, FF = np.asarray(t[-n_per:]), np.asarray(F[-n_per:])
        # Fourier coefficient at w over the last period: F = Re(K amp e^{i w t})
        K_num = 2 * np.mean(FF * np.exp(-1j * w * tt)) / amp
        K_ref = c * 1j * w / (1 + 1j * w * c / k)
        np.testing.assert_allclose(K_num, K_ref, rtol=2e-3)


def test_bilinear_damper_law_and_inverse():
    v = jnp.linspace(-0.2, 0.2, 41)
    F = bilinear_damper_force(v, 58.8e3, 6.1e3, 0.15, 1e-4)
    exact = np.where(np.abs(v) <= 0.15, 58.8e3 * v, np.sign(v) * (58.8e3 * 0.15 + 6.1e3 * (np.abs(v) - 0.15)))
    np.testing.assert_allclose(np.asarray(F), exact, atol=60.0)       # within the smoothed corner
    np.testing.assert_allclose(np.asarray(bilinear_damper_velocity(F, 58.8e3, 6.1e3, 0.15, 1e-4)), np.asarray(v),
                               atol=2e-3)


# ------------------------------------------------------------------ derivatives and batching
def test_jacobian_matches_central_differences():
    hsc = jr.vehicles.high_speed_car()
    model = VehicleModel(hsc, _linear_table(hsc, eps=1.0))
    args = model.inputs(60.0)
    x = _random_state(model, 4)
    f = eqx.filter_jit(lambda x: model.rhs(0.0, x, args))
    J = np.asarray(jax.jit(jax.jacfwd(lambda x: model.rhs(0.0, x, args)))(x))
    lay = model.layout
    h = np.where(np.asarray(lay.kinds) == "internal", 1e-4, 1e-7)
    Jfd = np.stack([(np.asarray(f(x.at[i].add(h[i]))) - np.asarray(f(x.at[i].add(-h[i])))) / (2 * h[i])
                    for i in range(model.n_states)], axis=1)
    scale = np.max(np.abs(J), axis=1, keepdims=True) + 1e-12
    assert np.max(np.abs(J - Jfd) / scale) < 1e-5


def test_vmap_over_100_designs_equals_loop():
    hsc = jr.vehicles.high_speed_car()
    model = VehicleModel(hsc, _linear_table(hsc), config="lateral")
    args = model.inputs(80.0)
    x = _random_state(model, 5)
    kx = jnp.linspace(5e6, 30e6, 100)
    cyaw = jnp.linspace(1e6, 6e6, 100)

    def with_design(kx_, c_):
        m = eqx.tree_at(lambda m: (m.params.primary.kx, m.params.yaw_damper.damper.damping), model, (kx_, c_))
        return m.rhs(0.0, x, args)

    batched = np.asarray(jax.jit(jax.vmap(with_design))(kx, cyaw))
    single = jax.jit(with_design)
    loop = np.stack([np.asarray(single(a, b)) for a, b in zip(kx, cyaw)])
    np.testing.assert_allclose(batched, loop, rtol=1e-12, atol=1e-12)


def test_gradient_wrt_every_parameter_leaf_is_finite_and_matches_fd():
    hsc = jr.vehicles.high_speed_car()
    model = VehicleModel(hsc, _linear_table(hsc, eps=1.0))
    args = model.inputs(60.0)
    x = _random_state(model, 6)

    def scalar(params):
        m = eqx.tree_at(lambda m: m.params, model, params)
        return jnp.sum(m.rhs(0.0, x, args) ** 2)

    g = eqx.filter_jit(jax.grad(scalar))(model.params)
    scalar_jit = eqx.filter_jit(scalar)
    leaves = jax.tree.leaves(g)
    assert len(leaves) > 40
    assert all(bool(jnp.all(jnp.isfinite(leaf))) for leaf in leaves)
    # spot-check two leaves against central differences
    for get in (lambda p: p.primary.kx, lambda p: p.yaw_damper.damper.series_stiffness):
        v0 = get(model.params)
        h = 1e-4 * float(v0)
        plus = scalar_jit(eqx.tree_at(get, model.params, v0 + h))
        minus = scalar_jit(eqx.tree_at(get, model.params, v0 - h))
        np.testing.assert_allclose(float(get(g)), float((plus - minus) / (2 * h)), rtol=1e-5)


# ------------------------------------------------------------------ validation, I/O, formulas
def test_bad_parameters_raise_clear_errors():
    hsc = jr.vehicles.high_speed_car()
    with pytest.raises(ValueError, match="Carbody.mass"):
        hsc.replace(carbody=type(hsc.carbody)(-1.0, 1.0, 1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="PrimarySuspension.kz"):
        eqx.tree_at(lambda p: p.primary, hsc, type(hsc.primary)(1e7, 1e6, 0.0, 0, 0, hsc.primary.vertical_damper,
                                                                1.0, 0.5))
    with pytest.raises(ValueError, match="Wheelset.radius"):
        type(hsc.wheelset)(1850.0, 967.0, 123.0, 967.0, float("nan"))
    with pytest.raises(ValueError, match="YawDamper.layout"):
        jr.vehicles.bobo_locomotive("XX")
    with pytest.raises(ValueError, match="config"):
        VehicleModel(hsc, _linear_table(hsc), config="vertical")
    with pytest.raises(ValueError, match="one per wheelset"):
        VehicleModel(hsc, [_linear_table(hsc)] * 3)


def test_toml_round_trip(tmp_path):
    for preset in PRESETS:
        p = preset()
        back = load_vehicle(save_vehicle(p, tmp_path / "v.toml"))
        for a, b in zip(jax.tree.leaves(p), jax.tree.leaves(back)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-15)
        assert jax.tree.structure(p) == jax.tree.structure(back)


def test_emu_wear_design_formulas():
    ks, kj, ko = 20e6, 60e6, 40e6
    k = series_stiffness(ks, kj, ko)
    # eq. 7 by hand: two joints and two seats in series with the oil column
    np.testing.assert_allclose(float(k), 1.0 / (2 / ks + 2 / kj + 1 / ko), rtol=1e-14)
    np.testing.assert_allclose(float(joint_stiffness_for_series(k, ks, ko)), kj, rtol=1e-12)
    np.testing.assert_allclose(float(yaw_stiffness(10e6, 10e6)), 5e6)
    np.testing.assert_allclose(float(yaw_lateral_damping_ratio(2e6, 50e3, n_yaw=2, n_lateral=1)), 161.0)


def test_yaw_damper_layouts_geometry_gives_lateral_coupling():
    """An inclined yaw damper couples frame-carbody lateral motion into damper elongation
    ([Li-yaw] §6.1): d(elongation)/dy = sin(angle) per damper, zero at angle 0."""
    tab = ContactTable.from_conicity(0.2, r0=0.625)
    for layout in ("OI", "OO", "SS", "ASS"):
        for deg in (0.0, 6.0):
            p = jr.vehicles.bobo_locomotive(layout, angle_deg=deg)
            m = VehicleModel(p, tab, config="lateral")
            geo = m._geometry()
            i = m.layout.index("carbody.y")
            P = lambda q: m._poses(q, jnp.zeros(()), m.inputs(30.0))[0]  # noqa: E731
            dl = jax.jacfwd(lambda q: m._kinematics(P(q), geo)["yaw"])(jnp.zeros(m.layout.n_coordinates))[:, i]
            expect = math.sin(math.radians(deg))
            np.testing.assert_allclose(np.abs(np.asarray(dl)), expect, atol=1e-12)


def test_yaw_damper_end_points_by_hand_and_general_layout():
    """The four layouts' damper end points against hand-computed numbers ([Li-yaw] Fig. 2,
    Bo-Bo preset: bogies at x = +-5.5 m, b = 1.3 m, L = 0.6 m, h = 1.1 m, angle 6 deg), and
    the ``"general"`` layout with `YAW_DAMPER_LAYOUT_COEFFICIENTS` giving the same points
    (also with a frame offset); OO at angle a is OI at -a."""
    from jaxrail.vehicle import YAW_DAMPER_LAYOUT_COEFFICIENTS
    tab = ContactTable.from_conicity(0.2, r0=0.625)
    c, s = 0.6 * math.cos(math.radians(6.0)), 0.6 * math.sin(math.radians(6.0))
    # rows: [front bogie left, front right, rear left, rear right]; frame end, carbody end (x, y)
    hand = {
        "OI": ([(5.5, 1.3), (5.5, -1.3), (-5.5, 1.3), (-5.5, -1.3)],
               [(5.5 - c, 1.3 + s), (5.5 - c, -1.3 - s), (-5.5 + c, 1.3 + s), (-5.5 + c, -1.3 - s)]),
        "OO": ([(5.5, 1.3), (5.5, -1.3), (-5.5, 1.3), (-5.5, -1.3)],
               [(5.5 - c, 1.3 - s), (5.5 - c, -1.3 + s), (-5.5 + c, 1.3 - s), (-5.5 + c, -1.3 + s)]),
        "SS": ([(5.5, 1.3), (5.5, -1.3), (-5.5, 1.3), (-5.5, -1.3)],
               [(5.5 + c, 1.3 + s), (5.5 - c, -1.3 - s), (-5.5 + c, 1.3 + s), (-5.5 - c, -1.3 - s)]),
        "ASS": ([(5.5 - c, 1.3), (5.5 + c, -1.3), (-5.5 - c, 1.3), (-5.5 + c, -1.3)],
                [(5.5, 1.3 + s), (5.5, -1.3 - s), (-5.5, 1.3 + s), (-5.5, -1.3 - s)]),
    }
    for layout, (pf_hand, pc_hand) in hand.items():
        p = jr.vehicles.bobo_locomotive(layout, angle_deg=6.0)
        pf, pc = VehicleModel(p, tab, config="lateral")._yaw_damper_ends()
        np.testing.assert_allclose(np.asarray(pf)[:, :2], pf_hand, atol=1e-14)
        np.testing.assert_allclose(np.asarray(pc)[:, :2], pc_hand, atol=1e-14)
        np.testing.assert_allclose(np.asarray(pf)[:, 2], 1.1)
        for offset in (0.0, 0.25):
            yd = p.yaw_damper.replace(frame_offset=offset)
            gen = yd.generalised()
            assert gen.layout == "general" and gen.coefficients.tolist() == list(YAW_DAMPER_LAYOUT_COEFFICIENTS[layout])
            ends = [VehicleModel(p.replace(yaw_damper=y), tab, config="lateral")._yaw_damper_ends() for y in (yd, gen)]
            for a, b in zip(*ends):
                np.testing.assert_allclose(np.asarray(b), np.asarray(a), atol=1e-14)
    oo = VehicleModel(jr.vehicles.bobo_locomotive("OO", angle_deg=6.0), tab, config="lateral")._yaw_damper_ends()
    oi = VehicleModel(jr.vehicles.bobo_locomotive("OI", angle_deg=-6.0), tab, config="lateral")._yaw_damper_ends()
    for a, b in zip(oo, oi):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(ValueError, match="coefficients"):
        dataclasses.replace(p.yaw_damper, coefficients=(1.0, 1.0, 0.0))
    with pytest.raises(ValueError, match="shape"):
        jr.vehicle.YawDamper(damper=p.yaw_damper.damper, semi_spacing=1.3, length=0.6, angle=0.0, layout="general")


def test_general_layout_one_program_and_angle_zero(tmp_path):
    """One compiled Jacobian for the four layouts (the coefficients vmapped as data): at angle 0
    the four linearisations are equal (to rounding, up to the sign of reversed dampers' force
    states; the eigenvalues equal), at 6 deg they differ; the angle is a
    differentiable leaf: d/d(angle) of the lateral coupling d(elongation)/d(y_carbody) =
    +-sin(angle) is +-cos(angle) by autodiff; the general layout survives a TOML round trip."""
    from jaxrail.vehicle import YAW_DAMPER_LAYOUT_COEFFICIENTS
    p = jr.vehicles.bobo_locomotive("OI", angle_deg=0.0)
    pg = p.replace(yaw_damper=p.yaw_damper.generalised())
    back = load_vehicle(save_vehicle(pg, tmp_path / "g.toml"))
    assert back.yaw_damper.layout == "general" and back.yaw_damper.coefficients.tolist() == [0.0, 1.0, 0.0]
    assert load_vehicle(save_vehicle(p, tmp_path / "p.toml")).yaw_damper.coefficients is None
    m = VehicleModel(pg, ContactTable.from_conicity(0.04, r0=0.625), config="lateral")
    coeffs = jnp.asarray([YAW_DAMPER_LAYOUT_COEFFICIENTS[k] for k in ("OI", "OO", "SS", "ASS")])

    def jac(co, angle):
        mm = eqx.tree_at(lambda q: (q.params.yaw_damper.coefficients, q.params.yaw_damper.angle), m, (co, angle))
        args = mm.inputs(200 / 3.6)
        return jax.jacfwd(lambda x: mm.rhs(0.0, x, args))(jnp.zeros(mm.n_states))

    J = jax.jit(jax.vmap(jac, in_axes=(0, None)))
    J0, J6 = np.asarray(J(coeffs, 0.0)), np.asarray(J(coeffs, math.radians(6.0)))
    scale = np.max(np.abs(J0))
    for k in range(1, 4):
        # equal up to the sign of the force state of a damper that points the other way
        # (SS/ASS: one damper per bogie reversed against OI/OO): |J| entry by entry
        assert np.max(np.abs(np.abs(J0[k]) - np.abs(J0[0]))) <= 1e-12 * scale
        assert np.max(np.abs(np.abs(J6[k]) - np.abs(J6[0]))) > 1e-6 * scale
    ev = [np.sort_complex(np.linalg.eigvals(j)) for j in J0]
    for k in range(1, 4):
        np.testing.assert_allclose(ev[k], ev[0], rtol=1e-9, atol=1e-9 * np.max(np.abs(ev[0])))
    geo_i = m.layout.index("carbody.y")

    def coupling(angle, co):
        mm = eqx.tree_at(lambda q: (q.params.yaw_damper.coefficients, q.params.yaw_damper.angle), m, (co, angle))
        P = lambda q: mm._poses(q, jnp.zeros(()), mm.inputs(30.0))[0]  # noqa: E731
        geo = mm._geometry()
        return jax.jacfwd(lambda q: mm._kinematics(P(q), geo)["yaw"])(jnp.zeros(mm.layout.n_coordinates))[:, geo_i]

    a = math.radians(6.0)
    value, grad = jax.jit(jax.vmap(lambda co: (coupling(a, co), jax.jacfwd(coupling)(a, co))))(coeffs)
    np.testing.assert_allclose(np.abs(np.asarray(value)), math.sin(a), atol=1e-12)
    np.testing.assert_allclose(np.abs(np.asarray(grad)), math.cos(a), atol=1e-12)


def test_prepared_rhs_equals_rhs():
    """`rhs(..., prepared=model.prepare())` (parameter-only work hoisted out of a solver's
    loop, as `jaxrail.simulate` does) is the same computation: equal bit for bit, also the
    signals, for per-wheelset S1002/UIC60 tables with gauge irregularity on an irregular
    canted curve.  (Against the formulation before `prepare` existed: also 0.0, full and
    lateral configs, shared and per-wheelset tables; development check.)"""
    p = jr.vehicles.high_speed_car()
    tab = jr.vehicles.default_contact(p)
    m = VehicleModel(p, [tab] * p.n_wheelsets, config="lateral", gauge_irregularity=True)
    trk = jr.track.curve(1200.0, 0.08, length=300.0, transition=60.0, start=10.0,
                         irregularity=jr.track.irregularity("german-low", 600.0, seed=0))
    args = m.inputs(60.0, trk, 50.0)
    xs = jnp.stack([_random_state(m, s, 2e-3) for s in range(4)])

    def both(x):
        pre = m.prepare()
        return (m.rhs(0.3, x, args), m.rhs(0.3, x, args, prepared=pre),
                m.signals(0.3, x, args)["wheelset0_sum_Y"], m.signals(0.3, x, args, prepared=pre)["wheelset0_sum_Y"])
    plain, prep, y_plain, y_prep = jax.jit(jax.vmap(both))(xs)
    np.testing.assert_array_equal(np.asarray(prep), np.asarray(plain))
    np.testing.assert_array_equal(np.asarray(y_prep), np.asarray(y_plain))
