"""jaxrail.metrics.wear: the hollow wear index on a hand-computed series, the smooth variant's
convergence and gradient, the energy wear index, the wear number; vmap over 1000 series."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrail  # noqa: F401
from jaxrail.contact.creep import KalkerLinear
from jaxrail.metrics import wear as W

MM = 1e-3


def hand_series():
    """Three 0.5 mm windows (centres 0.25, 0.75, 1.25 mm) plus 3 + 3 far outliers; N = 1801.

    0.15 %: position 0.0015 * 1800 = 2.7 -> y_min = -30 + 0.7 (0.25 + 30) = -8.825 mm;
    99.85 %: position 1797.3 -> y_max = 1.25 + 0.3 (30 - 1.25) = 9.875 mm; bandwidth 18.7 mm.
    Kept: 800 + 600 + 395 = 1795 samples; wear numbers 10, 40, 30 N; so
    WWN = (8000, 24000, 11850) / 1795 N and HWI = (24000 / 1795) / 0.0187 m.
    """
    y = np.concatenate([np.full(800, 0.25), np.full(600, 0.75), np.full(395, 1.25), [-30.0] * 3, [30.0] * 3]) * MM
    t = np.concatenate([np.full(800, 10.0), np.full(600, 40.0), np.full(395, 30.0), [1000.0] * 6])
    perm = np.random.default_rng(0).permutation(y.size)
    return y[perm], t[perm]


def test_hwi_hand_computed():
    y, t = hand_series()
    r = W.hollow_wear_index(y, t)
    np.testing.assert_allclose(float(r.y_min), -8.825 * MM, rtol=1e-12)
    np.testing.assert_allclose(float(r.y_max), 9.875 * MM, rtol=1e-12)
    np.testing.assert_allclose(float(r.bandwidth), 18.7 * MM, rtol=1e-12)
    k = np.array([80, 81, 82])  # windows [0, 0.5), [0.5, 1), [1, 1.5) mm on the -40 mm based grid
    np.testing.assert_allclose(np.asarray(r.wwn)[k], np.array([8000.0, 24000.0, 11850.0]) / 1795, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(r.probability)[k], np.array([800, 600, 395]) / 1795, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(r.mean_wear)[k], [10.0, 40.0, 30.0], rtol=1e-12)
    assert np.sum(np.asarray(r.wwn)) == pytest.approx(np.sum(np.asarray(r.wwn)[k]), rel=1e-14)
    np.testing.assert_allclose(float(r.value), 24000 / 1795 / 0.0187, rtol=1e-12)
    np.testing.assert_allclose(float(np.sum(r.probability)), 1.0, rtol=1e-12)
    assert r.edges.shape == (161,) and abs(float(r.edges[80])) < 1e-15


def test_hwi_smooth_converges_to_exact():
    y, t = hand_series()
    exact = float(W.hollow_wear_index(y, t).value)
    errs = [abs(float(W.hollow_wear_index_smooth(y, t, width=w * MM, softmax_rel=s).value) / exact - 1)
            for w, s in ((0.05, 1e-2), (0.02, 1e-3), (0.005, 1e-4), (0.001, 0.0))]
    assert errs[0] > errs[1] > errs[2] and errs[2] < 1e-9 and errs[3] < 1e-12
    # random positions (windows cut through the data): still converges
    rng = np.random.default_rng(1)
    yr = rng.normal(0.0, 2.0, 4000) * MM
    tr = 50 + 20 * np.abs(rng.normal(size=4000))
    ex = float(W.hollow_wear_index(yr, tr).value)
    e = [abs(float(W.hollow_wear_index_smooth(yr, tr, width=w * MM, softmax_rel=1e-4).value) / ex - 1)
         for w in (0.05, 1e-3, 1e-5)]
    assert e[0] > e[2] and e[2] < 1e-3


def test_hwi_smooth_gradient_vs_fd():
    rng = np.random.default_rng(2)
    n = 3000
    y0 = jnp.asarray(rng.normal(0.0, 1.5, n) * MM)
    u = jnp.asarray(rng.normal(0.0, 1.0, n) * MM)
    t0 = jnp.asarray(40 + 10 * rng.random(n))
    v = jnp.asarray(rng.normal(size=n))

    @jax.jit
    def hwi(theta):
        return W.hollow_wear_index_smooth(y0 + theta * u, t0 * (1 + 0.2 * theta * v), width=0.1 * MM).value

    g = float(jax.grad(hwi)(0.3))
    h = 1e-6
    fd = (float(hwi(0.3 + h)) - float(hwi(0.3 - h))) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-5)
    assert abs(g) > 0
    # exact variant: dHWI/dT_i = 1/(N bandwidth) for the samples in the winning window, else 0
    y, t = hand_series()
    gt = np.asarray(jax.grad(lambda tt: W.hollow_wear_index(y, tt).value)(jnp.asarray(t)))
    expected = np.where(np.isclose(y, 0.75 * MM), 1 / (1795 * 0.0187), 0.0)
    np.testing.assert_allclose(gt, expected, rtol=1e-12, atol=1e-15)


def test_hwi_errors():
    with pytest.raises(ValueError, match="equal length"):
        W.hollow_wear_index(np.zeros(10), np.zeros(9))
    with pytest.raises(ValueError, match="increasing"):
        W.hollow_wear_index(np.zeros(10), np.zeros(10), y_range=(0.01, -0.01))
    with pytest.raises(ValueError, match="width"):
        W.hollow_wear_index_smooth(np.zeros(10), np.zeros(10), width=0.0)


def test_wear_number_and_energy_index():
    law = KalkerLinear()
    xi, eta, phi = jnp.asarray([1e-3, -2e-3]), jnp.asarray([5e-4, 1e-3]), jnp.asarray([0.0, 0.1])
    out = law((xi, eta, phi), 8e4, 6e-3, 4e-3, 8e10, 0.28)
    np.testing.assert_allclose(np.asarray(W.wear_number(out.Fx, out.Fy, xi, eta)), np.asarray(out.wear_number),
                               rtol=1e-12)
    dt = 1e-3
    n = 2001
    tt = np.arange(n) * dt
    ones = np.ones(n)
    np.testing.assert_allclose(float(W.energy_wear_index(100 * ones, 0 * ones, 0 * ones, 0.01 * ones, ones, ones,
                                                         dt)), 1.0, rtol=1e-14)
    fx, xi_s = 2e3 * np.sin(2 * np.pi * tt), 1e-3 * np.ones(n)
    fy, eta_s, mz, phi_s = 1e3 * np.ones(n), 2e-3 * np.cos(3 * tt), 20.0 * np.ones(n), 0.05 * np.sin(tt)
    p = np.abs(fx * xi_s) + np.abs(fy * eta_s) + np.abs(mz * phi_s)
    ref = np.sqrt(np.trapezoid(p ** 2, dx=dt) / (tt[-1] - tt[0]))
    np.testing.assert_allclose(float(W.energy_wear_index(fx, fy, mz, xi_s, eta_s, phi_s, dt)), ref, rtol=1e-13)
    np.testing.assert_allclose(float(W.energy_wear_index(fx, fy, mz, xi_s, eta_s, phi_s, dt, speed=50.0)), 50 * ref,
                               rtol=1e-13)
    smooth = float(W.energy_wear_index(fx, fy, mz, xi_s, eta_s, phi_s, dt, eps=1e-6))
    assert abs(smooth / ref - 1) < 1e-5
    g = jax.grad(lambda a: W.energy_wear_index(a, fy, mz, xi_s, eta_s, phi_s, dt, eps=1e-3))(jnp.asarray(fx))
    assert np.all(np.isfinite(np.asarray(g)))


def test_vmap_1000_equals_loop():
    rng = np.random.default_rng(4)
    ys = jnp.asarray(rng.normal(0.0, 2.0, (1000, 400)) * MM)
    ts = jnp.asarray(30 + 20 * rng.random((1000, 400)))

    def one(y, t):
        return jnp.stack([W.hollow_wear_index(y, t).value, W.hollow_wear_index_smooth(y, t).value,
                          W.energy_wear_index(t, t, t, y, y, y, 0.01)])

    batched = np.asarray(jax.jit(jax.vmap(one))(ys, ts))
    single = jax.jit(one)
    loop = np.stack([np.asarray(single(y, t)) for y, t in zip(ys, ts)])
    np.testing.assert_allclose(batched, loop, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(one(ys[0], ts[0])), loop[0], rtol=1e-12)
