"""jaxrail.metrics.comfort: Sperling single-tone closed form and multi-tone rule, the §6.1
weighting table, EN 12299 Cc / N_MV on tones, [Bogie-GSA]'s norm, vmap, jit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrail  # noqa: F401
from jaxrail.metrics import comfort as C
from jaxrail.metrics.filters import weighting

DT = 1 / 400.0
T = 20.0
N = int(T / DT)
t = np.arange(N) * DT


def tone(a, f, phase=0.3):
    return a * np.sin(2 * np.pi * f * t + phase)


def closed(a, f, direction):
    """W = 3.57 (A^3 F(f) / f)^(1/10), F from REFERENCES.md §6.1 typed independently."""
    if direction == "vertical":
        F = 0.325 * f * f if f < 5.9 else (400 / f ** 2 if f <= 20 else 1.0)
    else:
        F = 0.8 * f * f if f < 5.4 else (650 / f ** 2 if f <= 26 else 1.0)
    return 3.57 * (a ** 3 * F / f) ** 0.1


# REFERENCES.md §6.1 "Weighting values (derived/checked)": f, B_vert, B_lat, B_RQ, F_v, F_l
TABLE = [(0.5, 0.3366, 0.4207, 0.7048, 0.0813, 0.200), (1, 0.4891, 0.6114, 0.4797, 0.325, 0.800),
         (2, 0.6101, 0.7626, 0.4706, 1.300, 3.200), (4, 0.7728, 0.9660, 0.4393, 5.200, 12.80),
         (5.4, 0.8120, 1.0150, 0.3974, 9.477, 22.29), (5.9, 0.7969, 0.9961, 0.3822, 11.49, 18.67),
         (8, 0.6393, 0.7992, 0.3228, 6.250, 10.16), (10, 0.4930, 0.6162, 0.2763, 4.000, 6.500),
         (20, 0.2140, 0.2674, 0.1473, 1.000, 1.625), (30, 0.1375, 0.1718, 0.0930, 1.000, 1.000)]


@pytest.mark.parametrize("row", TABLE)
def test_weighting_table(row):
    f, bv, bl, brq, fv, fl = row
    np.testing.assert_allclose(float(C.sperling_weighting(f, "vertical")), bv, atol=6e-5)
    np.testing.assert_allclose(float(C.sperling_weighting(f, "lateral")), bl, atol=6e-5)
    np.testing.assert_allclose(float(C.sperling_weighting(f, "ride_quality")), brq, atol=6e-5)
    np.testing.assert_allclose(float(C.sperling_correction(f, "vertical")), fv, rtol=7e-4)  # 4 digits
    np.testing.assert_allclose(float(C.sperling_correction(f, "lateral")), fl, rtol=7e-4)


@pytest.mark.parametrize("direction", ["lateral", "vertical"])
@pytest.mark.parametrize("f", [0.5, 1.1, 2.0, 5.4, 5.9, 8.0, 20.0, 26.0, 33.0])
def test_single_tone_closed_form(direction, f):
    for a in (0.05, 0.4, 2.0):
        x = tone(a, f) + 0.7  # the mean is removed
        np.testing.assert_allclose(float(C.sperling(x, DT, direction)), closed(a, f, direction), rtol=1e-12)
        # spectral form: Wz = (B(f) * 100 a)^0.3 for a sine of amplitude a (cm/s^2)
        wz = (float(C.sperling_weighting(f, direction)) * 100 * a) ** 0.3
        np.testing.assert_allclose(float(C.sperling(x, DT, direction, method="spectral")), wz, rtol=1e-12)


def test_multi_tone_rule():
    parts = [(0.2, 1.1, "lateral"), (0.3, 4.0, "lateral"), (0.5, 9.5, "lateral")]
    x = sum(tone(a, f, ph) for (a, f, _), ph in zip(parts, (0.1, 1.0, 2.0)))
    w_i = np.array([closed(a, f, d) for a, f, d in parts])
    np.testing.assert_allclose(float(C.sperling(x, DT, "lateral")), np.sum(w_i ** 10) ** 0.1, rtol=1e-12)
    b = np.array([float(C.sperling_weighting(f, "lateral")) * 100 * a for a, f, _ in parts])
    np.testing.assert_allclose(float(C.sperling(x, DT, "lateral", method="spectral")), np.sum(b ** 2) ** 0.15,
                               rtol=1e-12)
    # a line outside f_range is ignored
    y = x + tone(1.0, 45.0)
    np.testing.assert_allclose(float(C.sperling(y, DT, "lateral")), np.sum(w_i ** 10) ** 0.1, rtol=1e-12)
    assert float(C.sperling(np.zeros(N), DT, "vertical")) == 0.0


def test_windows():
    amps = np.array([0.1, 0.3, 0.2, 0.5])
    x = np.concatenate([a * np.sin(2 * np.pi * 2.0 * t[:2000]) for a in amps])
    w = np.asarray(C.sperling(x, DT, "vertical", window=5.0))
    np.testing.assert_allclose(w, [closed(a, 2.0, "vertical") for a in amps], rtol=1e-12)
    w2 = np.asarray(C.sperling(x, DT, "vertical", window=5.0, step=2.5))
    assert w2.shape == (7,)
    np.testing.assert_allclose(w2[::2], w, rtol=1e-12)


def test_continuous_comfort_and_nmv():
    ay, az, ax = tone(0.3, 1.2), tone(0.4, 4.0) + tone(0.2, 9.0), tone(0.1, 0.8)
    cc_y = np.asarray(C.continuous_comfort(ay, DT, "y"))
    gy = abs(complex(weighting("Wd", 1.2)))
    np.testing.assert_allclose(cc_y, np.full(4, 0.3 * gy / np.sqrt(2)), rtol=1e-10)  # 6 periods per window
    gz = np.sqrt((0.4 * abs(complex(weighting("Wb", 4.0)))) ** 2 + (0.2 * abs(complex(weighting("Wb", 9.0)))) ** 2)
    np.testing.assert_allclose(np.asarray(C.continuous_comfort(az, DT, "z")), gz / np.sqrt(2), rtol=1e-10)
    gx = abs(complex(weighting("Wd", 0.8)))
    expected = 6 * np.sqrt((0.1 * gx) ** 2 + (0.3 * gy) ** 2 + gz ** 2) / np.sqrt(2)
    np.testing.assert_allclose(float(C.nmv(ax, ay, az, DT)), expected, rtol=1e-10)
    no_x = 6 * np.sqrt((0.3 * gy) ** 2 + gz ** 2) / np.sqrt(2)
    np.testing.assert_allclose(float(C.nmv(None, ay, az, DT)), no_x, rtol=1e-10)
    # ENV 12299 variant of Wb, and the causal digital weighting (close to the analog one in band)
    genv = np.sqrt((0.4 * abs(complex(weighting("Wb_env", 4.0)))) ** 2
                   + (0.2 * abs(complex(weighting("Wb_env", 9.0)))) ** 2)
    env = 6 * np.sqrt((0.3 * gy) ** 2 + genv ** 2) / np.sqrt(2)
    np.testing.assert_allclose(float(C.nmv(None, ay, az, DT, z_weighting="Wb_env")), env, rtol=1e-10)
    assert abs(float(C.nmv(None, ay, az, DT, method="iir")) / no_x - 1) < 0.02
    # percentile over the windows: the 95th of 4 values
    steps = np.concatenate([a * np.sin(2 * np.pi * 2.0 * t[:2000]) for a in (0.1, 0.2, 0.3, 0.4)])
    cc = np.asarray(C.continuous_comfort(steps, DT, "y"))
    np.testing.assert_allclose(float(C.nmv(None, steps, np.zeros(N), DT)), 6 * np.percentile(cc, 95), rtol=1e-12)


def test_comfort_norm():
    np.testing.assert_allclose(float(C.comfort_norm(1.0, 2.0, 2.0)), 3.0)


def test_errors():
    with pytest.raises(ValueError, match="direction"):
        C.sperling(np.zeros(100), DT, "longitudinal")
    with pytest.raises(ValueError, match="method"):
        C.sperling(np.zeros(100), DT, "lateral", method="iso")
    with pytest.raises(ValueError, match="1-D"):
        C.sperling(np.zeros((2, 100)), DT, "lateral")
    with pytest.raises(ValueError, match="direction"):
        C.continuous_comfort(np.zeros(4000), DT, "lateral")


def test_vmap_1000_jit_grad():
    rng = np.random.default_rng(3)
    n = 2000
    xs = jnp.asarray(rng.normal(0, 0.3, (1000, n)))

    def one(x):
        return jnp.stack([C.sperling(x, DT, "lateral"), C.sperling(x, DT, "vertical", method="spectral"),
                          jnp.max(C.sperling(x, DT, "lateral", window=1.0)), C.nmv(None, x, x[::-1], DT, window=1.0)])

    batched = np.asarray(jax.jit(jax.vmap(one))(xs))
    single = jax.jit(one)
    loop = np.stack([np.asarray(single(x)) for x in xs])
    np.testing.assert_allclose(batched, loop, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(one(xs[0])), loop[0], rtol=1e-12)
    # differentiable in the signal (an optimiser's W_low): gradient vs central difference
    x0 = np.asarray(xs[0])
    g = np.asarray(jax.jit(jax.grad(lambda x: C.sperling(x, DT, "lateral")))(xs[0]))
    e = np.zeros(n)
    e[123] = 1e-6
    fd = (float(single(x0 + e)[0]) - float(single(x0 - e)[0])) / 2e-6
    np.testing.assert_allclose(g[123], fd, rtol=1e-5)
