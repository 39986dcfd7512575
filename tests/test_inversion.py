"""Worn-tread inversion (`jaxrail.contact.inversion`, issue 2 item 4).

[Loco-hunting] requirement: RMS conicity error < 0.005 for targets of each of the six
classes at C3 = 0.4, from S1002 on UIC60 1:40.  The full six-class run takes
about 2-3 minutes on the 2-core machine (measured RMS 0.0007-0.0023, see
docs/conicity.md); here one class (HL, high below 3 mm and falling above it,
the shape that the older LM-from-hollow-wear method could not reach) is run
end to end.
"""

import jaxrail  # noqa: F401  (float64)
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrail.contact import equivalent_conicity, geometry, perturb, s1002, uic60
from jaxrail.contact.inversion import CONICITY_CLASS_AMPLITUDES, conicity_class_targets, construct_tread, invert_tread

AMPS = jnp.asarray(CONICITY_CLASS_AMPLITUDES)


@pytest.fixture(scope="module")
def result():
    target = conicity_class_targets()["HL"]
    return target, invert_tread(target, max_iter=4)


def test_targets_have_c3_and_class_offsets():
    t = conicity_class_targets(c3=0.4)
    assert set(t) == {"HH", "HL", "MH", "ML", "LH", "LL"}
    for name, lam in t.items():
        assert lam.shape == (5,)
        assert lam[2] == pytest.approx(0.4)
        below = lam[:2].mean() / 0.4
        above = lam[3:].mean() / 0.4
        assert (below > 1.05) if name[0] == "H" else (below < 0.95) if name[0] == "L" else below == pytest.approx(1)
        assert (above > 1.0) if name[1] == "H" else (above < 1.0)


def test_hl_target_reached(result):
    target, res = result
    # measured 0.0014 (n = 121 table; 0.0029 for the same profile on a 401-node table over
    # +-10 mm); [Loco-hunting]'s requirement is 0.005
    assert float(res.rms) < 0.003
    assert bool(res.converged)
    np.testing.assert_allclose(np.asarray(res.conicity), target, rtol=0, atol=0.006)
    # the direct construction alone (no optimiser) lands close: measured 0.0046
    assert float(res.start_rms) < 0.008


def test_result_is_self_consistent(result):
    target, res = result
    # the profile is perturb(start, control_points, zone) of the reported start
    again = perturb(res.start, res.control_points, zone=res.zone)
    np.testing.assert_allclose(np.asarray(res.profile.z), np.asarray(again.z), rtol=0, atol=1e-15)
    # flange and field side of S1002 are kept: unchanged outboard of the tape contact, and the
    # flange only shifted vertically (constant offset flange-ward of -42 mm)
    dz = np.asarray(res.profile.z) - np.asarray(s1002().z)
    y = np.asarray(res.profile.y)
    assert np.max(np.abs(dz[y > 0.006])) == 0.0
    assert np.ptp(dz[y < -0.045]) < 1e-12
    # a fresh, unbatched evaluation reproduces the reported conicity and RMS
    table = geometry(res.profile, uic60(), **res.geometry_kwargs)
    lam = np.asarray(equivalent_conicity(table, AMPS))
    # batched vs unbatched float64 reduction order: differences ~5e-9
    np.testing.assert_allclose(lam, np.asarray(res.conicity), rtol=0, atol=1e-6)
    rms = np.sqrt(np.mean((lam - target) ** 2))
    assert rms == pytest.approx(float(res.rms), abs=1e-6)


def test_never_worse_than_start(result):
    _, res = result
    h = np.asarray(res.history)
    assert h[0] == pytest.approx(float(res.start_rms))
    assert np.all(np.diff(h) <= 0)
    assert float(res.rms) <= float(res.start_rms) + 1e-12


def test_input_validation():
    with pytest.raises(ValueError, match="amplitudes"):
        invert_tread(np.zeros(4))
    with pytest.raises(ValueError, match="wheel"):
        invert_tread(np.zeros(5), start=uic60())
    with pytest.raises(ValueError, match="jacobian"):
        invert_tread(np.zeros(5), jacobian="bad")
    with pytest.raises(ValueError, match="odd"):
        construct_tread(np.zeros(5), geometry_kwargs={"n": 120})
