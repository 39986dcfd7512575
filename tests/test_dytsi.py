"""The DYTSI Cooperrider car and its RSGEO contact table (issue 21).

References: shared/data/peer-dytsi/MODEL.md (the peer's parameters and equations) and its
README (values read from RSGEO_1o40.dat).  One model is built and compiled per module."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrail as jr
from jaxrail.contact import load_rsgeo
from reference_data import shared_data

N_SYM = 3401          # rows -17.00 ... +17.00 mm; the +17.01 mm row has no mirror node
I0 = 1700             # the y = 0 row


@pytest.fixture(scope="module")
def rsgeo_path():
    return shared_data() / "peer-dytsi" / "RSGEO_1o40.dat"


@pytest.fixture(scope="module")
def raw(rsgeo_path):
    return np.loadtxt(rsgeo_path, skiprows=2)


@pytest.fixture(scope="module")
def table(rsgeo_path):
    return load_rsgeo(rsgeo_path)


@pytest.fixture(scope="module")
def car(table):
    model = jr.vehicles.dytsi_cooperrider(table)
    args = model.inputs(50.0)
    rhs = lambda x: model.rhs(0.0, x, args)  # noqa: E731
    # one compiled program for everything the tests evaluate (the compile is most of their time)
    full = jax.jit(lambda x: (rhs(x), model.wheel_rail(0.0, x, args), jax.jacfwd(rhs)(x)))
    evaluate = lambda x: full(x)[:2]  # noqa: E731
    jacobian = lambda x: full(x)[2]  # noqa: E731
    return model, args, evaluate, jacobian


# ------------------------------------------------------------------ load_rsgeo
def test_rsgeo_columns_reproduced_at_nodes(table, raw):
    d = raw[:N_SYM]
    assert raw.shape == (3402, 13) and table.n == N_SYM
    left = dict(y=0, r_left=6, contact_angle_left=2)
    for field, j in left.items():
        assert np.array_equal(np.asarray(getattr(table, field)), d[:, j]), field
    assert np.array_equal(np.asarray(table.r_right), d[::-1, 6])
    assert np.array_equal(np.asarray(table.contact_angle_right), d[::-1, 2])
    np.testing.assert_array_equal(np.asarray(table.y_contact_left), d[:, 0] + d[:, 5])
    np.testing.assert_array_equal(np.asarray(table.y_contact_right), d[:, 0] - d[::-1, 5])
    patch = dict(normal_load=1, a=3, b=4, c11=7, c22=8, c23=9, penetration=11)
    for q, j in patch.items():
        assert np.array_equal(np.asarray(getattr(table.patch, f"{q}_left")), d[:, j]), q
        assert np.array_equal(np.asarray(getattr(table.patch, f"{q}_right")), d[::-1, j]), q
    assert float(table.r0_left) == float(table.r0_right) == d[I0, 6] == 0.4248829
    # the splines pass through the nodes (to rounding of the node position)
    nodes = d[[10, 900, I0, 2584, 3000], 0]
    np.testing.assert_allclose(np.asarray(table.at(nodes).r_left), d[[10, 900, I0, 2584, 3000], 6], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(table.patch_at(nodes).c22_left), d[[10, 900, I0, 2584, 3000], 8],
                               rtol=1e-11)
    # README values at y = 0
    p0 = table.patch_at(0.0)
    np.testing.assert_allclose([float(p0.a_left), float(p0.b_left), float(p0.c11_left), float(p0.c22_left),
                                float(p0.c23_left), float(p0.normal_load_left)],
                               [5.952e-3, 6.653e-3, 4.1246, 3.5631, 1.3703, 66661.0], rtol=1e-4)


def test_rsgeo_rolling_radius_difference(table):
    """(r(y) - r(-y))/(2y) as the data README lists it (tolerance: half the last digit)."""
    listed = {1: (0.0275, 5e-5), 2: (0.0354, 5e-5), 3: (0.057, 5e-4), 4: (0.086, 5e-4), 5: (0.092, 5e-4),
              6: (0.095, 5e-4), 7: (0.103, 5e-4), 8: (0.249, 5e-4)}
    for mm, (value, tol) in listed.items():
        y = mm * 1e-3
        assert abs(float(table.delta_r_at(y)) / (2 * y) - value) <= tol, mm
    # the contact angle jumps from 0.99 to 1.10 rad between 8.84 and 8.85 mm (README)
    np.testing.assert_allclose(np.asarray(table.at(jnp.array([8.84e-3, 8.85e-3])).contact_angle_left),
                               [0.99124761, 1.0961358], rtol=1e-9)


def test_rsgeo_constraint_roll_and_height(table, raw):
    """roll(y), z(y) integrate the no-penetration conditions: their increments between nodes
    are the trapezoidal rule of the closed-form slopes from the file's contact angles, radii
    and contact positions (left at y, right at -y)."""
    d = raw[:N_SYM]
    t_l, t_r = np.tan(d[:, 2]), np.tan(d[::-1, 2])
    aw_l, aw_r, r_l, r_r = d[:, 5], d[::-1, 5], d[:, 6], d[::-1, 6]
    droll = (t_l + t_r) / (aw_l + aw_r - t_l * r_l - t_r * r_r)
    dz = t_l - droll * (aw_l - t_l * r_l)
    dy = np.diff(d[:, 0])
    np.testing.assert_allclose(np.diff(np.asarray(table.roll)) / dy, (droll[1:] + droll[:-1]) / 2, rtol=1e-9)
    np.testing.assert_allclose(np.diff(np.asarray(table.z)) / dy, (dz[1:] + dz[:-1]) / 2, rtol=1e-8, atol=1e-12)
    assert float(table.roll[I0]) == 0.0 and float(table.z[I0]) == 0.0
    # symmetric pair: roll odd, height even in y
    np.testing.assert_allclose(np.asarray(table.roll), -np.asarray(table.roll)[::-1], atol=1e-15)
    np.testing.assert_allclose(np.asarray(table.z), np.asarray(table.z)[::-1], atol=1e-15)


def _write(tmp_path, lines):
    p = tmp_path / "bad.dat"
    p.write_text("\n".join(lines) + "\n")
    return p


@pytest.mark.parametrize("case, match", [
    ("columns", r"line 5: 12 columns, expected 13"),
    ("decreasing", r"line 6, column 1 \('rh\(51\)'\): y = .* does not increase"),
    ("uneven", r"line 7, column 1 \('rh\(51\)'\): non-uniform y grid"),
    ("nan", r"line 4, column 3 \('DATAN\(TANDJA\(1,1\)\)'\): nan is not finite"),
    ("text", r"line 8, column 4 \('a\(1,1\)'\): cannot read 'abc'"),
    ("negative", r"line 9, column 5 \('b\(1,1\)'\): b must be > 0"),
    ("header", r"an RSGEO table starts with a line '#'"),
])
def test_rsgeo_malformed_files(tmp_path, rsgeo_path, case, match):
    lines = rsgeo_path.read_text().splitlines()[:2 + 12]     # '#', header, rows on lines 3..14
    rows = [ln.split() for ln in lines[2:]]
    if case == "columns":
        rows[2] = rows[2][:-1]
    elif case == "decreasing":
        rows[3][0] = rows[2][0]
    elif case == "uneven":
        rows[4][0] = f"{float(rows[4][0]) + 3e-6:.10e}"
    elif case == "nan":
        rows[1][2] = "nan"
    elif case == "text":
        rows[5][3] = "abc"
    elif case == "negative":
        rows[6][4] = "-1e-3"
    body = [" ".join(r) for r in rows]
    head = lines[:2] if case != "header" else lines[1:2]
    with pytest.raises(ValueError, match=match):
        load_rsgeo(_write(tmp_path, head + body))


# ------------------------------------------------------------------ the car
def test_centred_car_static_equilibrium_and_wheel_loads(car, table):
    model, args, evaluate, _ = car
    assert model.n_states == 46 and model.layout.n_internal == 0     # Kelvin elements: no internal states
    x0 = model.equilibrium_state(args)
    xdot, wr = evaluate(x0)
    assert float(jnp.max(jnp.abs(xdot))) < 1e-8                             # measured 3e-12
    p = model.params
    # MODEL.md §3: primary preload (Mc + 2 Mb) g / 8 = 61.59 kN; wheel load = weight / 8
    weight = (44388.0 + 2 * 2918.9 + 4 * 1022.0) * 9.81
    np.testing.assert_allclose(np.asarray(wr.Q), weight / 8, rtol=1e-12)
    np.testing.assert_allclose(float(p.total_mass * p.gravity), weight, rtol=1e-14)
    n0 = float(table.patch_at(0.0).normal_load_left)
    assert np.max(np.abs(np.asarray(wr.N) / n0 - 1)) < 5e-3                 # measured -0.078 %
    # the semi-axes are the table's at N0, scaled by (N/N0)^(1/3)
    np.testing.assert_allclose(np.asarray(wr.a), float(table.patch_at(0.0).a_left) * (wr.N / n0) ** (1 / 3),
                               rtol=1e-12)


def test_suspension_stiffness_by_hand(car):
    """Connection points and rates of MODEL.md §3 seen through the Jacobian of the rhs:
    carbody lateral -4 k4, frame yaw -(4 k2 s1^2 + 4 k1 u2^2 + 2 k6 1.5^2), frame vertical
    -(4 k3 + 2 k5), secondary yaw damping 2 D6 1.5^2 (per bogie)."""
    model, args, _, jacobian = car
    lay = model.layout
    J = jacobian(model.equilibrium_state(args))
    mass = np.asarray(model.coordinate_inertia())
    nq = lay.n_coordinates

    def k(body, dof, rate=False):
        i = lay.index(f"{body}.{dof}") + nq     # acceleration row
        j = lay.index(f"{body}.{dof}_dot" if rate else f"{body}.{dof}")
        return float(J[i, j]) * mass[i - nq]

    k1, k2, k3, k4, k5, k6, d6 = 1.823e6, 3.646e6, 3.646e6, 1.823e5, 3.333e5, 9.0335e5, 1.66669e5
    np.testing.assert_allclose(k("carbody", "y"), -4 * k4, rtol=1e-9)
    np.testing.assert_allclose(k("frame0", "psi"), -(4 * k2 * 0.62 ** 2 + 4 * k1 * 1.074 ** 2 + 2 * k6 * 1.5 ** 2),
                               rtol=1e-9)
    np.testing.assert_allclose(k("frame1", "z"), -(4 * k3 + 2 * k5), rtol=1e-9)
    np.testing.assert_allclose(k("frame0", "psi", rate=True), -2 * d6 * 1.5 ** 2, rtol=1e-9)


def _moving_state(model):
    """Wheelsets off-centre between the table's nodes (0.01 mm apart; see the Jacobian test)."""
    lay = model.layout
    x = np.zeros(model.n_states)
    for i, (y, psi, yd, psid) in enumerate([(1.0045e-3, 2e-4, 0.02, 0.01), (-2.0055e-3, -5e-4, -0.01, 0.02),
                                            (3.0035e-3, 1e-3, 0.03, -0.02), (0.5065e-3, 4e-3, 0.0, 0.05)]):
        x[lay.index(f"wheelset{i}.y")], x[lay.index(f"wheelset{i}.psi")] = y, psi
        x[lay.index(f"wheelset{i}.y_dot")], x[lay.index(f"wheelset{i}.psi_dot")] = yd, psid
    x[lay.index("frame0.y")], x[lay.index("carbody.phi_dot")] = 1e-3, 1e-3
    return jnp.asarray(x)


def test_creep_forces_equal_model_md_by_hand(car, table):
    """MODEL.md §4.4 written out: Kalker linear with the tabulated patch, SHE saturation;
    creepages of §4.3 (longitudinal and spin; straight track, r0 = r(0))."""
    model, args, evaluate, _ = car
    x = _moving_state(model)
    wr = evaluate(x)[1]
    V, G, mu = 50.0, 2.1e11 / (2 * (1 - 0.27)), 0.15
    lay = model.layout
    u_all = []
    for i in range(4):
        yw = float(wr.y_rel[i])
        psid = float(x[lay.index(f"wheelset{i}.psi_dot")])
        c, pt = table.at(yw), table.patch_at(yw)
        r0 = 0.4248829
        for side, sgn in (("left", -1.0), ("right", 1.0)):
            r, delta = float(getattr(c, f"r_{side}")), float(getattr(c, f"contact_angle_{side}"))
            a_w = float(getattr(c, f"y_contact_{side}")) - yw
            xi = 1 - r / r0 - a_w * psid / V                      # §4.3, (a_w signed: + left)
            spin = (sgn * (V / r0) * np.sin(delta) + psid * np.cos(delta)) / V
            s = 0 if side == "left" else 1
            np.testing.assert_allclose(float(wr.xi[i, s]), xi, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(float(wr.spin[i, s]), spin, rtol=1e-12)
            N = float(wr.N[i, s])
            scale = (N / float(getattr(pt, f"normal_load_{side}"))) ** (1 / 3)
            a, b = float(getattr(pt, f"a_{side}")) * scale, float(getattr(pt, f"b_{side}")) * scale
            eta = float(wr.eta[i, s])
            fx = -a * b * G * float(getattr(pt, f"c11_{side}")) * xi
            fy = -a * b * G * (float(getattr(pt, f"c22_{side}")) * eta
                               + np.sqrt(a * b) * float(getattr(pt, f"c23_{side}")) * spin)
            u = np.hypot(fx, fy) / (mu * N)
            F = mu * N * (u - u ** 2 / 3 + u ** 3 / 27) if u < 3 else mu * N
            u_all.append(u)
            np.testing.assert_allclose(float(wr.Fx[i, s]), F / np.hypot(fx, fy) * fx, rtol=1e-10)
            np.testing.assert_allclose(float(wr.Fy[i, s]), F / np.hypot(fx, fy) * fy, rtol=1e-10)
    assert min(u_all) < 1 and max(u_all) > 3                      # both branches of SHE
    assert float(jnp.max(jnp.abs(wr.Mz))) == 0.0                  # DYTSI: no spin moment


def test_jacobian_equals_central_differences(car):
    """Forward-mode Jacobian vs central differences at a moving, off-centre state.

    The wheelsets sit between table nodes and the steps (1e-7 m, 1e-6 m/s) stay inside one
    node interval: the rhs depends on roll'(y) y_dot, and roll'' of a cubic spline has a
    corner at every node, where central differences are only O(h) accurate."""
    model, args, evaluate, jacobian = car
    x = _moving_state(model)
    J = np.asarray(jacobian(x))
    h = np.where(np.asarray(model.layout.kinds) == "velocity", 1e-6, 1e-7)
    fd = np.stack([(np.asarray(evaluate(x.at[j].add(h[j]))[0]) - np.asarray(evaluate(x.at[j].add(-h[j]))[0]))
                   / (2 * h[j]) for j in range(model.n_states)], axis=1)
    scale = np.abs(J).max(axis=1, keepdims=True) + 1e-12
    assert np.max(np.abs(J - fd) / scale) < 1e-5     # measured 4.8e-6 (O(h^2); 5.6e-4 at a node)


# ------------------------------------------------------------------ track presets
def test_dytsi_track_presets():
    """MODEL.md §2.5: R1600 m, Phi_se = 0.073399221 rad reached linearly over 20 s."""
    v = 40.0
    sc = jr.track.dytsi_curve(v)
    body = sc.track(jnp.asarray(v * 20.0 + 100.0))
    half = sc.track(jnp.asarray(v * 10.0))
    np.testing.assert_allclose([float(body.curvature), float(body.roll)], [-1 / 1600.0, 0.073399221302151],
                               rtol=1e-12)
    np.testing.assert_allclose([float(half.curvature), float(half.roll)], [-0.5 / 1600.0, 0.5 * 0.073399221302151],
                               rtol=1e-9)
    np.testing.assert_allclose(1.5 * np.sin(0.073399221302151), 0.110, rtol=1e-4)   # 110 mm cant
    st = jr.track.dytsi_straight(v).track(jnp.asarray(500.0))
    assert float(st.curvature) == 0.0 and float(st.roll) == 0.0


# ------------------------------------------------------------------ tabulated patch of a profile table
def test_tabulated_patch_equals_curvature_path_on_s1002_uic60():
    """`tabulate_patch` against the Hertz ellipse from interpolated curvatures (what the model
    computes without a patch): a, b scaled to N = 80 kN, C11 ... C33, both wheels.

    Equal at the nodes; between them the two interpolations differ (measured, 201 nodes over
    +-10 mm): median 2.6e-7, 1.3e-3 in the smooth part of |y| <= 5 mm (largest beside the jump
    at 0.2 mm, where the curvature sum falls to 0.58 1/m), 0.037 at the flange root (5-7 mm),
    0.77 inside the contact-point jump intervals (where both step by different cubics)."""
    from jaxrail.contact import geometry, hertz_ellipse, kalker_coefficients, s1002, tabulate_patch, uic60

    tab = geometry(s1002(), uic60(), n=201, y_max=0.010)      # the table of test_geometry (shared compile)
    tp = jax.jit(tabulate_patch)(tab)
    y = np.asarray(tab.y)
    dense = np.linspace(-0.010, 0.010, 8001)

    @jax.jit
    def relative_difference(yq):
        N = jnp.full(yq.shape, 8e4)
        c, p = tab.at(yq), tp.patch_at(yq)
        out = []
        for side in ("left", "right"):
            hz = hertz_ellipse(N, wheel_radius=getattr(c, f"r_{side}"), E=2.1e11, nu=0.28, method="exact",
                               wheel_curvature=getattr(c, f"curvature_wheel_{side}"),
                               rail_curvature=getattr(c, f"curvature_rail_{side}"))
            s = (N / getattr(p, f"normal_load_{side}")) ** (1 / 3)
            ref = (hz.a, hz.b, *kalker_coefficients(hz.a / hz.b, 0.28))
            got = [getattr(p, f"{q}_{side}") for q in ("a", "b", "c11", "c22", "c23", "c33")]
            out += [g * (s if q < 2 else 1.0) / r - 1 for q, (g, r) in enumerate(zip(got, ref))]
        return jnp.abs(jnp.stack(out)).max(0)

    e = np.asarray(relative_difference(jnp.asarray(np.concatenate([y, dense]))))
    e_nodes, e = e[:y.size], e[y.size:]
    jumps = np.flatnonzero(np.asarray(tab.jump_left | tab.jump_right)[:-1])
    assert jumps.size >= 4                                     # S1002/UIC60 1:40 has jumps
    in_jump = np.zeros(dense.shape, bool)
    for i in jumps:
        in_jump |= (dense >= y[i]) & (dense <= y[i + 1])
    assert e_nodes.max() < 1e-12
    assert np.median(e) < 1e-6
    assert e[~in_jump & (np.abs(dense) <= 5e-3)].max() < 2e-3
    assert e[~in_jump & (np.abs(dense) > 5e-3) & (np.abs(dense) <= 7e-3)].max() < 0.05
    assert e[in_jump].max() < 1.0


# ------------------------------------------------------------------ elastic normal contact
def test_elastic_normal_contact_loads_by_hand(table):
    """normal_contact="elastic": wheelset z and roll free, N = N0 (1 + dq/q0)^1.5 (MODEL.md
    §4.2) with dq = sin(d) droll r - cos(d) (dz + droll a_w) on the left wheel and
    -sin(d) droll r - cos(d) (dz - droll a_w) on the right (straight track); at the
    rigid-contact position N = N0(y)."""
    model = jr.vehicles.dytsi_cooperrider(table, normal_contact="elastic")
    lay = model.layout
    assert model.n_states == 62 and lay.index("wheelset0.z") == 1 and lay.index("wheelset3.phi") == 14
    args = model.inputs(50.0)
    wheel_rail = jax.jit(lambda x: model.wheel_rail(0.0, x, args))
    x = np.zeros(model.n_states)
    ys, dzs, dphis = (1.0045e-3, -2.0055e-3, 3.0035e-3, 0.0), (-2e-6, 1e-6, -5e-6, 0.0), (1e-5, -2e-5, 0.0, 0.0)
    for i in range(4):
        c = table.at(ys[i])
        x[lay.index(f"wheelset{i}.y")] = ys[i]
        x[lay.index(f"wheelset{i}.z")] = float(c.z) + dzs[i]          # above the rigid-contact height
        x[lay.index(f"wheelset{i}.phi")] = float(c.roll) + dphis[i]
    wr = wheel_rail(jnp.asarray(x))
    for i in range(4):
        c, p = table.at(ys[i]), table.patch_at(ys[i])
        for s, side, sgn in ((0, "left", -1.0), (1, "right", 1.0)):
            d, r = float(getattr(c, f"contact_angle_{side}")), float(getattr(c, f"r_{side}"))
            arm = float(getattr(c, f"y_contact_{side}")) - ys[i]            # a_w left, -a_w right
            dq = -sgn * np.sin(d) * dphis[i] * r - np.cos(d) * (dzs[i] + dphis[i] * arm)
            N = float(getattr(p, f"normal_load_{side}")) * (1 + dq / float(getattr(p, f"penetration_{side}"))) ** 1.5
            np.testing.assert_allclose(float(wr.N[i, s]), N, rtol=1e-12)
            np.testing.assert_allclose(float(wr.Q[i, s]), N * np.cos(d), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(wr.N[3]), float(table.patch_at(0.0).normal_load_left), rtol=1e-13)


def test_dytsi_params_table_and_toml_round_trip(tmp_path):
    """MODEL.md §2 values in the parameter tree, derived rates of §2.2, TOML round trip."""
    from jaxrail.vehicle import load_vehicle, save_vehicle

    p = jr.vehicles.dytsi_cooperrider_params()
    assert (float(p.carbody.mass), float(p.frame.mass), float(p.wheelset.mass)) == (44388.0, 2918.9, 1022.0)
    assert float(p.carbody.pitch_inertia) == 2.8e5                                   # quirk 2
    assert float(jr.vehicles.dytsi_cooperrider_params(pitch_inertia="declared").carbody.pitch_inertia) == 5.0e5
    np.testing.assert_allclose(float(p.contact.shear_modulus), 1.4384e11, rtol=1e-4)
    np.testing.assert_allclose([float(p.frame.cg_height), float(p.carbody.cg_height)], [0.5012, 2.0596], rtol=1e-14)
    # §2.2 derived: primary yaw 2 k2 s1^2 = 2.803e6 N m/rad; secondary yaw 2 k6 1.5^2 = 4.065e6 N m/rad
    np.testing.assert_allclose(2 * float(p.primary.kx) * float(p.primary.semi_spacing) ** 2, 2.803e6, rtol=1e-3)
    yd = p.yaw_damper
    np.testing.assert_allclose(2 * float(yd.stiffness) * float(yd.semi_spacing) ** 2, 4.065e6, rtol=1e-3)
    np.testing.assert_allclose(2 * float(yd.damper.damping) * float(yd.semi_spacing) ** 2, 7.50e5, rtol=1e-3)
    q = load_vehicle(save_vehicle(p, tmp_path / "dytsi.toml"))
    assert q.yaw_damper.maxwell is False and float(q.yaw_damper.stiffness) == float(yd.stiffness)
    for a, b in zip(jax.tree.leaves(p), jax.tree.leaves(q)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(ValueError, match="pitch_inertia"):
        jr.vehicles.dytsi_cooperrider_params(pitch_inertia="x")
    with pytest.raises(ValueError, match="YawDamper.stiffness must be 0 for a Maxwell element"):
        jr.vehicle.YawDamper(damper=yd.damper, semi_spacing=1.5, length=0.759, angle=0.0, stiffness=1e5)
