"""Throughput of jaxrail.simulate / simulate_batch (issue 5).

Full high-speed car (config "full", 52 states), Polach creep, S1002/UIC60 table, German-low
irregularities, 300 km/h.  Throughput = simulated seconds x designs per wall second (after
compilation).  Baseline: scipy.integrate.solve_ivp (RK45, rtol 1e-6, atol 1e-8) on the same
jitted rhs for one design.  The same batches run again with ``kinematics="small_angle"``
(``fixed_fast``, ``throughput_fast_batch256``/``1024``, their speed-up and the RMS difference
of the first member's frame acceleration from the exact run; ``compile_seconds`` of the
first batch for both).  Writes benchmarks/results/bench_simulate.json.
``--quick`` (under a minute on 2 cores, mostly compilation): one design (batch 1) against
scipy, 0.1 s simulated, no population, adaptive or float32 rows (each population size is
another ~25 s compilation); writes bench_simulate_quick.json.

    python benchmarks/bench_simulate.py [--quick] [--batches 1 64 256 1024] [--t-sim 0.5]
                                        [--float32-batches 256] [--devices D]

The populations run through `simulate_batch`, sharded over D XLA:CPU devices (default: one
per core, see benchmarks/_cpu_devices.py); batch 1 and the scipy baseline use one design.

The float32 rows run in a subprocess with JAXRAIL_X64=0 (the dtype is process-wide); they
are stored under "float32" with their largest deviation from the float64 run of the same
batch (first member, frame ay).  The machine load (os.getloadavg) is recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

from _cpu_devices import N_CPU_DEVICES  # noqa: F401  (sets XLA_FLAGS before jax)

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxrail as jr
from jaxrail.simulate import simulate_batch, simulate
from jaxrail.vehicle.presets import default_contact, high_speed_car

OUTS = ("carbody_front_ay", "frame0_ay_axle0", "wheelset0_y")
WHERE = lambda m: m.params.yaw_damper.damper.damping  # noqa: E731


def _setup(kinematics="exact"):
    p = high_speed_car()
    model = jr.VehicleModel(p, default_contact(p), config="full", kinematics=kinematics)
    track = jr.track.straight(irregularity=jr.track.irregularity("german-low", 3000.0, seed=0))
    return model, track


def _batch(model, track, n, t_sim, **kw):
    vals = jnp.linspace(2e6, 6e6, n)
    if n < len(jax.devices()):
        kw.setdefault("devices", jax.devices()[:1])   # a lone design runs on one device
    args = dict(where=WHERE, values=vals, s0=50.0, outputs=OUTS, save_states=False, **kw)
    t = time.perf_counter()
    simulate_batch(model, track, 300 / 3.6, t_sim, **args)
    compile_s = time.perf_counter() - t
    t = time.perf_counter()
    sol = simulate_batch(model, track, 300 / 3.6, t_sim, **args)
    run = time.perf_counter() - t
    return dict(batch=n, wall_s=run, first_call_s=compile_s, throughput=n * t_sim / run,
                ok=int(np.sum(np.asarray(sol.status) == 0)), steps_max=int(np.max(np.asarray(sol.num_steps))),
                frame_ay_member0=np.asarray(sol.signal("frame0_ay_axle0"))[0].tolist())


def _scipy(model, track, t_sim):
    from scipy.integrate import solve_ivp

    args = model.inputs(300 / 3.6, track, 50.0)
    f = eqx.filter_jit(lambda t, x, m, a: m.rhs(t, x, a))
    x0 = np.asarray(model.equilibrium_state(args))
    f(0.0, jnp.asarray(x0), model, args).block_until_ready()
    fun = lambda t, x: np.asarray(f(t, jnp.asarray(x), model, args))  # noqa: E731
    t = time.perf_counter()
    r = solve_ivp(fun, (0.0, t_sim), x0, method="RK45", rtol=1e-6, atol=1e-8)
    run = time.perf_counter() - t
    return dict(wall_s=run, throughput=t_sim / run, nfev=int(r.nfev), success=bool(r.success))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smoke run under a minute (see the module docstring)")
    ap.add_argument("--batches", type=int, nargs="*", default=None)
    ap.add_argument("--t-sim", type=float, default=None)
    ap.add_argument("--adaptive-batches", type=int, nargs="*", default=None)
    ap.add_argument("--float32-batches", type=int, nargs="*", default=None)
    ap.add_argument("--devices", type=int, default=None,
                    help="XLA:CPU devices (default: one per core; read by _cpu_devices at import)")
    ap.add_argument("--child-float32", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child_float32:
        model, track = _setup()
        rows = [_batch(model, track, n, a.t_sim) for n in a.batches]
        print("JSON" + json.dumps(dict(dtype=str(jnp.result_type(float)), fixed=rows)))
        return
    batches = a.batches or ([1] if a.quick else [1, 64, 256, 1024])
    ad_batches = a.adaptive_batches if a.adaptive_batches is not None else ([] if a.quick else [1, 64])
    t_sim = a.t_sim or (0.1 if a.quick else 0.5)
    model, track = _setup()
    dev = jax.devices()[0]
    res = dict(device=f"{dev.platform}:{dev.device_kind}", n_devices=len(jax.devices()), t_sim=t_sim,
               dt=2e-3, loadavg_start=os.getloadavg(),
               model="high_speed_car full (52 states), Polach, S1002/UIC60, German low, 300 km/h",
               fixed=[], adaptive=[])
    print(f"device {res['device']} x{res['n_devices']}, simulated {t_sim} s per design")
    print(f"{'solver':>22s} {'batch':>6s} {'wall [s]':>9s} {'design*sim-s/s':>15s} {'ok':>5s}")
    for n in batches:
        r = _batch(model, track, n, t_sim)
        res["fixed"].append(r)
        print(f"{'RK4 dt=2ms (default)':>22s} {n:6d} {r['wall_s']:9.2f} {r['throughput']:15.2f} {r['ok']:5d}", flush=True)
    # the small-angle kinematics (kinematics="small_angle"), same track, batches and solver
    fast, _ = _setup("small_angle")
    res["fixed_fast"] = []
    for n in batches:
        r = _batch(fast, track, n, t_sim)
        ref = next(q for q in res["fixed"] if q["batch"] == n)
        a64, af = np.asarray(ref["frame_ay_member0"]), np.asarray(r["frame_ay_member0"])
        r["rms_rel_diff_frame_ay_vs_exact"] = float(np.sqrt(np.mean((af - a64) ** 2) / np.mean(a64 ** 2)))
        r["speedup_vs_exact"] = r["throughput"] / ref["throughput"]
        res["fixed_fast"].append(r)
        print(f"{'RK4 2ms small-angle':>22s} {n:6d} {r['wall_s']:9.2f} {r['throughput']:15.2f} {r['ok']:5d}"
              f"  ({r['speedup_vs_exact']:.2f}x, frame ay rms diff {r['rms_rel_diff_frame_ay_vs_exact']:.1e})",
              flush=True)
    for n in ad_batches:
        r = _batch(model, track, n, t_sim, solver="dopri5", rtol=1e-6, atol=1e-8)
        res["adaptive"].append(r)
        print(f"{'Dopri5 1e-6/1e-8':>22s} {n:6d} {r['wall_s']:9.2f} {r['throughput']:15.2f} {r['ok']:5d}", flush=True)
    f32 = a.float32_batches if a.float32_batches is not None else ([] if a.quick else [256])
    if f32:
        env = dict(os.environ, JAXRAIL_X64="0")
        cmd = [sys.executable, __file__, "--child-float32", "--t-sim", str(t_sim), "--batches", *map(str, f32)]
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
        child = json.loads([ln for ln in out.splitlines() if ln.startswith("JSON")][0][4:])
        for r in child["fixed"]:
            ref = next((q for q in res["fixed"] if q["batch"] == r["batch"]), None)
            if ref is not None:
                a64, a32 = np.asarray(ref["frame_ay_member0"]), np.asarray(r["frame_ay_member0"])
                r["max_abs_dev_frame_ay_vs_f64"] = float(np.max(np.abs(a32 - a64)))
                r["rms_frame_ay_f64"] = float(np.sqrt(np.mean(a64 ** 2)))
            print(f"{'RK4 2ms float32':>22s} {r['batch']:6d} {r['wall_s']:9.2f} {r['throughput']:15.2f} {r['ok']:5d}",
                  flush=True)
        res["float32"] = child
    sc = _scipy(model, track, t_sim)
    res["scipy_rk45"] = sc
    print(f"{'scipy RK45 1e-6/1e-8':>22s} {1:6d} {sc['wall_s']:9.2f} {sc['throughput']:15.2f}")
    one = next(r for r in res["fixed"] if r["batch"] == 1)
    res["ratio_vs_scipy_per_design"] = one["throughput"] / sc["throughput"]
    best = max(res["fixed"], key=lambda r: r["throughput"])
    res["ratio_vs_scipy_best_batch"] = best["throughput"] / sc["throughput"]
    for n in (256, 1024):
        hit = [r for r in res["fixed"] if r["batch"] == n]
        res[f"throughput_batch{n}"] = hit[0]["throughput"] if hit else None
        hit = [r for r in res["fixed_fast"] if r["batch"] == n]
        res[f"throughput_fast_batch{n}"] = hit[0]["throughput"] if hit else None
    res["compile_seconds"] = {"exact": res["fixed"][0]["first_call_s"] - res["fixed"][0]["wall_s"],
                              "small_angle": res["fixed_fast"][0]["first_call_s"] - res["fixed_fast"][0]["wall_s"]}
    res["peak_rss_MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    res["loadavg_end"] = os.getloadavg()
    if dev.platform == "gpu":
        r = _batch(model, track, 16384, t_sim, chunk_size=16384)
        res["gpu_batch16384"] = r
        print(f"GPU batch 16384: {r['throughput']:.1f} design*sim-s/s")
    print(f"ratio vs scipy per design (batch 1): {res['ratio_vs_scipy_per_design']:.2f}; best batch: "
          f"{res['ratio_vs_scipy_best_batch']:.2f}; peak RSS {res['peak_rss_MB']:.0f} MB")
    out = Path(__file__).parent / "results" / ("bench_simulate_quick.json" if a.quick else "bench_simulate.json")
    for r in res["fixed"] + res["fixed_fast"] + res["adaptive"] + res.get("float32", {}).get("fixed", []):
        r.pop("frame_ay_member0", None)
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
