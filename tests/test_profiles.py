"""Profiles: S1002/UIC60 definitions vs data files, loaders, hollow wear and perturbation."""

from __future__ import annotations


import jaxrail  # noqa: F401  (enables float64)
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrail.contact.profile import Profile
from jaxrail.contact.profile_io import load_profile, mbench_s1002, mbench_uic60, save_profile_csv
from jaxrail.contact.standard_profiles import (S1002_JOINTS_MM, e1_60, s1002, s1002_height_mm, uic60,
                                               uic60_depth_mm, uic60_geometry)
from jaxrail.contact.wear import (HOLLOW_WEAR_TABLE1, fit_hollow_wear_row, hollow_metrics, hollow_wear,
                                  hollow_wear_series, perturb, perturbation, wear_shape)


from reference_data import shared_data

DATA = shared_data()
MBENCH = DATA / "profiles" / "mbench"
EN = DATA / "profiles" / "en15302"


# ----------------------------------------------------------------- S1002
def test_s1002_function_table():
    # REFERENCES.md §1.1 function values
    S = [60, 40, 20, 10, 0, -10, -20, -30, -38, -40, -45, -55, -60, -65, -70]
    F = [-2.63568, -1.30234, -0.31176, -0.20840, 0, 0.52276, 1.59656, 3.92157, 10.96772, 16.29070,
         23.53771, 28.00000, 26.90871, 22.93567, 9.51926]
    np.testing.assert_allclose(s1002_height_mm(S), F, atol=6e-6)


def test_s1002_matches_mbench_file():
    w = load_profile(MBENCH / "MBench_S1002_v3.prw")
    assert w.kind == "wheel" and w.n == 399
    y, z = w.to_mm()
    err = np.abs(-s1002_height_mm(y) - z)
    joints = np.array(S1002_JOINTS_MM)[[1, 2]]
    near = np.any(np.abs(y[:, None] - joints[None, :]) < 0.05, axis=1)
    assert err[~near].max() < 1e-5
    assert err.max() < 2e-4
    assert err.max() < 2e-6  # in fact no file point is at a stepping joint


def test_s1002_profile_points():
    p = s1002()
    y, z = p.to_mm()
    assert p.kind == "wheel" and y[0] == pytest.approx(-70) and y[-1] == pytest.approx(60)
    assert np.all(np.diff(y) > 0)
    seg = np.hypot(np.diff(y), np.diff(z))
    assert seg.max() < 0.32  # 0.25 mm, up to 1.25x next to an inserted joint
    for j in S1002_JOINTS_MM:  # every joint is a point
        assert np.min(np.abs(y - j)) < 1e-9
    np.testing.assert_allclose(z, -s1002_height_mm(np.round(y, 9)), atol=1e-12)  # round: joints exact
    assert z.min() == pytest.approx(-28.0, abs=1e-6) and y[np.argmin(z)] == pytest.approx(-55.0, abs=0.3)
    # spline through the points vs the file points, away from the vertical flange back
    w = mbench_s1002()
    e = np.abs(np.asarray(p(w.y)) - np.asarray(w.z)) * 1e3
    assert e[np.asarray(w.y) > -0.069].max() < 5e-4
    q = s1002(n=401, y_range=(-0.06, 0.05))
    assert q.y[0] == pytest.approx(-0.06) and q.y[-1] == pytest.approx(0.05)


def test_s1002_errors():
    with pytest.raises(ValueError, match="y_range"):
        s1002(y_range=(-0.08, 0.06))
    with pytest.raises(ValueError, match="n must"):
        s1002(n=3)


# ----------------------------------------------------------------- UIC60
def test_uic60_construction():
    g = uic60_geometry()
    c300, c80, c13 = map(np.array, (g["c300"], g["c80"], g["c13"]))
    assert np.hypot(*(c300 - c80)) == pytest.approx(220.0)
    assert np.hypot(*(c80 - c13)) == pytest.approx(67.0)
    # REFERENCES.md §1.2 table
    np.testing.assert_allclose(c80, (7.700, 80.135), atol=1e-3)
    np.testing.assert_allclose(c13, (23.016, 14.909), atol=1e-3)
    assert g["t80_13"][0] == pytest.approx(25.99, abs=0.01)
    assert g["t80_13"][1] == pytest.approx(2.253, abs=1e-3)
    r = uic60()
    y, z = r.to_mm()
    assert r.kind == "rail" and r.cant_included == 0.0
    assert np.all(np.diff(y) > 0) and z.max() == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(z, z[::-1], atol=1e-12)  # symmetric
    # gauge point 14 mm below the crown on R13 at |y| = 35.98
    gp = np.interp(-14.0, z[y > 0][::-1], y[y > 0][::-1])
    assert gp == pytest.approx(35.98, abs=0.01)
    assert e1_60().name == "60E1"


def _mbench_rail_uncanted():
    r = load_profile(MBENCH / "MBench_UIC60_v3.prr")
    assert r.kind == "rail" and r.cant_included == pytest.approx(1 / 40)
    y, z = r.to_mm()
    a = np.arctan(1 / 40)  # rotate clockwise (z up) to undo the gauge-side-down cant
    yu, zu = np.cos(a) * y + np.sin(a) * z, -np.sin(a) * y + np.cos(a) * z
    top = np.abs(yu - yu[np.argmax(zu)]) < 9.0  # crown R300: fit a circle, put its top at the origin
    A = np.c_[2 * yu[top], 2 * zu[top], np.ones(top.sum())]
    cy, cz, c = np.linalg.lstsq(A, yu[top] ** 2 + zu[top] ** 2, rcond=None)[0]
    R = np.sqrt(c + cy**2 + cz**2)
    return yu - cy, zu - (cz + R), R


def test_uic60_vs_mbench_rail():
    yu, zu, R = _mbench_rail_uncanted()
    assert R == pytest.approx(300.0, abs=1e-3)
    head = (np.abs(yu) <= 36.0) & (zu >= -14.0)
    dev = np.abs(-zu[head] - uic60_depth_mm(yu[head]))
    assert head.sum() > 300 and dev.max() < 2e-4  # measured 4.6e-5 mm
    flank = (np.abs(yu) > 36.0) & (np.abs(yu) < uic60_geometry()["flank_end"][0])
    dev_f = np.abs(-zu[flank] - uic60_depth_mm(yu[flank])) * 0.05  # vertical -> normal on the 1:20 flank
    assert dev_f.max() < 1e-4


# ----------------------------------------------------------------- loaders
def test_mbench_loaders_and_package_copies():
    w, r = mbench_s1002(), mbench_uic60()
    w2 = load_profile(MBENCH / "MBench_S1002_v3.prw")
    np.testing.assert_array_equal(np.asarray(w.z), np.asarray(w2.z))
    y, z = w.to_mm()
    assert y[0] == pytest.approx(-69.612628) and y[-1] == pytest.approx(60.0)
    assert z[-1] == pytest.approx(2.6356764)  # radius smaller on the outer tread: z up
    assert z.min() == pytest.approx(-28.0, abs=1e-3)
    yr, zr = r.to_mm()
    assert r.n == 495 and yr[0] == pytest.approx(-43.704898) and yr[-1] == pytest.approx(30.595912)
    assert zr.max() == pytest.approx(0.0, abs=1e-4) and zr[0] == pytest.approx(-38.510726)
    # R13 centres of the canted file (REFERENCES §1.2): gauge side lower
    assert zr[np.argmin(np.abs(yr + 30.13))] < zr[np.argmin(np.abs(yr - 15.89))]


@pytest.mark.parametrize("letter,values", [
    ("A", [-9.519, -28.000, -16.290, -4.358, -1.971, -0.680, 0.000, 0.389, 0.492, 0.492, 1.159, 1.826, 2.493, 7.493]),
    ("B", [-9.519, -28.000, -16.290, -4.480, -2.107, -0.629, 0.000, 0.250, 0.500, 0.750, 1.250, 1.750, 2.251, 7.250]),
    ("H", [-9.519, -28.000, -16.290, -4.321, -2.210, -0.250, 0.000, 0.250, 0.500, 0.750, 1.417, 2.084, 2.751, 7.751]),
    ("I", [-9.519, -28.000, -16.289, -5.113, -2.529, -0.837, 0.000, 0.104, 0.104, 0.104, 0.771, 1.438, 2.105, 7.105]),
])
def test_en15302_wheels(letter, values):
    w = load_profile(EN / f"RUIC519{letter}.dat", kind="wheel")
    assert w.n == 1001 and w.cant_included == 0.0
    y, z = w.to_mm()
    yq = [-70, -55, -40, -30, -20, -10, 0, 10, 20, 30, 40, 50, 60, 65]
    np.testing.assert_allclose(np.interp(yq, y, z), values, atol=1e-3 + 1e-9)


def test_en15302_rail():
    r = load_profile(EN / "SUIC519A.dat", kind="rail")
    assert r.n == 1001 and r.cant_included == pytest.approx(1 / 20)
    y, z = r.to_mm()
    yq = [-32.5, -30, -25, -20, -10, 0, 10, 14.33, 20, 25, 30, 35, 39]
    ref = [-14.000, -8.047, -4.056, -2.547, -0.776, 0.000, 0.420, 0.492, 0.288, -0.227, -1.126, -3.907, -10.665]
    np.testing.assert_allclose(np.interp(yq, y, z), ref, atol=1e-3 + 1e-9)
    assert load_profile(EN / "SUIC519A.dat", kind="rail", cant_included=0.0).cant_included == 0.0


def test_csv_round_trip(tmp_path):
    for p in (s1002(), mbench_uic60()):
        f = save_profile_csv(p, tmp_path / f"{p.kind}.csv")
        q = load_profile(f, kind=p.kind, cant_included=p.cant_included if p.kind == "rail" else None)
        np.testing.assert_allclose(np.asarray(q.y), np.asarray(p.y), rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(q.z), np.asarray(p.z), rtol=0, atol=1e-12)
        assert q.kind == p.kind and q.cant_included == p.cant_included
    # header-less, unsorted csv
    g = tmp_path / "plain.csv"
    yy = np.linspace(-10, 10, 11)[::-1]
    g.write_text("\n".join(f"{a},{a**2 / 100}" for a in yy))
    q = load_profile(g, kind="wheel")
    assert np.all(np.diff(np.asarray(q.y)) > 0) and float(q.z[0]) == pytest.approx(1e-3)


def test_loader_errors(tmp_path):
    with pytest.raises(ValueError, match="kind"):
        load_profile(EN / "RUIC519A.dat")  # kind required for .dat
    with pytest.raises(ValueError, match="contradicts"):
        load_profile(MBENCH / "MBench_S1002_v3.prw", kind="rail")
    with pytest.raises(ValueError, match="format"):
        load_profile(MBENCH / "MBench_S1002_v3.prw", format="xyz")
    bad = tmp_path / "bad.csv"
    bad.write_text("y,z\n1,2\n3,abc\n")
    with pytest.raises(ValueError, match="non-numeric"):
        load_profile(bad, kind="wheel")
    few = tmp_path / "few.csv"
    few.write_text("1,2\n3,4\n")
    with pytest.raises(ValueError, match="at least"):
        load_profile(few, kind="wheel")
    ext = tmp_path / "p.xyz"
    ext.write_text("1 2\n")
    with pytest.raises(ValueError, match="extension"):
        load_profile(ext, kind="wheel")
    nopts = tmp_path / "np.prw"
    nopts.write_text("! nothing\n")
    with pytest.raises(ValueError, match="point"):
        load_profile(nopts)
    with pytest.raises(FileNotFoundError):
        load_profile(tmp_path / "missing.prw")
    with pytest.raises(ValueError, match="wheel profile"):
        hollow_wear(uic60(), 1e-3, 0.04)
    with pytest.raises(ValueError, match="zone"):
        perturb(s1002(), jnp.zeros(3), zone=(0.01, 0.0))


# ----------------------------------------------------------------- wear
W = s1002()


def test_hollow_wear_identity_and_depth():
    same = hollow_wear(W, 0.0, 0.05, 0.003)
    np.testing.assert_array_equal(np.asarray(same.z), np.asarray(W.z))
    worn = hollow_wear(W, 1e-3, 0.05, 0.004)
    dz = np.asarray(worn.z - W.z)
    assert dz.min() >= 0.0 and dz.max() <= 1e-3
    assert float(wear_shape(0.004, 1e-3, 0.05, 0.004)) == 1e-3
    y = np.asarray(W.y)
    assert np.all(dz[np.abs(y - 0.004) >= 0.025] == 0.0)
    m = hollow_metrics(worn, W)
    assert m["max_removed"] == pytest.approx(1e-3, rel=1e-6) and m["hollow_depth"] > 2e-4
    assert hollow_metrics(W, W)["hollow_depth"] == 0.0  # new S1002 tread is not hollow


def test_hollow_wear_series():
    rows = hollow_wear_series()
    assert [r["label"] for r in rows] == ["W1", "W2", "W3", "W4", "W5"]
    for r, p in zip(rows, hollow_wear_series(profiles=True)):
        m = hollow_metrics(p, W)
        assert m["wear_depth"] == pytest.approx(r["wear_depth"], abs=2e-6)
        assert m["hollow_depth"] == pytest.approx(r["hollow_depth"], abs=2e-6)
    # the stored fit is what fit_hollow_wear_row produces (one row, to keep the test short)
    _, Wd, H, h = HOLLOW_WEAR_TABLE1[4]
    np.testing.assert_allclose(fit_hollow_wear_row(W, Wd, H, h), [rows[4][k] for k in ("depth", "width", "centre")],
                               atol=1e-8)


def test_hollow_wear_gradient_vs_fd():
    yq = jnp.array([-0.01, 0.0, 0.008, 0.02])

    def f(p):
        return hollow_wear(W, p[0], p[1], p[2])(yq).sum()

    p0 = jnp.array([8e-4, 0.05, 0.003])
    g = jax.grad(f)(p0)
    for i, h in enumerate((1e-6, 1e-5, 1e-5)):
        e = jnp.zeros(3).at[i].set(h)
        fd = (f(p0 + e) - f(p0 - e)) / (2 * h)
        assert float(g[i]) == pytest.approx(float(fd), rel=1e-5, abs=1e-12)
    assert jnp.all(jnp.isfinite(jax.grad(f)(jnp.array([0.0, 0.05, 0.0]))))
    assert jnp.all(jnp.isfinite(jax.grad(f)(jnp.array([1e-3, 0.0, 0.0]))))  # width 0


def test_hollow_wear_vmap_vs_loop():
    depths = jnp.linspace(0.0, 1.3e-3, 7)
    f = jax.jit(jax.vmap(lambda d: hollow_wear(W, d, 0.053, 0.004).z))
    batch = f(depths)
    loop = jnp.stack([hollow_wear(W, d, 0.053, 0.004).z for d in depths])
    np.testing.assert_allclose(np.asarray(batch), np.asarray(loop), rtol=0, atol=1e-15)
    big = jax.vmap(lambda d: hollow_wear(W, d, 0.05))(jnp.linspace(0, 1e-3, 1000))
    assert big.z.shape == (1000, W.n)


def test_perturb():
    zone = (-0.02, 0.04)
    c = jnp.array([1e-4, -2e-4, 3e-4, 0.5e-4])
    p = perturb(W, c, zone)
    k = c.shape[0]
    knots = zone[0] + (zone[1] - zone[0]) * np.arange(1, k + 1) / (k + 1)
    np.testing.assert_allclose(np.asarray(perturbation(knots, c, zone)), np.asarray(c), atol=1e-15)
    dz = np.asarray(p.z - W.z)
    y = np.asarray(W.y)
    assert np.all(dz[(y <= zone[0]) | (y >= zone[1])] == 0.0)
    # zero value and zero slope at the zone ends (C1)
    d = jax.vmap(jax.grad(lambda t: perturbation(t, c, zone)[0]))
    ends = jnp.array([zone[0] + 1e-9, zone[1] - 1e-9])
    assert np.all(np.abs(np.asarray(perturbation(ends, c, zone))) < 1e-12)
    assert np.all(np.abs(np.asarray(d(ends))) < 1e-6)
    np.testing.assert_array_equal(np.asarray(perturb(W, jnp.zeros(k), zone).z), np.asarray(W.z))
    # linear in the control points, gradient = basis, vmap over control sets
    g = jax.jacobian(lambda cc: perturb(W, cc, zone)(jnp.array([0.0, 0.01])))(c)
    fd = (perturb(W, c.at[1].add(1e-6), zone)(jnp.array([0.0, 0.01])) - perturb(W, c, zone)(jnp.array([0.0, 0.01]))) / 1e-6
    np.testing.assert_allclose(np.asarray(g[:, 1]), np.asarray(fd), rtol=1e-6, atol=1e-9)
    cs = jnp.stack([c, 2 * c, -c])
    zb = jax.jit(jax.vmap(lambda cc: perturb(W, cc, zone).z))(cs)
    np.testing.assert_allclose(np.asarray(zb[1] - W.z), 2 * dz, atol=1e-15)


def test_profile_validation():
    with pytest.raises(ValueError):
        Profile(np.linspace(0, 1, 10)[::-1], np.zeros(10))
