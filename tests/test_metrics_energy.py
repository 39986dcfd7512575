"""jaxrail.metrics.energy: DELR ([Loco-hunting] eq. 6) and dissipated power/energy integrals."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrail  # noqa: F401
from jaxrail.contact.creep import KalkerLinear
from jaxrail.metrics import energy as E

DT = 1 / 400.0


def test_delr_linear_coast_down():
    n = 8001
    t = np.arange(n) * DT
    v = 90.0 - 0.05 * t  # 20 s coasting
    expected = (v[-1] ** 2 - 90.0 ** 2) / (2 * 20.0)
    np.testing.assert_allclose(float(E.delr(v, DT)), expected, rtol=1e-13)
    np.testing.assert_allclose(float(E.delr_from_speeds(90.0, v[-1], 20.0)), expected, rtol=1e-13)
    assert float(E.delr(v, DT)) < 0  # as written in the paper: negative when the vehicle loses speed
    # predetermined v0 and a final-speed average that removes a ripple
    ripple = v + 0.02 * np.sin(2 * np.pi * 5.0 * t)
    avg = float(E.delr(ripple, DT, v0=90.0, final_window=1.0))
    np.testing.assert_allclose(avg, (np.mean(ripple[-401:]) ** 2 - 90.0 ** 2) / 40.0, rtol=1e-13)
    with pytest.raises(ValueError, match=">= 2 samples"):
        E.delr(np.ones(1), DT)


def test_power_and_energy():
    n = 4001
    t = np.arange(n) * DT
    c, amp, f = 2e4, 0.01, 2.0
    vel = amp * 2 * np.pi * f * np.cos(2 * np.pi * f * t)  # 10 s: 20 whole periods (the end sample repeats)
    p = E.damper_power(c * vel, vel)
    np.testing.assert_allclose(float(E.mean_power(p, DT)), c * (amp * 2 * np.pi * f) ** 2 / 2, rtol=1e-6)
    np.testing.assert_allclose(float(E.dissipated_energy(np.ones(n), DT)), 10.0, rtol=1e-14)
    np.testing.assert_allclose(float(E.dissipated_energy(t, DT)), 50.0, rtol=1e-13)  # trapezoid exact on lines
    law = KalkerLinear()
    out = law((jnp.asarray(1e-3), jnp.asarray(-5e-4), jnp.asarray(0.2)), 8e4, 6e-3, 4e-3, 8e10, 0.28)
    pc = E.contact_power(out.Fx, out.Fy, out.Mz, 1e-3, -5e-4, 0.2, 50.0)
    np.testing.assert_allclose(float(pc), float(out.power(50.0)), rtol=1e-12)
    assert float(pc) > 0
    batched = jax.vmap(lambda q: E.mean_power(q, DT))(jnp.stack([jnp.asarray(p)] * 3))
    np.testing.assert_allclose(np.asarray(batched), float(E.mean_power(p, DT)), rtol=1e-14)
