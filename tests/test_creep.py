"""Creep-force laws: FASTSIM Kalker 1982 cases, linear limits, saturation, gradients, vmap, errors."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrail  # noqa: F401
from jaxrail.contact.creep import (Fastsim, KalkerLinear, Polach, ShenHedrickElkins,
                                   VermeulenJohnson, vermeulen_johnson_coefficients)
from jaxrail.contact.fastsim import fastsim_normalized, uniform_strips
from jaxrail.contact.kalker import creep_coefficients

N, A, B, G, NU, MU = 1.0e5, 6.0e-3, 4.0e-3, 8.0e10, 0.28, 0.3
F11, F22, F23, F33 = (float(v) for v in creep_coefficients(A, B, G, NU))

LAWS = {
    "kalker": KalkerLinear(),
    "she": ShenHedrickElkins(mu=MU),
    "polach": Polach(mu=MU),
    "vj": VermeulenJohnson(mu=MU),
    "fastsim": Fastsim(mu=MU, nx=8, ny=8),
}


def _fn(law):
    def f(c, n=N, a=A, b=B):
        out = law((c[0], c[1], c[2]), n, a, b, G, NU)
        return jnp.stack([out.Fx, out.Fy, out.Mz])
    return f


@pytest.fixture(scope="module")
def jitted():
    return {k: jax.jit(_fn(law)) for k, law in LAWS.items()}


@pytest.fixture(scope="module")
def jacobians():
    return {k: jax.jit(jax.jacfwd(_fn(law))) for k, law in LAWS.items()}


# ----------------------------------------------------------------------------- FASTSIM reference
def kalker_strips(ux, uy, fx, fy, my, tol):
    """Strip layout of Kalker's 1982 FASTSIM (split at y = ux/fx, refinement while tol < dy/2)."""
    out, s = [], 1.0
    while s > -2.0:
        if abs(ux) > abs(fx) or abs(uy) > abs(fy):
            control, dy, s, ymi = False, 2.0 / my, -1.0, -1.0
        else:
            control = True
            r = 1.0 - ux / fx * s
            dy = r / (math.floor(r * my / 2.0) + 1.0)
            ymi = ux / fx * s + dy
        nk, y = 1, (1.0 + dy / 2.0) * s
        while nk:
            y = y - dy * s
            if y * s < ymi and not control:
                nk = 0
            elif y * s < ymi:
                if tol < dy / 2.0:
                    dy = dy / 2.0
                    y = y + dy / 2.0 * s
                    out.append((y, dy))
                else:
                    out.append((y, dy))
                    nk = 0
            else:
                out.append((y, dy))
        s -= 2.0
    arr = np.array(out)
    return arr[:, 0], arr[:, 1]


# (ux, uy, fx, fy, TOL, paper Tx, paper Ty); the paper reports Tx = -Fx/(mu N), Ty = Fy/(mu N)
KALKER_1982 = [
    (0.0, -2.0, 2.0, 4.0, 3.0, 0.0, 0.1843),
    (0.0, -2.0, 2.0, 4.0, 0.09, 0.0, 0.1850),
    (1.0, -2.0, 2.0, 4.0, 0.09, 0.5720, 0.1838),
    (1.0, -2.0, 2.0, 4.0, 3.0, 0.5684, 0.1857),
    (1.0, -2.0, 2.0, 1.0, 0.09, 0.4530, 0.8299),
]


@pytest.mark.parametrize("smoothing", [0.0, 1e-3])
@pytest.mark.parametrize("case", range(5))
def test_fastsim_kalker_1982_cases(case, smoothing):
    ux, uy, fx, fy, tol, tx_ref, ty_ref = KALKER_1982[case]
    y, dy = kalker_strips(ux, uy, fx, fy, 5, tol)
    assert abs(dy.sum() - 2.0) < 1e-12
    T = fastsim_normalized(ux, uy, fx, fy, nx=5, y=y, dy=dy, smoothing=smoothing)
    # measured: <= 4.4e-5 for cases 0-3, 1.5e-3 for case 4; the paper's tolerance is 1e-2
    assert abs(-float(T.Tx) - tx_ref) < 2e-3
    assert abs(float(T.Ty) - ty_ref) < 2e-3


def test_fastsim_converges_with_grid():
    ux, uy, fx, fy = 1.0, -2.0, 2.0, 4.0
    vals = []
    for n in (5, 10, 20, 40):
        y, dy = uniform_strips(n)
        T = fastsim_normalized(ux, uy, fx, fy, nx=n, y=y, dy=dy)
        vals.append([float(T.Tx), float(T.Ty)])
    d = np.abs(np.diff(np.array(vals), axis=0)).max(axis=1)
    assert np.all(np.diff(d) < 0)  # successive changes shrink (first order in 1/n)
    assert d[-1] < 1e-2


# ----------------------------------------------------------------------------- linear limits
@pytest.mark.parametrize("name", ["kalker", "she", "polach", "fastsim"])
def test_small_creepage_equals_kalker(jitted, name):
    f = jitted[name]
    s = 1e-7
    fx = f(jnp.array([s, 0.0, 0.0]))
    fy = f(jnp.array([0.0, s, 0.0]))
    tol = 5e-3 if name == "fastsim" else 1e-4  # FASTSIM 8x8: -0.27 % quadrature error
    np.testing.assert_allclose(-fx[0] / s, F11, rtol=tol)
    np.testing.assert_allclose(-fy[1] / s, F22, rtol=tol)
    if name != "fastsim":
        fphi = f(jnp.array([0.0, 0.0, s]))
        np.testing.assert_allclose(-fphi[1] / s, F23, rtol=tol)
        np.testing.assert_allclose(-fphi[2] / s, F33, rtol=tol)
        np.testing.assert_allclose(fy[2] / s, F23, rtol=tol)


@pytest.mark.parametrize("name", ["kalker", "she", "polach", "fastsim"])
def test_jacobian_at_zero_creepage_is_kalker(jacobians, name):
    J = np.asarray(jacobians[name](jnp.zeros(3)))
    assert np.all(np.isfinite(J))
    tol = 5e-3 if name == "fastsim" else 1e-6
    np.testing.assert_allclose(J[0, 0], -F11, rtol=tol)
    np.testing.assert_allclose(J[1, 1], -F22, rtol=tol)
    np.testing.assert_allclose(J[1, 2], -F23, rtol=max(tol, 1e-6) if name != "fastsim" else 1e-2)
    if name != "fastsim":
        np.testing.assert_allclose(J[2], [0.0, F23, -F33], rtol=1e-6, atol=1e-9 * F33)


@pytest.mark.parametrize("name", ["she", "polach", "vj", "fastsim"])
def test_saturation_to_mu_n(jitted, name):
    f = jitted[name]
    for c, k in (([0.5, 0.0, 0.0], 0), ([0.0, -0.5, 0.0], 1), ([0.3, 0.3, 0.0], None)):
        out = np.asarray(f(jnp.array(c)))
        mag = np.hypot(out[0], out[1]) if k is None else abs(out[k])
        np.testing.assert_allclose(mag, MU * N, rtol=2e-6 if name != "polach" else 1e-5)


def test_cross_law_creep_curves_agree_at_ends(jitted):
    """Pure longitudinal creep: Polach, SHE, FASTSIM share the Kalker slope (1 %) and mu N."""
    for name in ("she", "polach", "fastsim"):
        f = jitted[name]
        slope = -float(f(jnp.array([1e-6, 0.0, 0.0]))[0]) / 1e-6
        assert abs(slope / F11 - 1) < 1e-2
        assert abs(-float(f(jnp.array([0.2, 0.0, 0.0]))[0]) / (MU * N) - 1) < 1e-3


def test_vermeulen_johnson_coefficients():
    for nu in (0.0, 0.25, 0.3):
        c11, c22 = vermeulen_johnson_coefficients(1.0, nu)
        np.testing.assert_allclose([c11, c22], [16 / (4 - 3 * nu), 16 / (4 - nu)], rtol=1e-13)
    # smooth across a = b
    f = jax.jit(lambda g: jnp.stack(vermeulen_johnson_coefficients(g, 0.3)))
    h = 1e-6
    left, right = (f(1.0) - f(1.0 - h)) / h, (f(1.0 + h) - f(1.0)) / h
    np.testing.assert_allclose(left, right, rtol=1e-4)
    # VJ law: initial slope G a b C11^VJ, cubic law at tau = 1/2
    c11, c22 = (float(v) for v in vermeulen_johnson_coefficients(A / B, NU))
    f = jax.jit(_fn(LAWS["vj"]))
    np.testing.assert_allclose(-f(jnp.array([1e-11, 0.0, 0.0]))[0] / 1e-11, G * A * B * c11, rtol=1e-6)
    xi = 0.5 * 3 * MU * N / (G * A * B * c11)  # tau = 0.5
    np.testing.assert_allclose(-f(jnp.array([xi, 0.0, 0.0]))[0], MU * N * (1 - 0.5**3), rtol=1e-12)
    assert float(f(jnp.array([0.0, 0.0, 1.0]))[1]) == 0.0  # no spin


def test_polach_2005_extension():
    law = Polach.dry()
    V = 30.0
    w = 0.01 * V
    mu_w = float(law.friction(w))
    np.testing.assert_allclose(mu_w, 0.55 * ((1 - 0.4) * np.exp(-0.6 * w) + 0.4), rtol=1e-14)
    out = law((0.01, 0.0, 0.0), N, A, B, G, NU, speed=V)
    e = np.pi * G * A * B * F11 / (G * A * B) * 0.01 / (4 * N * mu_w) * A * B * G / (G * A * B)
    e = np.pi * G * A * B * (F11 / (G * A * B)) * 0.01 / (4 * N * mu_w)
    F = 2 * N * mu_w / np.pi * (1.0 * e / (1 + e * e) + np.arctan(0.4 * e))
    np.testing.assert_allclose(-out.Fx, F, rtol=1e-7)
    # initial slope reduced by (kA + kS)/2
    small = Polach(mu=0.3, kA=0.8, kS=0.4)((1e-8, 0.0, 0.0), N, A, B, G, NU)
    np.testing.assert_allclose(-small.Fx / 1e-8, F11 * 0.6, rtol=1e-6)
    with pytest.raises(ValueError, match="speed"):
        law((0.01, 0.0, 0.0), N, A, B, G, NU)


def test_polach_creepage_direction_option():
    orig = Polach(mu=MU, direction="creepage")
    dflt = Polach(mu=MU)
    c = (2e-3, 2e-3, 0.0)
    o, d = orig(c, N, A, B, G, NU), dflt(c, N, A, B, G, NU)
    np.testing.assert_allclose(np.hypot(o.Fx, o.Fy), np.hypot(d.Fx, d.Fy), rtol=1e-12)  # same magnitude
    np.testing.assert_allclose(o.Fx, o.Fy, rtol=1e-12)  # along the creepage
    with pytest.raises(ValueError, match="direction"):
        Polach(direction="x")


def test_dissipation_and_wear_number():
    rng = np.random.default_rng(1)
    c_all = rng.normal(0, 3e-3, (3, 3)) * np.array([1, 1, 100])
    for law in LAWS.values():
        outs = jax.jit(lambda cc: law((cc[:, 0], cc[:, 1], cc[:, 2]), N, A, B, G, NU))(c_all)
        for j in range(3):
            c = tuple(c_all[j])
            out = jax.tree_util.tree_map(lambda v: v[j], outs)
            out = type(outs)(*out)
            np.testing.assert_allclose(out.wear_number, -(out.Fx * c[0] + out.Fy * c[1]), rtol=1e-12)
            assert float(out.dissipation) >= 0.0
            np.testing.assert_allclose(out.power(20.0), 20.0 * out.dissipation, rtol=1e-14)


# ----------------------------------------------------------------------------- gradients, vmap, dtype
@pytest.mark.parametrize("name", list(LAWS))
def test_gradients_vs_central_differences(name):
    law = LAWS[name] if name != "fastsim" else Fastsim(mu=MU, nx=5, ny=5)

    def f(x):  # creepages, load, semi-axes, mu
        out = law((x[0], x[1], x[2]), x[3], x[4], x[5], G, NU, mu=x[6])
        return jnp.stack([out.Fx, out.Fy, out.Mz])
    x0 = jnp.array([1.3e-3, -0.8e-3, 0.15, 9e4, 6.1e-3, 3.9e-3, 0.31])
    J = jax.jit(jax.jacfwd(f))(x0)
    if name == "polach":  # reverse mode agrees with forward mode
        Jr = jax.jit(jax.jacrev(f))(x0)
        np.testing.assert_allclose(J, Jr, rtol=1e-9, atol=1e-9 * float(jnp.max(jnp.abs(J))))
    fj = jax.jit(f)
    for i in range(7):
        h = 1e-5 * abs(float(x0[i]))
        e = jnp.zeros(7).at[i].set(h)
        fd = (fj(x0 + e) - fj(x0 - e)) / (2 * h)
        atol = 1e-7 * float(jnp.max(jnp.abs(fd))) + 1e-12
        np.testing.assert_allclose(J[:, i], fd, rtol=1e-5, atol=atol)


def test_gradient_wrt_law_parameters():
    def f(p):
        law = Polach(mu=p[0], kA=p[1], kS=p[2], mu_ratio=p[3], decay=p[4])
        return law((2e-3, 1e-3, 0.1), N, A, B, G, NU, speed=25.0).Fx
    p0 = jnp.array([0.45, 0.9, 0.5, 0.5, 0.4])
    g = jax.jit(jax.grad(f))(p0)
    fj = jax.jit(f)
    for i in range(5):
        h = 1e-6
        e = jnp.zeros(5).at[i].set(h)
        np.testing.assert_allclose(g[i], (fj(p0 + e) - fj(p0 - e)) / (2 * h), rtol=1e-5)


@pytest.mark.parametrize("name", ["polach", "she", "fastsim"])
def test_vmap_equals_python_loop(jitted, name):
    law = LAWS[name]
    n = 10_000 if name != "fastsim" else 2_000
    rng = np.random.default_rng(2)
    c = rng.normal(0, 2e-3, (n, 3)) * np.array([1, 1, 50])
    loads = rng.uniform(2e4, 1.2e5, n)
    batched = jax.jit(jax.vmap(lambda cc, nn: _fn(law)(cc, nn)))(c, loads)
    one = jax.jit(lambda cc, nn: _fn(law)(cc, nn))
    for i in range(0, n, 97 if name != "fastsim" else 41):
        np.testing.assert_allclose(batched[i], one(c[i], loads[i]), rtol=1e-12, atol=1e-9)
    # the broadcasting call interface gives the same numbers
    out = law((c[:50, 0], c[:50, 1], c[:50, 2]), loads[:50], A, B, G, NU)
    np.testing.assert_allclose(out.Fx, batched[:50, 0], rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("name", list(LAWS))
def test_float32(name):
    law = LAWS[name] if name != "fastsim" else Fastsim(mu=MU, nx=5, ny=5)
    c32 = tuple(jnp.float32(v) for v in (1e-3, -5e-4, 0.1))
    args = [jnp.float32(v) for v in (N, A, B, G, NU)]
    out = law(c32, *args, mu=jnp.float32(MU))
    ref = law((1e-3, -5e-4, 0.1), N, A, B, G, NU, mu=MU)
    assert out.Fx.dtype == jnp.float32
    np.testing.assert_allclose([out.Fx, out.Fy], [ref.Fx, ref.Fy], rtol=2e-4, atol=1e-3)


def test_errors_name_the_field():
    law = Polach()
    with pytest.raises(ValueError, match="normal_load"):
        law((0.0, 0.0, 0.0), -1.0, A, B)
    with pytest.raises(ValueError, match=r"\ba\b"):
        law((0.0, 0.0, 0.0), N, 0.0, B)
    with pytest.raises(ValueError, match="nu"):
        law((0.0, 0.0, 0.0), N, A, B, G, 0.7)
    with pytest.raises(ValueError, match="xi"):
        law((np.nan, 0.0, 0.0), N, A, B)
    with pytest.raises(ValueError, match="mu"):
        ShenHedrickElkins(mu=-0.1)
    with pytest.raises(ValueError, match="kA"):
        Polach(kA=1.5)
    with pytest.raises(ValueError, match="nx"):
        Fastsim(nx=0)
    with pytest.raises(TypeError, match="creepages"):
        law((0.0, 0.0), N, A, B)
    # traced lift-off: finite forces and gradients
    g = jax.jit(jax.grad(lambda n: LAWS["polach"]((1e-3, 0.0, 0.0), n, A, B, G, NU).Fx))(-50.0)
    assert np.isfinite(g)


def test_precomputed_kalker_coefficients_path():
    from jaxrail.contact.kalker import kalker_coefficients
    C = kalker_coefficients(A / B, NU)
    for name in ("kalker", "she", "polach", "fastsim"):
        law = LAWS[name]
        o1 = law((1e-3, 5e-4, 0.2), N, A, B, G, NU)
        o2 = law((1e-3, 5e-4, 0.2), N, A, B, G, NU, kalker=C)
        np.testing.assert_allclose([o2.Fx, o2.Fy, o2.Mz], [o1.Fx, o1.Fy, o1.Mz], rtol=1e-14)


@pytest.mark.parametrize("name", ["polach", "she"])
def test_blocked_evaluation_of_large_batches(name):
    """Broadcast batches >= 2 BLOCK_SIZE are evaluated block-wise (lax.map): same numbers as the
    per-contact (vmap) evaluation, padding included, and the same derivatives."""
    from jaxrail.contact.creep import BLOCK_SIZE
    law = LAWS[name]
    n = 2 * BLOCK_SIZE + 77
    rng = np.random.default_rng(5)
    c = rng.normal(0, 2e-3, (n, 3)) * np.array([1, 1, 50])
    loads = rng.uniform(2e4, 1.2e5, n)
    a = rng.uniform(3e-3, 8e-3, n)
    b = a / rng.uniform(0.05, 20.0, n)  # a/b inside and beyond Kalker's table

    def f(cc, nn, aa, bb):
        o = law((cc[..., 0], cc[..., 1], cc[..., 2]), nn, aa, bb, G, NU)
        return jnp.stack([o.Fx, o.Fy, o.Mz, o.dissipation], -1)
    blocked = jax.jit(f)(c, loads, a, b)
    single = jax.jit(jax.vmap(f))(c, loads, a, b)
    np.testing.assert_allclose(blocked, single, rtol=1e-12, atol=1e-9)
    # derivative w.r.t. a per-contact input through the blocked path
    gb = jax.jit(jax.grad(lambda nn: jnp.sum(f(c, nn, a, b)[:, 1])))(loads)
    gs = jax.jit(jax.vmap(jax.grad(lambda cc, nn, aa, bb: f(cc, nn, aa, bb)[1], argnums=1)))(c, loads, a, b)
    np.testing.assert_allclose(gb, gs, rtol=1e-10, atol=1e-12)
