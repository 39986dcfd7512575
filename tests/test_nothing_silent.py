"""Issue 23 "Nothing silent": every probe where a fault used to become a plausible,
passing answer.  Each test asserts the new error text, status or NaN verdict."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrail.metrics.comfort import continuous_comfort, nmv, sperling
from jaxrail.metrics.safety import (a_high, derailment_coefficient, en14363_stability, gbt5599_stability,
                                    six_peak_criterion, track_shift_force, wheel_unloading,
                                    wheelset_lateral_force)

DT = 0.01


def _sine(amp=12.0, f=3.0, n=1000, nan_at=None):
    x = amp * np.sin(2 * np.pi * f * DT * np.arange(n))
    if nan_at is not None:
        x[nan_at] = np.nan
    return jnp.asarray(x)


# ----------------------------------------------------------------------------- (1) indices
def test_sperling_nan_sample_is_nan_not_zero():
    good = sperling(_sine(1.0), DT, "lateral")
    assert np.isfinite(good) and good > 0
    assert np.isnan(sperling(_sine(1.0, nan_at=500), DT, "lateral"))
    assert np.isnan(sperling(_sine(1.0, nan_at=500), DT, "lateral", method="spectral"))
    w = sperling(_sine(1.0, n=1500, nan_at=700), DT, "lateral", window=5.0)
    assert np.isfinite(w[0]) and np.isnan(w[1]) and np.isfinite(w[2])


def test_a_high_nan_sample_is_nan():
    assert float(a_high(_sine(12.0), DT)) > 10.0
    assert np.isnan(a_high(_sine(12.0, nan_at=500), DT))
    assert np.isnan(a_high(_sine(12.0, nan_at=500), DT, prefiltered=True))


def test_derailment_quotient_nan_fails():
    n = 2000
    Y = jnp.full(n, 50e3 * 1.27)
    Q = jnp.full(n, 50e3)
    ok = derailment_coefficient(Y, Q, DT, speed=20.0)
    assert not bool(ok.passed) and abs(float(ok.value) - 1.27) < 1e-6
    bad = derailment_coefficient(Y.at[1000].set(jnp.nan), Q, DT, speed=20.0)
    assert np.isnan(bad.value) and not bool(bad.passed)
    bad = derailment_coefficient(Y, Q.at[3].set(jnp.inf), DT, speed=20.0)
    assert np.isnan(bad.value) and not bool(bad.passed)


def test_gbt5599_nan_fails_under_vmap():
    accs = jnp.stack([_sine(1.0), _sine(1.0, nan_at=400)])
    for series in (True, False):
        res = jax.vmap(lambda a: gbt5599_stability(a, DT, series=series))(accs)
        assert bool(res.passed[0]) and np.isfinite(res.value[0])
        assert not bool(res.passed[1]) and np.isnan(res.value[1])
    res = jax.vmap(lambda a: six_peak_criterion(a))(accs)
    assert not bool(res.passed[1]) and np.isnan(res.value[1])


def test_other_criteria_nan_fail():
    n = 4000
    x = _sine(1e3, n=n, nan_at=2000)
    r = en14363_stability(x, DT, speed=20.0, f0=3.0, static_wheel_load=60e3)
    assert np.isnan(r.value) and not bool(r.passed)
    r = track_shift_force(x, DT, speed=20.0, static_wheel_load=60e3)
    assert np.isnan(r.value) and not bool(r.passed)
    r = wheel_unloading(60e3 + x, DT)
    assert np.isnan(r.value) and not bool(r.passed)
    r = wheelset_lateral_force(x, DT, axle_load=120e3)
    assert np.isnan(r.value) and not bool(r.passed)
    cc = continuous_comfort(_sine(0.5, n=1000, nan_at=10), DT, "y")
    assert np.all(np.isnan(cc))
    a = _sine(0.5, n=1000)
    assert np.isfinite(nmv(None, a, a, DT))
    assert np.isnan(nmv(None, a.at[5].set(jnp.nan), a, DT))


@pytest.mark.parametrize("fn", [
    lambda x, dt: sperling(x, dt, "lateral"),
    lambda x, dt: a_high(x, dt),
    lambda x, dt: gbt5599_stability(x, dt),
    lambda x, dt: continuous_comfort(x, dt, "y", window=0.01),
    lambda x, dt: wheel_unloading(x, dt),
    lambda x, dt: wheelset_lateral_force(x, dt, axle_load=1e5),
    lambda x, dt: derailment_coefficient(x, x, dt, speed=20.0),
    lambda x, dt: track_shift_force(x, dt, speed=20.0, static_wheel_load=6e4),
])
def test_empty_signal_and_bad_dt_raise(fn):
    with pytest.raises(ValueError, match="is empty; it needs at least 2 samples"):
        fn(jnp.zeros(0), DT)
    with pytest.raises(ValueError, match="has 1 sample"):
        fn(jnp.zeros(1), DT)
    for dt in (0.0, -0.01, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="dt must be a finite number > 0"):
            fn(jnp.ones(400), dt)


# ----------------------------------------------------------------------------- (1) optimisers
def _diverged_wins(u):
    """Objective of a toy study: member with u0 > 0.5 'diverged' (status 3) but reports the
    best, finite objectives -- as a failed simulation's last state might."""
    f = jnp.stack([u[:, 0], 1.0 - u[:, 0]], axis=1)
    bad = u[:, 0] > 0.5
    f = jnp.where(bad[:, None], -10.0, f)
    return f, jnp.where(bad, 3, 0)


@pytest.mark.parametrize("opt", ["nsga2", "mopso"])
def test_optimisers_treat_failed_status_as_infeasible(opt):
    from jaxrail.design import mopso, nsga2
    kw = dict(dimension=2, key=jax.random.key(0), population=8)
    res = (nsga2(_diverged_wins, generations=2, **kw) if opt == "nsga2"
           else mopso(_diverged_wins, iterations=2, **kw))
    assert res.feasible.any()
    assert np.all(res.pareto_x[:, 0] <= 0.5)
    assert np.all(res.pareto_objectives > -10.0)
    # a boolean flag works the same way; a float status is refused
    res = (nsga2 if opt == "nsga2" else mopso)(lambda u: (_diverged_wins(u)[0], u[:, 0] <= 0.5),
                                                **({"generations": 1} if opt == "nsga2" else {"iterations": 1}), **kw)
    assert np.all(res.pareto_x[:, 0] <= 0.5)
    with pytest.raises(ValueError, match="status must be boolean"):
        (nsga2 if opt == "nsga2" else mopso)(lambda u: (_diverged_wins(u)[0], u[:, 0]),
                                             **({"generations": 1} if opt == "nsga2" else {"iterations": 1}), **kw)


# ----------------------------------------------------------------------------- (5) parity
class _LoadedWheelset:
    """Factory for a single wheelset with a wheel-load signal (cheap simulate checks)."""

    @staticmethod
    def make():
        import equinox as eqx

        from jaxrail.vehicle.idealised import SingleWheelsetModel, single_wheelset

        class Loaded(SingleWheelsetModel):
            def signals(self, t, y, args):
                return {"wheel1_left_Q": 5e4 + 1e6 * y[0], "wheel1_right_Q": 5e4 - 1e6 * y[0]}

        base = single_wheelset()
        return Loaded(**{f: getattr(base, f) for f in ("mass", "yaw_inertia", "ky", "kpsi", "f11", "f22", "r0",
                                                        "l0", "conicity")})


def test_simulate_batched_negative_speed_is_flagged_and_nan_run_has_nan_min_load():
    from jaxrail.simulate import INVALID_INPUT, NONFINITE, SUCCESS, simulate, status_message
    m = _LoadedWheelset.make()
    kw = dict(saveat=0.01, outputs=None, save_states=False)
    with pytest.raises(ValueError, match="speed must be a finite scalar > 0"):
        simulate(m, None, -70.0, 0.1, **kw)
    sol = jax.vmap(lambda v: simulate(m, None, v, 0.1, **kw))(jnp.asarray([30.0, -70.0, jnp.nan]))
    assert list(np.asarray(sol.status)) == [SUCCESS, INVALID_INPUT, INVALID_INPUT]
    assert "invalid input" in status_message(INVALID_INPUT)
    good = simulate(m, None, 30.0, 0.1, x0=jnp.asarray([1e-3, 0.0, 0.0, 0.0]), **kw)
    assert int(good.status) == SUCCESS and np.isfinite(good.min_wheel_load)
    bad = simulate(m, None, 30.0, 0.1, x0=jnp.asarray([jnp.nan, 0.0, 0.0, 0.0]), **kw)
    assert int(bad.status) == NONFINITE and np.isnan(bad.min_wheel_load) and not bool(bad.contact_lost)


_CS_WS = []


def _cs_ws_jit():
    """One jitted critical speed of the single wheelset, shared by the tests (one compile)."""
    import jaxrail.stability as st
    if not _CS_WS:
        _CS_WS.append(jax.jit(lambda mm: st.critical_speed(mm, bracket=(5.0, 400.0))))
    return _CS_WS[0]


def test_critical_speed_failure_status_reports_nan():
    import equinox as eqx

    import jaxrail.stability as st
    from jaxrail.vehicle.idealised import single_wheelset
    m = single_wheelset()
    ok = st.critical_speed(m, bracket=(5.0, 400.0))
    assert bool(ok.converged) and np.isfinite(ok.speed) and np.isfinite(ok.frequency)
    bad = eqx.tree_at(lambda x: x.ky, m, jnp.asarray(jnp.nan))
    with pytest.raises(ValueError, match="ky must be finite"):   # eager: refused
        st.critical_speed(bad, bracket=(5.0, 400.0))
    cs = _cs_ws_jit()
    r = cs(bad)     # traced: the parameter fails its check, status 6 (invalid input), NaN
    assert int(r.status) == st.CS_INVALID_INPUT
    assert np.isnan(r.speed) and np.isnan(r.frequency)
    # a valid but overflowing parameter: non-finite state matrix, status 5, NaN
    r = cs(eqx.tree_at(lambda x: x.f22, m, jnp.asarray(1e308)))
    assert int(r.status) == st.CS_NONFINITE
    assert np.isnan(r.speed) and np.isnan(r.frequency)


def test_kalker_linear_forces_vanish_without_load():
    from jaxrail.contact import KalkerLinear
    law = KalkerLinear()
    kw = dict(a=6e-3, b=4e-3)
    loaded = law((1e-3, 1e-3, 0.1), normal_load=1e5, **kw)
    assert float(loaded.Fx) < -1e3
    zero = law((1e-3, 1e-3, 0.1), normal_load=0.0, **kw)
    assert float(zero.Fx) == float(zero.Fy) == float(zero.Mz) == 0.0
    f = jax.jit(lambda n: law((1e-3, 1e-3, 0.1), normal_load=n, **kw))
    lifted = f(jnp.asarray(-100.0))
    assert float(lifted.Fx) == float(lifted.Fy) == float(lifted.Mz) == 0.0
    np.testing.assert_allclose(float(f(jnp.asarray(1e5)).Fx), float(loaded.Fx), rtol=1e-12)


def test_near_conformal_hertz_contact_is_flagged_under_jit():
    from jaxrail.contact.hertz import hertz_ellipse
    f = jax.jit(lambda kw: hertz_ellipse(1e5, wheel_radius=0.46, wheel_curvature=kw, rail_curvature=1 / 0.3))
    near = f(jnp.asarray(-1 / 0.3 + 1e-3))   # b = 0.16 m: conformal, outside Hertz theory
    assert float(near.b) > 0.1 and not bool(near.valid)
    tread = f(jnp.asarray(0.0))
    assert bool(tread.valid) and float(tread.b) < 0.01


# ----------------------------------------------------------------------------- (4) checkpoints
def _ckpt_setup():
    import equinox as eqx

    class Design(eqx.Module):
        kx: jax.Array
        ky: jax.Array
        layout: str = eqx.field(static=True, default="OI")
        maxwell: bool = eqx.field(static=True, default=False)

    def fn(shared, m):
        return {"y": shared["where"](eqx.tree_at(shared["where"], shared["model"], m)) * 2.0}

    return Design, fn


def test_checkpoint_fingerprint_covers_static_fields_and_callables(tmp_path):
    from jaxrail.parallel import population_map
    Design, fn = _ckpt_setup()
    one = jax.devices()[:1]
    vals = jnp.arange(4.0)
    base = Design(kx=jnp.asarray(1.0), ky=jnp.asarray(1.0))
    run = lambda model, where, **kw: population_map(fn, {"model": model, "where": where}, vals,  # noqa: E731
                                                    chunk_size=2, devices=one, checkpoint=tmp_path / "s", **kw)
    run(base, lambda m: m.kx)
    for model, where, kw in [(base, lambda m: m.ky, {}),                                   # where= kx vs ky
                             (Design(kx=base.kx, ky=base.ky, layout="SS"), lambda m: m.kx, {}),  # static field
                             (Design(kx=base.kx, ky=base.ky, maxwell=True), lambda m: m.kx, {}),
                             (base, lambda m: m.kx, {"run_id": "study B"})]:
        with pytest.raises(ValueError, match="holds a different run"):
            run(model, where, **kw)
    out = run(base, lambda m: m.kx)                 # the same run resumes
    np.testing.assert_array_equal(out["y"], 2.0 * np.arange(4.0))


def test_checkpoint_needs_manifest_and_names_bad_chunks(tmp_path):
    from jaxrail.parallel import population_map
    one = jax.devices()[:1]
    fn = lambda s, m: m * s  # noqa: E731
    ck = tmp_path / "s"
    population_map(fn, jnp.asarray(2.0), jnp.arange(4.0), chunk_size=2, devices=one, checkpoint=ck)
    c0, c1 = ck / "chunk_00000.npz", ck / "chunk_00001.npz"
    # a chunk swapped for another is refused, naming the file
    b0, b1 = c0.read_bytes(), c1.read_bytes()
    c0.write_bytes(b1)
    with pytest.raises(ValueError, match=r"chunk_00000.npz' belongs to chunk 1, not chunk 0.*delete this file"):
        population_map(fn, jnp.asarray(2.0), jnp.arange(4.0), chunk_size=2, devices=one, checkpoint=ck)
    # a truncated chunk names the file and the recovery
    c0.write_bytes(b0[: len(b0) // 2])
    with pytest.raises(ValueError, match=r"chunk_00000.npz' is unreadable or incomplete.*delete this file"):
        population_map(fn, jnp.asarray(2.0), jnp.arange(4.0), chunk_size=2, devices=one, checkpoint=ck)
    c0.write_bytes(b0)
    out = population_map(fn, jnp.asarray(2.0), jnp.arange(4.0), chunk_size=2, devices=one, checkpoint=ck)
    np.testing.assert_array_equal(out, 2.0 * np.arange(4.0))
    # a chunk of another run (same shapes) is refused
    other = tmp_path / "o"
    population_map(fn, jnp.asarray(3.0), jnp.arange(4.0), chunk_size=2, devices=one, checkpoint=other)
    c1.write_bytes((other / "chunk_00001.npz").read_bytes())
    with pytest.raises(ValueError, match="belongs to another run"):
        population_map(fn, jnp.asarray(2.0), jnp.arange(4.0), chunk_size=2, devices=one, checkpoint=ck)
    # stale chunks without a manifest never load
    (other / "manifest.json").unlink()
    with pytest.raises(ValueError, match="holds chunk files but no manifest.json"):
        population_map(fn, jnp.asarray(3.0), jnp.arange(4.0), chunk_size=2, devices=one, checkpoint=other)


# ----------------------------------------------------------------------------- (3) contact geometry
@pytest.fixture(scope="module")
def wheel_rail():
    from jaxrail.contact import s1002, uic60
    return s1002(), uic60()


_CHAR = []


def _characterise_jit(table):
    """`characterise` under one shared jit (one compile for the tests of this module)."""
    from jaxrail.contact import characterise
    if not _CHAR:
        _CHAR.append(jax.jit(characterise))
    return _CHAR[0](table)


def test_geometry_unconverged_nodes_raise_with_count_and_cause(wheel_rail):
    from jaxrail.contact import geometry
    w, r = wheel_rail
    with pytest.raises(ValueError, match=r"geometry: contact table .* has 21 of 21 nodes that did not converge"
                                         r".*gauge - flange_back -0.36 m.*likely cause: the gauge, flange_back or cant"):
        geometry(w, r, n=21, gauge=1.0)
    with pytest.raises(ValueError, match=r"flange_back \(1.5 m\) must be smaller than gauge \(1.435 m\)"):
        geometry(w, r, n=21, flange_back=1.5)
    t = jax.jit(lambda fb: geometry(w, r, n=21, flange_back=fb))(1.5)    # traced: flagged invalid
    assert not bool(t.valid)
    with pytest.raises(ValueError, match="geometry: cant must be finite"):
        geometry(w, r, n=21, cant=float("nan"))


def test_invalid_table_is_refused_by_conicity_characterise_and_vehicle_model(wheel_rail):
    import jaxrail as jr
    from jaxrail.contact import characterise, conicity_details, equivalent_conicity, geometry
    from jaxrail.vehicles import high_speed_car
    w, r = wheel_rail
    good = geometry(w, r, n=21)
    assert bool(good.valid)
    bad = geometry(w, r, n=21, gauge=1.0, allow_unconverged=True)
    assert not bool(bad.valid)
    for f in (lambda t: equivalent_conicity(t, 3e-3), characterise):
        with pytest.raises(ValueError, match="did not converge"):
            f(bad)
    with pytest.raises(ValueError, match="VehicleModel.contact: contact table .* did not converge"):
        jr.VehicleModel(high_speed_car(), bad, config="lateral")
    # traced: the table is flagged and conicity is NaN / invalid, never a plausible number
    lam = jax.jit(lambda t: equivalent_conicity(t, 3e-3))(bad)
    assert np.isnan(lam)
    d = jax.jit(lambda t: conicity_details(t, 3e-3))(bad)
    assert not bool(d.valid)
    ch = _characterise_jit(bad)
    assert np.isnan(ch.c3) and not bool(ch.valid)
    assert np.isfinite(jax.jit(lambda t: equivalent_conicity(t, 3e-3))(good))


# ----------------------------------------------------------------------------- (2) parameters
def test_replace_and_tree_at_are_validated():
    import equinox as eqx

    import jaxrail as jr
    import jaxrail.stability as st
    from jaxrail.contact import ContactTable
    from jaxrail.vehicles import high_speed_car
    p = high_speed_car()
    with pytest.raises(ValueError, match=r"Wheelset.mass must be > 0"):
        p.replace(wheelset__mass=-1500.0)
    with pytest.raises(ValueError, match=r"Wheelset.mass must be a scalar, got shape \(3,\)"):
        p.replace(wheelset__mass=jnp.ones(3))
    bad = eqx.tree_at(lambda q: q.wheelset.mass, p, jnp.asarray(-1500.0))
    with pytest.raises(ValueError, match=r"Wheelset.mass must be > 0"):
        bad.validate()
    table = ContactTable.from_conicity(0.2, r0=0.43)
    with pytest.raises(ValueError, match=r"Wheelset.mass must be > 0"):
        jr.VehicleModel(bad, table, config="lateral")
    model = jr.VehicleModel(p, table, config="lateral")
    bad_model = eqx.tree_at(lambda m: m.params.wheelset.mass, model, jnp.asarray(-1500.0))
    with pytest.raises(ValueError, match=r"Wheelset.mass must be > 0"):
        bad_model.validate()
    with pytest.raises(ValueError, match=r"Wheelset.mass must be > 0"):
        st.critical_speed(bad_model, bracket=(10.0, 150.0))
    with pytest.raises(ValueError, match=r"Wheelset.mass must be > 0"):
        jr.simulate(bad_model, None, 50.0, 0.01)
    assert model.validate() is model


def test_design_space_validates_concrete_designs():
    from jaxrail.design import DesignSpace, Parameter
    from jaxrail.vehicle.idealised import single_wheelset
    m = single_wheelset()
    space = DesignSpace([Parameter("ky", lambda x: x.ky, -1e6, 1e6)])
    assert float(space.apply_values(m, jnp.asarray([2e5])).ky) == 2e5
    with pytest.raises(ValueError, match="ky"):
        space.apply_values(m, jnp.asarray([-2e5]))


def test_batched_negative_mass_gives_invalid_status():
    import equinox as eqx

    from jaxrail.simulate import INVALID_INPUT, SUCCESS, simulate
    m = _LoadedWheelset.make()
    f = jax.vmap(lambda mass: simulate(eqx.tree_at(lambda x: x.mass, m, mass), None, 30.0, 0.05, saveat=0.01,
                                       outputs=None, save_states=False))
    sol = f(jnp.asarray([1887.0, -1887.0]))
    assert list(np.asarray(sol.status)) == [SUCCESS, INVALID_INPUT]


def test_batched_save_times_outside_the_run_or_decreasing_give_invalid_status():
    """Save times given as traced data cannot be checked in Python: a decreasing grid or one
    outside [0, t_final] is INVALID_INPUT for that batch element (diffrax's own checks are
    pure under jaxrail, so they neither raise nor stop the program from being cached), and
    the good element's samples equal an unbatched run's."""
    from jaxrail.simulate import INVALID_INPUT, SUCCESS, simulate
    m = _LoadedWheelset.make()
    x0 = jnp.asarray([1e-3, 0.0, 0.0, 0.0])
    grids = jnp.asarray([[0.0, 0.02, 0.05], [0.0, 0.03, 0.02], [0.0, 0.02, 0.07]])
    sol = jax.vmap(lambda ts: simulate(m, None, 30.0, 0.05, x0=x0, saveat=ts, outputs=None))(grids)
    assert list(np.asarray(sol.status)) == [SUCCESS, INVALID_INPUT, INVALID_INPUT]
    one = simulate(m, None, 30.0, 0.05, x0=x0, saveat=np.asarray(grids[0]), outputs=None)
    np.testing.assert_allclose(sol.ys[0], one.ys, rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="non-decreasing and within"):
        simulate(m, None, 30.0, 0.05, x0=x0, saveat=np.asarray(grids[1]), outputs=None)


# ----------------------------------------------------------------------------- (3) profile loader
def _csv(path, ys, zs):
    path.write_text("y_mm,z_mm\n" + "\n".join(f"{a},{b}" for a, b in zip(ys, zs)) + "\n")
    return path


def test_loader_refuses_folded_and_duplicate_profiles(tmp_path):
    from jaxrail.contact import load_profile
    ys = np.linspace(-60.0, 60.0, 25)
    zs = 0.001 * ys ** 2
    assert load_profile(_csv(tmp_path / "ok.csv", ys, zs), kind="wheel").n == 25
    assert load_profile(_csv(tmp_path / "rev.csv", ys[::-1], zs[::-1]), kind="wheel").n == 25
    folded = np.concatenate([ys[:15], ys[12:13] - 0.5, ys[15:]])
    with pytest.raises(ValueError, match=r"folded.csv: line 17: the profile folds back"):
        load_profile(_csv(tmp_path / "folded.csv", folded, 0.001 * folded ** 2), kind="wheel")
    dup = np.concatenate([ys[:10], ys[9:10], ys[10:]])
    with pytest.raises(ValueError, match=r"dup.csv: line 12: duplicate point, y = .* equals the y of line 11"):
        load_profile(_csv(tmp_path / "dup.csv", dup, 0.001 * dup ** 2), kind="wheel")


def test_loader_unit_check_suggests_units(tmp_path):
    from jaxrail.contact import load_profile
    ys = np.linspace(-0.070, 0.060, 40)           # metres in a file read as mm
    f = _csv(tmp_path / "metres.csv", ys, 0.2 * ys ** 2)
    with pytest.raises(ValueError, match=r"0.13 mm wide.*pass units='m' or units='mm'"):
        load_profile(f, kind="wheel")
    w = load_profile(f, kind="wheel", units="m")
    np.testing.assert_allclose(float(w.y[-1] - w.y[0]), 0.130, rtol=1e-12)
    with pytest.raises(ValueError, match="units must be 'mm' or 'm'"):
        load_profile(f, kind="wheel", units="inch")


def test_loader_honours_prr_kind(tmp_path):
    from jaxrail.contact import load_profile
    from jaxrail.contact.profile_io import _load_packaged  # noqa: F401  (same package data)
    from importlib import resources
    src = resources.files("jaxrail").joinpath("data", "profiles", "MBench_UIC60_v3.prr").read_text()
    assert "type          =  0" in src
    f = tmp_path / "rail.prr"
    f.write_text(src.replace("type          =  0", "type          =  1", 1))
    with pytest.raises(ValueError, match=r"header type = 1 says 'wheel' but the extension .prr says 'rail'"):
        load_profile(f)
    assert load_profile(f, kind="rail").kind == "rail"


# ----------------------------------------------------------------------------- (6) properties
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st_  # noqa: E402

_PROP = settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
_N = 400


@_PROP
@given(amp=st_.floats(0.1, 20.0), pos=st_.integers(0, _N - 1), bad=st_.sampled_from([np.nan, np.inf, -np.inf]))
def test_property_indices_never_pass_a_non_finite_record(amp, pos, bad):
    x = _sine(amp, n=_N, nan_at=None).at[pos].set(bad)
    assert np.isnan(sperling(x, DT, "lateral"))
    assert np.isnan(a_high(x, DT))
    r = gbt5599_stability(x, DT, series=False)
    assert np.isnan(r.value) and not bool(r.passed)
    r = wheelset_lateral_force(1e3 * x, DT, axle_load=1e5)
    assert np.isnan(r.value) and not bool(r.passed)
    r = derailment_coefficient(1e3 * x, jnp.full(_N, 5e4), DT, speed=20.0)
    assert np.isnan(r.value) and not bool(r.passed)


@_PROP
@given(dt=st_.one_of(st_.floats(max_value=0.0, allow_nan=False), st_.just(np.nan), st_.just(np.inf)),
       n=st_.integers(0, 1))
def test_property_bad_dt_and_short_signals_raise(dt, n):
    with pytest.raises(ValueError, match="dt must be a finite number > 0"):
        a_high(jnp.ones(_N), dt)
    with pytest.raises(ValueError, match="acc (is empty|has 1 sample)"):
        sperling(jnp.ones(n), DT, "lateral")


@_PROP
@given(field=st_.sampled_from(["mass", "roll_inertia", "spin_inertia", "yaw_inertia", "radius"]),
       value=st_.one_of(st_.floats(max_value=0.0, allow_nan=False, allow_infinity=False), st_.just(np.nan)))
def test_property_invalid_wheelset_values_raise_on_every_path(field, value):
    import equinox as eqx

    from jaxrail.vehicles import high_speed_car
    p = high_speed_car()
    with pytest.raises(ValueError, match=rf"Wheelset.{field} must be"):
        p.replace(**{f"wheelset__{field}": value})
    bad = eqx.tree_at(lambda q: getattr(q.wheelset, field), p, jnp.asarray(value))
    with pytest.raises(ValueError, match=rf"Wheelset.{field} must be"):
        bad.validate()


@jax.jit
def _kalker_jit(n, a, b):
    from jaxrail.contact import KalkerLinear
    return KalkerLinear()((a, b, 0.0), normal_load=n, a=6e-3, b=4e-3)


@_PROP
@given(n_load=st_.floats(-1e6, 0.0), xi=st_.floats(-1e-2, 1e-2), eta=st_.floats(-1e-2, 1e-2))
def test_property_kalker_linear_no_load_no_force(n_load, xi, eta):
    out = _kalker_jit(jnp.asarray(n_load), jnp.asarray(xi), jnp.asarray(eta))
    assert float(out.Fx) == float(out.Fy) == float(out.Mz) == 0.0


@_PROP
@given(turn=st_.integers(3, 20), back=st_.floats(0.01, 5.0))
def test_property_loader_refuses_any_fold(tmp_path, turn, back):
    from jaxrail.contact import load_profile
    ys = list(np.linspace(-60.0, 60.0, 25))
    ys.insert(turn + 1, ys[turn] - back)                 # one point back: a fold at row turn + 1
    f = _csv(tmp_path / "f.csv", ys, [0.001 * y * y for y in ys])
    with pytest.raises(ValueError, match=rf"line {turn + 3}: the profile folds back|duplicate point"):
        load_profile(f, kind="wheel")


# ----------------------------------------------------------------------------- (2, 5) traced parameters
def test_critical_speed_traced_invalid_parameter_gives_invalid_status():
    """A negative mass set by eqx.tree_at is refused eagerly; under jit or vmap it gives
    status CS_INVALID_INPUT (6) with NaN speed and frequency, never "converged, 61.9 m/s"."""
    import equinox as eqx

    import jaxrail.stability as st
    from jaxrail.vehicle.idealised import single_wheelset
    m = single_wheelset()
    cs = _cs_ws_jit()
    ok = cs(m)
    assert int(ok.status) == st.CS_NEWTON and np.isfinite(ok.speed)
    # jit = eager to rounding: under the outer jit the bracket is a constant XLA may fold, in
    # the eager call it is data of the compiled program (measured: 1 ulp)
    np.testing.assert_allclose(float(ok.speed), float(st.critical_speed(m, bracket=(5.0, 400.0)).speed), rtol=1e-13)
    for mass in (-1887.0, 0.0):
        bad = eqx.tree_at(lambda x: x.mass, m, jnp.asarray(mass))
        with pytest.raises(ValueError, match="SingleWheelsetModel.mass must be > 0"):
            st.critical_speed(bad, bracket=(5.0, 400.0))
        r = cs(bad)
        assert int(r.status) == st.CS_INVALID_INPUT and not bool(r.converged)
        assert np.isnan(r.speed) and np.isnan(r.frequency)
        assert "invalid input" in str(r.message)
    # under vmap (critical_speed_batch) the same flag is per member (checked on the flag
    # itself: a batched critical-speed compile costs ~20 s here)
    from jaxrail._validate import traced_valid
    flags = jax.vmap(lambda k: traced_valid(eqx.tree_at(lambda x: x.yaw_inertia, m, k)))(
        jnp.asarray([float(m.yaw_inertia), -1.0, jnp.nan]))
    assert list(np.asarray(flags)) == [True, False, False]


def test_traced_valid_covers_vehicle_model_parameters_and_table():
    """The traced predicate behind status 6 (critical_speed) and INVALID_INPUT (simulate):
    strictly positive fields and table convergence; fields that may be zero (dampings) keep
    their sign check eager only (central differences through jit step them to -h)."""
    import equinox as eqx

    import jaxrail as jr
    from jaxrail._validate import traced_valid
    from jaxrail.contact import ContactTable, KalkerLinear
    from jaxrail.vehicles import high_speed_car
    model = jr.VehicleModel(high_speed_car(), ContactTable.from_conicity(0.2, r0=0.43), config="lateral")
    assert bool(traced_valid(model))                  # concrete leaves: checked eagerly, True
    f = jax.jit(traced_valid)
    assert bool(f(model))
    for where, value in [(lambda q: q.params.wheelset.mass, -1500.0),
                         (lambda q: q.params.carbody.yaw_inertia, 0.0),
                         (lambda q: q.params.frame.mass, jnp.nan),
                         (lambda q: q.params.primary.kx, -1.0),
                         (lambda q: q.params.yaw_damper.damper.damping, jnp.inf)]:
        assert not bool(f(eqx.tree_at(where, model, jnp.asarray(value))))
    assert bool(f(eqx.tree_at(lambda q: q.params.yaw_damper.damper.damping, model, jnp.asarray(-10.0))))
    unconv = eqx.tree_at(lambda q: q.contact.converged, model, model.contact.converged.at[3].set(False))
    assert not bool(f(unconv))
    law = KalkerLinear()
    assert bool(f(law))
    assert not bool(f(eqx.tree_at(lambda c: c.kalker_factor, law, jnp.asarray(-1.0))))


def test_batched_stiffness_and_table_give_invalid_simulate_status():
    """Every check of the eager call is a status in a batched call: besides mass and speed,
    a negative stiffness, a NaN conicity (idealised model)."""
    import equinox as eqx

    from jaxrail.simulate import INVALID_INPUT, SUCCESS, simulate
    m = _LoadedWheelset.make()
    f = jax.vmap(lambda r0: simulate(eqx.tree_at(lambda x: x.r0, m, r0), None, 30.0, 0.05, saveat=0.01,
                                     outputs=None, save_states=False))
    sol = f(jnp.asarray([float(m.r0), -0.46, jnp.nan]))
    assert list(np.asarray(sol.status)) == [SUCCESS, INVALID_INPUT, INVALID_INPUT]


def test_characterise_invalid_table_has_invalid_class_under_jit(wheel_rail):
    from jaxrail.contact import CLASS_INVALID, CONICITY_CLASSES, characterise, conicity_class, geometry
    w, r = wheel_rail
    bad = geometry(w, r, n=21, gauge=1.0, allow_unconverged=True)
    ch = _characterise_jit(bad)
    assert int(ch.class_code) == CLASS_INVALID and ch.class_name == "invalid" and not bool(ch.valid)
    for x in (ch.c3, ch.cs3, ch.cg3, ch.polach_per_mm, ch.k_std, ch.lambda_g, ch.min_slope):
        assert np.isnan(x)
    assert np.all(np.isnan(ch.lambdas_1to6))
    # a NaN characteristic never reads as a class ("ML" before)
    assert int(conicity_class(jnp.nan, 0.2, 0.2)) == CLASS_INVALID
    assert int(conicity_class(0.2, 0.2, jnp.inf)) == CLASS_INVALID
    assert CONICITY_CLASSES[int(conicity_class(0.2, 0.2, 0.2))] == "MH"


def test_batch_entry_points_put_run_id_in_the_checkpoint(tmp_path, monkeypatch):
    """simulate_batch and critical_speed_batch pass run_id to population_map: two runs that
    differ only in run_id never share a checkpoint directory."""
    from jaxrail.simulate import SUCCESS, simulate_batch
    m = _LoadedWheelset.make()
    one = jax.devices()[:1]
    run = lambda rid: simulate_batch(m, None, jnp.asarray([20.0, 30.0]), 0.02, speed_batched=True,  # noqa: E731
                                     saveat=0.01, outputs=None, save_states=False, devices=one,
                                     checkpoint=tmp_path / "sim", run_id=rid)
    first = run("study A")
    assert list(np.asarray(first.status)) == [SUCCESS, SUCCESS]
    with pytest.raises(ValueError, match="holds a different run"):
        run("study B")
    np.testing.assert_array_equal(run("study A").min_wheel_load, first.min_wheel_load)   # same run resumes
    # critical_speed_batch forwards it too (captured: no need to compile a batched solve here)
    import sys

    from jaxrail.stability import critical_speed_batch
    from jaxrail.vehicle.idealised import single_wheelset
    csb = sys.modules["jaxrail.stability.critical_speed_batch"]    # the module (its name is the function's)
    seen = {}
    monkeypatch.setattr(csb, "population_map", lambda *a, **kw: seen.update(kw))
    critical_speed_batch(single_wheelset(), where=lambda x: x.ky, values=jnp.asarray([1e5, 2e5]),
                         checkpoint=tmp_path / "cs", run_id="study C", sparsity=None)
    assert seen["run_id"] == "study C" and seen["checkpoint"] == tmp_path / "cs"


# ----------------------------------------------------------------------------- (6) more properties
# strictly positive fields of the vehicle parameter classes (path from VehicleParams)
_POSITIVE_PATHS = ("wheelset__mass", "wheelset__radius", "frame__mass", "frame__pitch_inertia", "frame__cg_height",
                   "carbody__mass", "carbody__roll_inertia", "carbody__yaw_inertia", "primary__kx", "primary__kz",
                   "primary__semi_spacing", "secondary__ky", "secondary__semi_spacing",
                   "secondary__lateral_damper__series_stiffness", "secondary__lateral_damper__unload_velocity",
                   "secondary__bump_stop__clearance", "yaw_damper__semi_spacing", "yaw_damper__length",
                   "yaw_damper__damper__height", "contact__young", "contact__shear_modulus",
                   "contact__flange_clearance", "smoothing__damper_velocity", "smoothing__load", "gravity")
# fields that may be zero: their sign is checked eagerly only (see traced_valid)
_NONNEGATIVE_PATHS = ("yaw_damper__damper__damping", "secondary__lateral_damper__damping", "yaw_damper__stiffness")
_BAD = st_.one_of(st_.floats(max_value=0.0, allow_nan=False, allow_infinity=False), st_.just(np.nan),
                  st_.just(np.inf), st_.just(-np.inf))


def _get_path(obj, path):
    for p in path.split("__"):
        obj = getattr(obj, p)
    return obj


@pytest.fixture(scope="module")
def car_params():
    from jaxrail.vehicles import high_speed_car
    return high_speed_car()


@pytest.fixture(scope="module")
def traced_valid_jit():
    from jaxrail._validate import traced_valid
    return jax.jit(traced_valid)


@_PROP
@given(path=st_.sampled_from(_POSITIVE_PATHS), value=_BAD)
def test_property_vehicle_params_invalid_positive_field(car_params, traced_valid_jit, path, value):
    """Every parameter class: an invalid value of a strictly positive field is refused by
    replace and validate() (naming the field) and flagged under jit (status 6 / INVALID_INPUT)."""
    import equinox as eqx
    field = path.split("__")[-1]
    with pytest.raises(ValueError, match=rf"\.{field} must be"):
        car_params.replace(**{path: value})
    bad = eqx.tree_at(lambda q: _get_path(q, path), car_params, jnp.asarray(value))
    with pytest.raises(ValueError, match=rf"\.{field} must be"):
        bad.validate()
    assert not bool(traced_valid_jit(bad))
    assert bool(traced_valid_jit(car_params))


@_PROP
@given(path=st_.sampled_from(_NONNEGATIVE_PATHS), value=st_.floats(-1e9, -1e-9))
def test_property_vehicle_params_negative_nonnegative_field(car_params, path, value):
    import equinox as eqx
    field = path.split("__")[-1]
    with pytest.raises(ValueError, match=rf"\.{field} must be >= 0"):
        car_params.replace(**{path: value})
    with pytest.raises(ValueError, match=rf"\.{field} must be >= 0"):
        eqx.tree_at(lambda q: _get_path(q, path), car_params, jnp.asarray(value)).validate()


@_PROP
@given(law=st_.sampled_from(["KalkerLinear", "Polach", "Fastsim", "ShenHedrickElkins", "VermeulenJohnson"]),
       value=_BAD)
def test_property_creep_law_invalid_mu_is_refused_and_flagged(traced_valid_jit, law, value):
    import equinox as eqx

    from jaxrail import contact
    cls = getattr(contact, law)
    with pytest.raises(ValueError, match=rf"{law}.mu must be"):
        cls(mu=value)
    assert not bool(traced_valid_jit(eqx.tree_at(lambda c: c.mu, cls(), jnp.asarray(value))))


_LAWS_JIT = {}


def _law_forces(law, n, xi, eta):
    from jaxrail import contact
    if law not in _LAWS_JIT:
        obj = getattr(contact, law)()
        _LAWS_JIT[law] = jax.jit(lambda n_, x_, e_: obj((x_, e_, 0.1), normal_load=n_, a=6e-3, b=4e-3))
    return _LAWS_JIT[law](jnp.asarray(n), jnp.asarray(xi), jnp.asarray(eta))


@_PROP
@given(law=st_.sampled_from(["Polach", "Fastsim", "ShenHedrickElkins", "VermeulenJohnson"]),
       n_load=st_.floats(-1e6, 0.0), xi=st_.floats(-1e-2, 1e-2), eta=st_.floats(-1e-2, 1e-2))
def test_property_saturating_laws_no_load_no_force(law, n_load, xi, eta):
    """Without load a creep law gives no force (the smoothed saturation: below mu * 1e-3 N)."""
    out = _law_forces(law, n_load, xi, eta)
    for f in (out.Fx, out.Fy):
        assert np.isfinite(f) and abs(float(f)) <= 1e-3


@_PROP
@given(n=st_.integers(0, 7), bad=st_.sampled_from(["nan_y", "nan_z", "inf_z", "fold", "dup"]),
       pos=st_.integers(0, 19))
def test_property_profile_constructor_refuses_invalid_points(n, bad, pos):
    from jaxrail.contact import Profile
    y = np.linspace(-0.06, 0.06, 20)
    z = 1e-3 * np.sin(20 * y)
    with pytest.raises(ValueError, match="needs at least 8 points"):
        Profile(y[:n], z[:n], kind="wheel")
    if bad == "nan_y":
        y = y.copy(); y[pos] = np.nan
        msg = "Profile.y contains non-finite values"
    elif bad in ("nan_z", "inf_z"):
        z = z.copy(); z[pos] = np.nan if bad == "nan_z" else np.inf
        msg = "Profile.z contains non-finite values"
    else:
        y = y.copy(); k = max(pos, 1)
        y[k] = y[k - 1] - (1e-4 if bad == "fold" else 0.0)
        msg = "Profile.y must be strictly increasing"
    with pytest.raises(ValueError, match=msg):
        Profile(y, z, kind="wheel")


@settings(max_examples=4, deadline=None)     # eager indices: shapes and options of the tests above (no new compile)
@given(pos=st_.integers(0, 3999), bad=st_.sampled_from([np.nan, np.inf, -np.inf]), amp=st_.floats(0.1, 5.0))
def test_property_every_index_fails_a_non_finite_record(pos, bad, amp):
    """The indices not covered by the first property: no non-finite sample gives a finite
    value or a pass."""
    x = _sine(1e3 * amp, n=4000).at[pos].set(bad)
    r = track_shift_force(x, DT, speed=20.0, static_wheel_load=60e3)
    assert np.isnan(r.value) and not bool(r.passed)
    r = wheel_unloading(60e3 + x, DT)
    assert np.isnan(r.value) and not bool(r.passed)
    r = en14363_stability(x, DT, speed=20.0, f0=3.0, static_wheel_load=60e3)
    assert np.isnan(r.value) and not bool(r.passed)
    r = six_peak_criterion(x[:1000] / 1e3)
    if pos < 1000:
        assert np.isnan(r.value) and not bool(r.passed)
    else:
        assert np.isfinite(r.value)


def test_critical_speed_not_converged_reports_nan():
    """Status 4 (not converged: no Newton step, no fallback step) reports NaN speed and
    frequency, never the last iterate."""
    import jaxrail.stability as st
    from jaxrail.vehicle.idealised import single_wheelset
    r = st.critical_speed(single_wheelset(), bracket=(5.0, 400.0), newton_steps=0, fallback_steps=0)
    assert int(r.status) == st.CS_NOT_CONVERGED and not bool(r.converged)
    assert np.isnan(r.speed) and np.isnan(r.frequency)


def test_traced_invalid_speed_or_parameter_in_linearize_modes_equilibrium():
    """linearize / modes (no status field) give NaN, equilibrium gives status 3 and NaN x,
    for a traced invalid parameter or speed; the eager calls raise."""
    import equinox as eqx

    import jaxrail.stability as st
    from jaxrail.stability.equilibrium import EQ_CONVERGED, EQ_INVALID_INPUT
    from jaxrail.vehicle.idealised import single_wheelset
    m = single_wheelset()
    lin = jax.vmap(lambda v: st.linearize(m, v))(jnp.asarray([30.0, -30.0, jnp.nan]))
    assert np.all(np.isfinite(lin[0])) and np.all(np.isnan(lin[1])) and np.all(np.isnan(lin[2]))
    np.testing.assert_array_equal(lin[0], st.linearize(m, 30.0))
    bad = eqx.tree_at(lambda x: x.mass, m, jnp.asarray(-1887.0))
    assert np.all(np.isnan(jax.jit(lambda mm: st.linearize(mm, 30.0))(bad)))
    assert np.isnan(jax.jit(lambda mm: st.min_damping_ratio(mm, 30.0))(bad))
    with pytest.raises(ValueError, match="mass must be > 0"):
        st.linearize(bad, 30.0)
    eq = jax.jit(lambda mm: st.equilibrium(mm, 30.0))
    assert int(eq(m).status) == EQ_CONVERGED and np.all(np.isfinite(eq(m).x))
    e = eq(bad)
    assert int(e.status) == EQ_INVALID_INPUT and np.all(np.isnan(e.x)) and np.isnan(e.residual)
    with pytest.raises(ValueError, match="speed must be finite and > 0"):
        st.equilibrium(m, -30.0)


def test_simulate_traced_speed_profile_is_checked():
    from jaxrail.simulate import INVALID_INPUT, SUCCESS, simulate
    from jaxrail.track import ConstantSpeed
    m = _LoadedWheelset.make()
    kw = dict(saveat=0.01, outputs=None, save_states=False)
    with pytest.raises(ValueError, match="ConstantSpeed.v must be > 0"):
        ConstantSpeed(-70.0)
    sol = jax.vmap(lambda v: simulate(m, None, ConstantSpeed(v), 0.05, **kw))(jnp.asarray([30.0, -70.0]))
    assert list(np.asarray(sol.status)) == [SUCCESS, INVALID_INPUT]


def test_optimisers_treat_non_finite_objectives_as_infeasible():
    from jaxrail.design import nsga2

    def f(u):
        obj = jnp.stack([u[:, 0], 1.0 - u[:, 0]], axis=1)
        return jnp.where((u[:, 0] > 0.5)[:, None], jnp.nan, obj)     # a diverged index: NaN

    res = nsga2(f, dimension=2, key=jax.random.key(0), population=8, generations=2)
    assert res.feasible.any() and np.all(res.pareto_x[:, 0] <= 0.5)
    assert np.all(np.isfinite(res.pareto_objectives))
