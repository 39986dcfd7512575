"""[Bogie-GSA] study setup (jaxrail.design.bogie_gsa): lognormal inputs against their closed
forms, and the scaling of the parameter groups.  The simulations themselves run in
notebooks/11_global_sensitivity.ipynb."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from jaxrail.design.bogie_gsa import SYMMETRIC_PARAMETERS, lognormal_bounds, lognormal_space, gsa_vehicle


@pytest.mark.parametrize("mean,cov", [(14.68e6, 0.5), (6.47e6, 0.3), (2.0e6, 0.08)])
def test_lognormal_bounds_moments(mean, cov):
    sigma = 1.0 / 6.0
    lo, hi, u_mean = lognormal_bounds(mean, cov, sigma)
    # E[θ] and Var[θ] over u ~ N(1/2, σ²) by a 40-point Gauss–Hermite rule
    x, w = np.polynomial.hermite_e.hermegauss(40)
    w = w / math.sqrt(2 * math.pi)
    theta = lo * (hi / lo) ** (0.5 + sigma * x)
    m = np.sum(w * theta)
    sd = math.sqrt(np.sum(w * theta ** 2) - m ** 2)
    assert m == pytest.approx(mean, rel=1e-12)
    assert sd / m == pytest.approx(cov, rel=1e-10)
    # the mean sits at u_mean; the median at u = 1/2 is mean / sqrt(1 + cov²)
    assert lo * (hi / lo) ** u_mean == pytest.approx(mean, rel=1e-12)
    assert math.sqrt(lo * hi) == pytest.approx(mean / math.sqrt(1 + cov * cov), rel=1e-12)


def test_lognormal_bounds_rejects_nonpositive():
    with pytest.raises(ValueError, match="mean, cov and sigma"):
        lognormal_bounds(0.0, 0.5)


def test_space_and_group_scaling():
    import jaxrail as jr
    from jaxrail.contact import ContactTable
    from jaxrail.design.bogie_gsa import BogieGSAStudy

    p = gsa_vehicle()
    model = jr.VehicleModel(p, ContactTable.from_conicity(0.2, r0=0.43))
    space, cut = lognormal_space(model)
    assert space.names == tuple(q.name for q in SYMMETRIC_PARAMETERS if q.leaves is not None)
    assert len(space.names) == 13 and "k_TR" not in space.names
    theta_cut = np.asarray(space.values(jnp.asarray(cut)))
    np.testing.assert_allclose(theta_cut[:3], [14.68e6, 15e3, 6.47e6], rtol=1e-12)
    np.testing.assert_allclose(theta_cut[7], 4.9e6, rtol=1e-12)          # yaw damper
    study = BogieGSAStudy.__new__(BogieGSAStudy)                       # the scaling alone, no tracks
    study.groups = [q.leaves for q in SYMMETRIC_PARAMETERS if q.leaves is not None]
    study.nominal = theta_cut
    m2 = study.apply(model, 2.0 * theta_cut)
    yd = m2.params.yaw_damper.damper
    assert float(yd.damping) == pytest.approx(9.8e6) and float(yd.unloaded_damping) == pytest.approx(0.02e6)
    vd = m2.params.primary.vertical_damper
    assert float(vd.damping) == pytest.approx(26e3) and float(vd.unloaded_damping) == pytest.approx(13e3)
    assert float(m2.params.secondary.antiroll_stiffness) == pytest.approx(4e6)
    assert float(m2.params.primary.kz) == pytest.approx(2 * 1.176e6)
