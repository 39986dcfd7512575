"""jaxrail.simulate: time-domain runs, populations, statuses (issue 5 items 4-6).

Compile time dominates (~15-30 s per distinct program on the 2-core CI machine), so the
checks share programs: one lateral-config program (same t_final, save grid and track
structure) serves the decay, limit-cycle, curving and loop runs; one vmapped program the
64-design batch with a blown-up member.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrail as jr
from jaxrail.contact import ContactTable
from jaxrail.simulate import (CONTACT_LOST, NONFINITE, SUCCESS, Solution, constant_speed_method, simulate,
                              simulate_batch, speed_sweep, stack)
from jaxrail.vehicle.presets import high_speed_car

T_A = 6.0            # the shared lateral program: 6 s, save every 10 ms
SAVE_A = 0.01
STEPS_A = 6144       # its step budget (>= 3001 steps of the 2 ms default), passed explicitly by shorter runs
WHERE = lambda m: (m.params.yaw_damper.damper.damping, m.params.primary.cy)  # noqa: E731


@pytest.fixture(scope="module")
def hunting_model():
    """High-speed car, lateral config, linear conicity 0.3, yaw dampers weakened to
    20 kN s/m (linear critical speed between 60 and 80 m/s: max Re of the hunting mode
    -0.6 (carbody mode) at 60 m/s, +1.9 1/s at 80 m/s, +4.9 1/s at 100 m/s), flange
    spring 20 MN/m beyond 9 mm."""
    p = high_speed_car()
    p = p.replace(yaw_damper__damper__damping=0.02e6, contact__flange_stiffness=20e6)
    return jr.VehicleModel(p, ContactTable.from_conicity(0.3, r0=0.43), config="lateral")


def _x0(model, y=0.003):
    x = jnp.zeros(model.n_states)
    idx = model.layout.select(body_kind="wheelset", dof="y", kind="position")
    return x.at[np.asarray(idx)].set(y)


def _run_a(model, track, speed, x0=None, t_final=T_A, **kw):
    kw.setdefault("max_steps", STEPS_A)
    return simulate(model, track, speed, t_final, x0=x0, saveat=t_final / (T_A / SAVE_A), save_states=False,
                    outputs=("wheelset0_y", "wheelset3_y", "wheelset0_sum_Y", "wheelset1_sum_Y", "wheelset2_sum_Y",
                             "wheelset3_sum_Y", "carbody_middle_ay"), **kw)


def _relative_rms_error(a, b):
    """RMS of a - b relative to the RMS of the reference b."""
    return np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2))


def _y_amp(sol, t0, t1, name="wheelset0_y"):
    ts, y = np.asarray(sol.ts), np.asarray(sol.signal(name))
    m = (ts >= t0) & (ts <= t1)
    return np.max(np.abs(y[m]))


def test_decay_below_and_limit_cycle_above_critical_speed(hunting_model):
    m = hunting_model
    x0 = _x0(m)
    low = _run_a(m, jr.track.straight(), 50.0, x0)
    high = _run_a(m, jr.track.straight(), 100.0, x0)
    assert int(low.status) == SUCCESS and int(high.status) == SUCCESS
    # below: a 3 mm disturbance decays by > 30x within 6 s
    assert _y_amp(low, 5.0, 6.0) < 0.1e-3
    # above: it grows into a limit cycle whose amplitude is set by the flange (9 mm dead band,
    # then 20 MN/m: measured 13.0 mm)
    a4, a6 = _y_amp(high, 4.0, 5.0), _y_amp(high, 5.0, 6.0)
    assert 9e-3 < a6 < 14e-3
    assert abs(a6 - a4) / a6 < 0.05      # saturated: no longer growing
    assert float(high.min_wheel_load) > 0


def test_curving_quasi_static_balance(hunting_model):
    """R1200 m at 50 m/s, without cant (a = 2.083 m/s^2, cant deficiency 319 mm) and with
    80 mm cant: in steady state the rails carry the centripetal force of every body, so
    sum_i SumY_i = M (v^2/R cos(phi_t) + g sin(phi_t)) in the rail plane (phi_t = -h/e).

    Y contains the creep forces, the lateral components of the normal forces by virtual
    work on the constraint (including the vertical and roll parts of the creep forces,
    whose tangent planes are tilted by the contact angle: with this table's 0.29 rad they
    were 0.22 M, the earlier -10 % gap) and the flange spring.  Measured after 5 s:
    +3e-4 without cant, +1e-4 with cant (the residual is the remaining slow settling,
    |q''| ~ 1e-3 m/s^2); the tolerance is 2e-3.

    Per bogie the trailing wheelset carries more than the leading one (41.5 vs 16.8 kN
    without cant): both wheelsets sit 2.5-5.6 mm outward, far beyond the pure-rolling
    offset r0 b/(lambda R) = 0.9 mm, so the longitudinal creep forces yaw them nose-in and
    the bogie's yaw balance a (Y_trail - Y_lead) = sum M_z,creep shifts the lateral force
    to the trailing axle (tread contact only; no flange contact at 9 mm)."""
    m = eqx.tree_at(lambda m: m.params.yaw_damper.damper.damping, hunting_model, 4.9e6)  # the preset's
    v, R = 50.0, 1200.0
    M = float(m.params.total_mass)
    e = float(jr.track.RAIL_DISTANCE)
    for cant in (0.0, 0.08):
        trk = jr.track.curve(R, cant, length=400.0, transition=60.0, start=10.0, direction="left")
        sol = _run_a(m, trk, v)
        assert int(sol.status) == SUCCESS
        ts = np.asarray(sol.ts)
        win = ts >= 5.0                                     # circular body from t = 1.4 s
        Ys = [np.asarray(sol.signal(f"wheelset{i}_sum_Y"))[win].mean() for i in range(4)]
        phi_t = -np.arcsin(cant / e)
        a_plane = v ** 2 / R * np.cos(phi_t) + 9.81 * np.sin(phi_t)
        np.testing.assert_allclose(sum(Ys) / M, a_plane, rtol=2e-3)
        assert all(0.05 * M * a_plane < y < 0.5 * M * a_plane for y in Ys)    # each carries a share (min 9 %)
        assert Ys[1] > Ys[0] and Ys[3] > Ys[2]               # trailing > leading (see the docstring)
        # carbody lateral acceleration (horizontal, incl. V^2 kappa) is the centripetal one
        np.testing.assert_allclose(np.asarray(sol.signal("carbody_middle_ay"))[win].mean(), v ** 2 / R, rtol=0.01)
        # the wheelsets move outward (toward the right/outer rail, -y) and sit still
        for name in ("wheelset0_y", "wheelset3_y"):
            y = np.asarray(sol.signal(name))[win]
            assert y.mean() < -1e-3 and np.ptp(y) < 0.1 * abs(y.mean())   # settling: measured 3 %


def test_speed_sweep_hysteresis_and_a_python_loop(hunting_model):
    """Stepped sweep 50 -> 80 -> 90 -> 100 -> 70 -> 60 m/s, 6 s per speed, each run from the
    previous end (`speed_sweep`).  This model's hunting is subcritical (the flange-bounded
    cycle outlives the linear instability, 60-80 m/s): going up, the centred state holds
    until 90 m/s (at 80 m/s the growth from the decayed 3 mm start needs more than 6 s:
    measured < 1 um); going down, the cycle holds at 70 m/s and is lost at 60 m/s.
    Measured: 0, 0, 12.28, 12.95, 10.64, 0 mm.  (Straight from 50 to 90 m/s, the 90 m/s
    run ends at 0.8 mm, still growing: a sweep's "lost" is read late by the growth time.)"""
    m = hunting_model
    sw = speed_sweep(m, [50.0, 80.0, 90.0, 100.0, 70.0, 60.0], 6.0, x0=_x0(m), tail=1.0)
    assert np.all(np.asarray(sw.status) == SUCCESS)
    amp = np.asarray(sw.max_amplitude)
    assert amp[0] < 1e-6 and amp[1] < 5e-4 and amp[5] < 1e-4    # the centred state (3 mm decayed)
    assert np.all((9e-3 < amp[2:5]) & (amp[2:5] < 14e-3))       # the flange-bounded cycle
    assert amp[3] > amp[2] > amp[4]                             # growing with speed
    assert sw.changes(5e-4) == [("lost", 90.0), ("regained", 60.0)]
    # the sweep is a loop of runs: the 70 m/s run again from the 100 m/s end state, bit for bit
    one = simulate(m, jr.track.straight(), 70.0, 6.0, x0=sw.final_state[3], saveat=0.01,
                   outputs=tuple(f"wheelset{i}_y" for i in range(4)))
    np.testing.assert_array_equal(np.asarray(one.ys[-1]), np.asarray(sw.final_state[4]))
    with pytest.raises(ValueError, match="speeds"):
        speed_sweep(m, [50.0, -1.0], 1.0)
    with pytest.raises(ValueError, match="tail"):
        speed_sweep(m, [50.0], 1.0, tail=2.0)


def test_vmap_64_equals_loop_and_blow_up_is_flagged(hunting_model):
    m = hunting_model
    n = 64
    c_yaw = jnp.linspace(0.02e6, 2e6, n)
    c_prim = jnp.zeros(n).at[17].set(1e9)      # absurd primary lateral damping: RK4 blows up
    t_final = 0.3
    x0 = _x0(m)
    kw = dict(max_steps=STEPS_A, saveat=t_final / (T_A / SAVE_A), save_states=False,
              outputs=("wheelset0_y", "wheelset3_y", "wheelset0_sum_Y", "wheelset1_sum_Y", "wheelset2_sum_Y",
                       "wheelset3_sum_Y", "carbody_middle_ay"))
    trk = jr.track.straight()
    batched = eqx.filter_jit(jax.vmap(
        lambda v: simulate(eqx.tree_at(WHERE, m, v), trk, 80.0, t_final, x0=x0, **kw)))((c_yaw, c_prim))
    status = np.asarray(batched.status)
    assert status[17] == NONFINITE and int(batched.member(17).status) == NONFINITE
    assert np.all(np.delete(status, 17) == SUCCESS)
    for i in [0, 5, 16, 18, 40, 63]:   # a loop over a sample (each loop run reuses one program)
        one = _run_a(eqx.tree_at(WHERE, m, (c_yaw[i], c_prim[i])), trk, 80.0, x0, t_final=t_final)
        for name in ("wheelset0_y", "carbody_middle_ay"):
            np.testing.assert_allclose(np.asarray(batched.signal(name))[i], np.asarray(one.signal(name)),
                                       rtol=1e-9, atol=1e-12)


def test_constant_speed_method_and_contact_flag(hunting_model):
    m = hunting_model
    irr = jr.track.window(jr.track.irregularity("german-high", 300.0, seed=1), 0.0, 60.0, 5.0)
    res = constant_speed_method(m, jnp.array([50.0, 100.0]), irregularity=irr, t_final=T_A, tail=1.0,
                                max_steps=STEPS_A, saveat=SAVE_A)
    stable = np.asarray(res.stable)[0]
    assert stable.tolist() == [True, False]
    assert float(res.critical_speed[0]) == 100.0
    assert float(res.amplitude[0, 0]) < 0.1e-3 and float(res.amplitude[0, 1]) > 9e-3
    assert float(res.excited_amplitude[0, 0]) > 5 * float(res.amplitude[0, 0])


def test_sharded_equals_unsharded_on_two_cpu_devices():
    code = textwrap.dedent("""
        import jax, jax.numpy as jnp, numpy as np
        import jaxrail
        from jaxrail.simulate import simulate_batch
        from jaxrail.vehicle import single_wheelset
        assert len(jax.devices()) == 2, jax.devices()
        m = single_wheelset()
        x0 = jnp.array([0.003, 0.0, 0.0, 0.0])
        ky = jnp.linspace(0.5e6, 1.5e6, 7)
        where = lambda m: m.ky
        kw = dict(x0=x0, where=where, values=ky, outputs=None)
        sh = simulate_batch(m, None, 50.0, 2.0, chunk_size=4, **kw)
        un = simulate_batch(m, None, 50.0, 2.0, devices=jax.devices()[:1], **kw)
        d = float(np.max(np.abs(sh.ys - un.ys)))
        print("MAXDIFF", d, sh.ys.shape, sh.status.tolist())
    """)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2 --xla_cpu_multi_thread_eigen=false")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("MAXDIFF")][0]
    diff = float(line.split()[1])
    assert diff <= 1e-14
    assert "(7, 401, 4)" in line and "[0, 0, 0, 0, 0, 0, 0]" in line


def test_solution_api_and_validation():
    m = jr.vehicle.single_wheelset()
    with pytest.raises(ValueError, match="t_final"):
        simulate(m, None, 50.0, -1.0)
    with pytest.raises(ValueError, match="speed"):
        simulate(m, None, -3.0, 1.0)
    with pytest.raises(ValueError, match="solver"):
        simulate(m, None, 50.0, 1.0, solver="rk45")
    with pytest.raises(ValueError, match="error estimate"):
        simulate(m, None, 50.0, 1.0, solver="rk4", stepsize="adaptive")
    with pytest.raises(ValueError, match="population"):
        simulate_batch(m, None, 50.0, 1.0, where=lambda m: (m.ky, m.kpsi),
                       values=(jnp.ones(3) * 1e6, jnp.ones(4) * 1e6))
    # single wheelset below its analytic critical speed: RK4 (fixed) vs Tsit5 (adaptive)
    vc = float(m.analytic_critical_speed())
    x0 = jnp.array([0.003, 0.0, 0.0, 0.0])
    a = simulate(m, None, 0.7 * vc, 1.0, x0=x0, outputs=None)
    b = simulate(m, None, 0.7 * vc, 1.0, x0=x0, outputs=None, solver="tsit5", rtol=1e-10, atol=1e-13)
    assert isinstance(a, Solution) and int(a.status) == SUCCESS and int(b.status) == SUCCESS
    assert a.ys.shape == (201, 4) and a.state("wheelset0.y").shape == (201,)
    np.testing.assert_array_equal(a.signal("wheelset0.y"), a.ys[:, 0])
    # default dt = 2 ms: the 5 ms save points fall between steps (cubic Hermite dense output);
    # largest deviation 1.5e-4 relative, in the velocities of the first 10 ms transient
    np.testing.assert_allclose(np.asarray(a.ys), np.asarray(b.ys), rtol=3e-4, atol=1e-7)
    assert int(a.num_steps) == 500 and a.message == "success"
    with pytest.raises(KeyError):
        a.signal("nonexistent")
    assert CONTACT_LOST == 4


@pytest.mark.slow
def test_fixed_step_default_vs_tight_adaptive_on_irregular_track():
    """Full high-speed car, 300 km/h, German low irregularities, 20 s: the default (RK4,
    dt = 2 ms, saved every 5 ms through the dense output) against Dopri5 at rtol 1e-9
    (development runs, relative RMS error carbody ay / az / frame ay: 1.8e-4 / 2.0e-4 /
    4.8e-3 at 2 ms; 1.2e-5 / 3.3e-5 / 3.0e-4 at 1 ms; 4.9e-4 / 3.1e-4 / 1.2e-2 at 2.5 ms,
    which fails the 1 % criterion: 2 ms is the largest round step that passes)."""
    p = high_speed_car()
    m = jr.VehicleModel(p, ContactTable.from_conicity(0.18, r0=0.43), config="full")
    trk = jr.track.straight(irregularity=jr.track.irregularity("german-low", 2000.0, seed=0))
    outs = ("carbody_front_ay", "carbody_front_az", "frame0_ay_axle0")
    kw = dict(s0=50.0, outputs=outs, save_states=False)
    fixed = simulate(m, trk, 300 / 3.6, 20.0, **kw)
    ref = simulate(m, trk, 300 / 3.6, 20.0, solver="dopri5", rtol=1e-9, atol=1e-11, max_steps=2 ** 18, **kw)
    assert int(fixed.status) == SUCCESS and int(ref.status) == SUCCESS
    for n in outs:
        a, b = np.asarray(fixed.signal(n)), np.asarray(ref.signal(n))
        assert np.sqrt(np.mean(b ** 2)) > 0.1          # a real excitation (m/s^2)
        assert _relative_rms_error(a, b) < 0.01


@pytest.mark.slow
def test_default_step_on_s1002_uic60_meets_the_index_band_and_1ms_the_raw_signals():
    """The same check on the default contact (new S1002 on UIC60 1:40, stepped across its
    contact-point jumps), 350 km/h, German low (seed 1, 2 500 m), 20 s, Dopri5 1e-9
    reference.  Measured at dt = 2 ms: carbody front ay / az 0.56 / 0.03 %; frame ay
    above axle 0 in the 0.5-10 Hz band of A_high and the stability criteria 0.56 %
    (frame 1: 0.68 %); A_high -0.035 %; Sperling W_y +0.005 %.  Unfiltered frame ay
    misses the 1 % (2.0 %): the 20-100 Hz content from crossing the one-interval jump
    steps; dt = 1 ms gives 0.37 % (docs/simulate.md)."""
    from jaxrail.vehicle.presets import default_contact

    p = high_speed_car()
    m = jr.VehicleModel(p, default_contact(p), config="full")
    trk = jr.track.straight(irregularity=jr.track.irregularity("german-low", 2500.0, seed=1))
    outs = ("carbody_front_ay", "carbody_front_az", "frame0_ay_axle0")
    kw = dict(s0=50.0, outputs=outs, save_states=False)
    v = 350 / 3.6
    ref = simulate(m, trk, v, 20.0, solver="dopri5", rtol=1e-9, atol=1e-11, max_steps=2 ** 19, **kw)
    runs = {dt: simulate(m, trk, v, 20.0, dt=dt, **kw) for dt in (2e-3, 1e-3)}
    assert int(ref.status) == SUCCESS and all(int(s.status) == SUCCESS for s in runs.values())
    R = {n: np.asarray(ref.signal(n)) for n in outs}
    band = lambda x: np.asarray(jr.metrics.butter_filter(jnp.asarray(x), 0.005, (0.5, 10.0), "bandpass"))  # noqa: E731
    S = {n: np.asarray(runs[2e-3].signal(n)) for n in outs}
    assert _relative_rms_error(S["carbody_front_ay"], R["carbody_front_ay"]) < 0.01
    assert _relative_rms_error(S["carbody_front_az"], R["carbody_front_az"]) < 0.01
    assert _relative_rms_error(band(S["frame0_ay_axle0"]), band(R["frame0_ay_axle0"])) < 0.01
    a_high = [float(jr.metrics.a_high(jnp.asarray(X["frame0_ay_axle0"]), 0.005)) for X in (S, R)]
    assert abs(a_high[0] / a_high[1] - 1) < 0.005
    w = [float(jr.metrics.sperling(jnp.asarray(X["carbody_front_ay"]), 0.005, "lateral")) for X in (S, R)]
    assert abs(w[0] / w[1] - 1) < 1e-3
    # the documented miss of the unfiltered frame acceleration
    assert 0.01 < _relative_rms_error(S["frame0_ay_axle0"], R["frame0_ay_axle0"]) < 0.04
    fine = {n: np.asarray(runs[1e-3].signal(n)) for n in outs}
    for n in outs:
        assert _relative_rms_error(fine[n], R[n]) < 0.01


def test_simulate_batch_pad_to_chunk_reuses_one_compilation():
    """Populations of 3 and 5 padded to one chunk of 6: the same numbers as the unpadded
    run, the padding discarded, and the second size compiles nothing new."""
    m = jr.vehicle.single_wheelset()
    x0 = jnp.array([0.003, 0.0, 0.0, 0.0])
    where = lambda m: m.ky  # noqa: E731
    kw = dict(x0=x0, where=where, outputs=None, devices=jax.devices()[:1])
    ky5 = jnp.linspace(0.5e6, 1.5e6, 5)
    plain = simulate_batch(m, None, 50.0, 0.5, values=ky5[:3], **kw)
    padded = simulate_batch(m, None, 50.0, 0.5, values=ky5[:3], chunk_size=6, pad_to_chunk=True, **kw)
    assert padded.ys.shape == plain.ys.shape == (3, 101, 4)
    np.testing.assert_array_equal(padded.status, plain.status)
    np.testing.assert_allclose(padded.ys, plain.ys, rtol=0, atol=1e-15)
    from jax._src import test_util as jtu  # compile counter
    with jtu.count_jit_and_pmap_lowerings() as count:
        five = simulate_batch(m, None, 50.0, 0.5, values=ky5, chunk_size=6, pad_to_chunk=True, **kw)
    assert five.ys.shape[0] == 5 and count() == 0
    np.testing.assert_allclose(five.ys[:3], plain.ys, rtol=0, atol=1e-15)


def test_simulate_batch_default_chunks_on_cpu(monkeypatch, hunting_model):
    # the measured CPU default: CPU_MEMBERS_PER_DEVICE members per device and chunk;
    # explicit chunk_size wins, and other platforms keep the whole population in one chunk
    import importlib

    batch = importlib.import_module("jaxrail.simulate.batch")

    seen = {}
    monkeypatch.setattr(batch, "population_map", lambda fn, shared, bat, **kw: seen.update(kw))
    model = hunting_model
    args = dict(where=WHERE, values=(jnp.ones(3), jnp.ones(3)))
    batch.simulate_batch(model, None, 50.0, 0.1, **args)
    expect = batch.CPU_MEMBERS_PER_DEVICE * len(jax.devices()) if jax.devices()[0].platform == "cpu" else None
    assert seen["chunk_size"] == expect
    batch.simulate_batch(model, None, 50.0, 0.1, chunk_size=7, **args)
    assert seen["chunk_size"] == 7


def test_jr_simulate_is_the_subpackage_and_calls_simulate(hunting_model):
    """`jr.simulate` is the subpackage, callable as the function: ``jr.simulate.stack`` and
    ``jr.simulate.speed_sweep`` resolve, and a call is `simulate`'s (same checks, same signature)."""
    import inspect
    import types

    assert isinstance(jr.simulate, types.ModuleType) and callable(jr.simulate)
    assert jr.simulate.stack is stack and jr.simulate.speed_sweep is speed_sweep and jr.simulate.simulate is simulate
    assert inspect.signature(jr.simulate) == inspect.signature(simulate)
    with pytest.raises(ValueError, match="speed must be a finite scalar > 0"):
        jr.simulate(hunting_model, None, -1.0, 1.0)
