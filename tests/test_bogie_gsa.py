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


def test_run_in_rejects_bad_values():
    import jaxrail as jr
    from jaxrail.contact import ContactTable
    from jaxrail.design.bogie_gsa import BogieGSAStudy

    model = jr.VehicleModel(gsa_vehicle(), ContactTable.from_conicity(0.2, r0=0.43))
    space, _ = lognormal_space(model)
    with pytest.raises(ValueError, match="run_in"):
        BogieGSAStudy(model, space, run_in="warm")
    with pytest.raises(ValueError, match="settle_warm"):
        BogieGSAStudy(model, space, scenarios=("OS5",), run_in="nominal", settle_warm=5.0)   # OS5 window at 1.77 s


@pytest.mark.slow
def test_warm_start_matches_full_run_in():                # ~150 s: three compilations of the 52-state car
    """``run_in="nominal"`` (warm start from the nominal's state, shifted track) against
    ``run_in="full"`` (every design from the start of the track) on OS4 (R3200 m, 263 km/h:
    the curve's entry transition and the irregularity are both shifted), 1 s windows.

    The nominal must reproduce the full run to round-off (the same track at the same absolute
    positions, the same state).  Two designs at the QUICK M-DRM's ±σ nodes start from the
    nominal's state 1 s before the window (settle_warm): the yaw damper c_sx at −σ and the
    primary lateral stiffness k_py at +σ.  Measured here: wear 0.9 / 1.5 %, Tγ 1.0 / 2.2 %,
    Sperling 0.2 / 0.1 %, N_MV 0.2 / 0.4 %, ΔQ/Q 0.2 / 0.4 %, (ΣY)2m and (Y/Q)2m 163 / 0.3 %
    and 145 / 0.2 %.  The tolerances are the largest differences measured over the QUICK
    M-DRM's 130 off-centre (design, scenario) pairs, rounded up (docs/design.md, "Warm start":
    5.6, 5.3, 3.3, 7.8 and 4.6 %); the two peak statistics of the 2 m means are checked on the
    k_py design only (10 %; their 90th percentiles there are 1.3 and 2.2 %): on OS4 c_sx −σ is one
    of the pairs whose peaks move by more than that, as the full run's own move when its saves
    shift by a millisecond (docs/design.md).
    """
    import jaxrail as jr
    from jaxrail.design.bogie_gsa import INDICES, BogieGSAStudy

    p = gsa_vehicle()
    model = jr.VehicleModel(p, jr.vehicles.default_contact(p))
    space, cut = lognormal_space(model)
    u = np.repeat(cut[None], 3, axis=0)                                  # the M-DRM's ±1σ nodes (QUICK)
    u[1, space.names.index("c_sx")] -= 1.0 / 6.0
    u[2, space.names.index("k_py")] += 1.0 / 6.0
    out = {}
    for run_in in ("nominal", "full"):
        study = BogieGSAStudy(model, space, scenarios=("OS4",), t_body=1.0, run_in=run_in)
        out[run_in] = study(jnp.asarray(u))
        assert np.all(study.last_status == 0)
    assert study.settle_warm == 1.0 and study.t_eval[0] == pytest.approx(1.97)
    rel = np.abs(out["nominal"] - out["full"]) / np.abs(out["full"])       # (3 designs, 1 scenario, 7)
    print("relative warm - full:", np.round(rel[:, 0], 6).tolist())
    assert np.all(rel[0] < 1e-6)
    tol = {"wear": 0.06, "T_gamma": 0.06, "sperling_y": 0.04, "nmv": 0.08, "dQ/Q": 0.05}
    for name, t in tol.items():
        k = INDICES.index(name)
        assert np.all(rel[1:, 0, k] < t), (name, rel[1:, 0, k])
    for name in ("sum_Y", "Y/Q"):
        assert rel[2, 0, INDICES.index(name)] < 0.10, (name, rel[2, 0])
