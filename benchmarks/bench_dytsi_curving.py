"""Steady curving of the DYTSI Cooperrider car on R1600 m: where its stability is lost and
regained, by the peer's own method (a stepped speed sweep) and by continuation.

    python benchmarks/bench_dytsi_curving.py [--quick] [--dv 1.0] [--t-step 15.0]

The peer's input ``inputBifurcation-Cooperrider-1600m.xml`` (shared/data/peer-dytsi/) runs
the car into the R1600 m, 0.0734 rad curve over a 20 s transition and then sweeps the speed
20 -> 160 m/s in 0.5 m/s steps, 15 s per speed, each run from the last one's end.  Here:

(a) a run through the transition at the first speed (27.5 s, `jr.track.dytsi_curve`);
(b) ``up``: `jaxrail.simulate.speed_sweep` over the curve's body (a constant-radius curve
    along every run), v_min -> v_max in ``--dv`` steps, ``--t-step`` s each, RK4 1 ms;
(c) ``down``: the same back to v_min, from the end state of the up sweep's last successful run
    (a run whose wheel load falls to zero, status CONTACT_LOST, ends a sweep);
(d) ``branch``: the steady-curving equilibrium continued in speed from v_min
    (`stability.equilibrium` from (a)'s end, then `nonlinear.equilibrium_branch`): its Hopf
    crossings (the least-damped complex pair) and its fold.
Per sweep: the speeds where the car leaves the steady state (largest wheelset amplitude
over the last 5 s above 0.5 mm) and returns to it, and the simulated seconds per wall
second.  Writes benchmarks/results/bench_dytsi_curving[_quick].json; records the load.
``--quick``: 44 -> 50 m/s in 2 m/s steps, 4 s per speed, a 60-point branch (about a minute).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

import jaxrail as jr
from jaxrail.simulate import simulate, speed_sweep
from jaxrail.stability import nonlinear as nl

RSGEO = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "peer-dytsi" / "RSGEO_1o40.dat"
THRESHOLD = 5e-4


def _sweep(model, speeds, t_step, x0, body, tail):
    t = time.perf_counter()
    sw = speed_sweep(model, speeds, t_step, x0=x0, track=body, tail=tail, dt=1e-3)
    wall = time.perf_counter() - t
    return sw, dict(speeds=np.asarray(sw.speeds).tolist(), amplitude_mm=(np.asarray(sw.amplitude) * 1e3).round(4).tolist(),
                    mean_mm=(np.asarray(sw.mean) * 1e3).round(3).tolist(), status=np.asarray(sw.status).tolist(),
                    changes=sw.changes(THRESHOLD), wall_s=wall, sim_s_per_s=len(speeds) * t_step / wall)


def _branch(model, body, x_start, v0, v1, n_points):
    t = time.perf_counter()
    br = nl.equilibrium_branch(nl.SpeedField(model, body), v0, v1, x0=x_start, n_points=n_points,
                               amplitude_state="wheelset0.y", h0=0.5, h_max=8.0)
    wall = time.perf_counter() - t
    n = int(br.count)
    P, ev, lam = np.asarray(br.parameter)[:n], np.asarray(br.events)[:n], np.asarray(br.multipliers)[:n]

    def least_damped(l):
        c = l[np.imag(l) > 1e-9]
        z = -np.real(c) / np.abs(c)
        j = int(np.argmin(z))
        return float(z[j]), float(np.imag(c[j]) / (2 * np.pi))

    hopf, fold = [], None
    for k in range(n - 1):
        if ev[k] & nl.EVENT_HOPF:
            (z0, f0), (z1, f1) = least_damped(lam[k]), least_damped(lam[k + 1])
            v = P[k] + (P[k + 1] - P[k]) * z0 / (z0 - z1)          # linear in zeta
            # the frequency of the pair on the unstable side (the least-damped pair on the
            # stable side can be another mode, e.g. the frames' undamped pitch)
            hopf.append(dict(speed=float(v), frequency_hz=f1 if z1 < z0 else f0,
                             kind="lost" if z1 < z0 else "regained"))
        if ev[k] & nl.EVENT_FOLD:
            fold = float(max(P[k], P[k + 1]))
            break
    return dict(status=int(br.status), points=n, hopf=hopf, fold_speed=fold, wall_s=wall)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--dv", type=float, default=None)
    ap.add_argument("--t-step", type=float, default=None)
    ap.add_argument("--v-min", type=float, default=None)
    ap.add_argument("--v-max", type=float, default=None)
    a = ap.parse_args()
    v_min = a.v_min or (44.0 if a.quick else 20.0)
    v_max = a.v_max or (50.0 if a.quick else 90.0)
    dv = a.dv or (2.0 if a.quick else 1.0)
    t_step = a.t_step or (4.0 if a.quick else 15.0)
    tail = min(5.0, t_step / 2)
    load0 = os.getloadavg()
    t_all = time.perf_counter()
    table = jr.contact.load_rsgeo(RSGEO)
    model = jr.vehicles.dytsi_cooperrider(table)
    radius, phi, _ = jr.track.scenarios.DYTSI_CURVE
    body = jr.track.curve(radius, cant_angle=phi, length=40000.0, transition=200.0, direction="right", start=-20200.0)
    t = time.perf_counter()
    into = simulate(model, jr.track.dytsi_curve(v_min).track, v_min, 27.5, dt=1e-3, saveat=0.5)
    t_into = time.perf_counter() - t
    up_speeds = np.arange(v_min, v_max + 1e-9, dv)
    up, up_rec = _sweep(model, up_speeds, t_step, into.ys[-1], body, tail)
    ok = np.flatnonzero(np.asarray(up.status) == 0)          # the up sweep ends at a failed run (e.g.
    last = int(ok[-1])                                        # contact lost: inner wheels unloaded)
    down, down_rec = _sweep(model, up_speeds[:last + 1][::-1], t_step, up.final_state[last], body, tail)
    eq = jr.stability.equilibrium(model, args=model.inputs(v_min, body), x0=into.ys[-1], max_steps=100)
    branch = _branch(model, body, eq.x, v_min, v_max, 60 if a.quick else 400)
    branch.update(start_residual=float(eq.residual), start_status=int(eq.status))
    res = dict(machine=platform.platform(), cpu_count=os.cpu_count(), jax=jax.__version__, quick=a.quick,
               load_start=load0[0], model="DYTSI Cooperrider car (46 states), RSGEO 1:40, SHE creep, mu 0.15",
               curve="R1600 m, cant 0.0734 rad (DYTSI_CURVE), body as a constant-radius curve",
               t_step=t_step, dv=dv, tail=tail, threshold_m=THRESHOLD, transition_run_s=t_into,
               up=up_rec, down=down_rec, branch=branch, wall_s=time.perf_counter() - t_all, load_end=os.getloadavg()[0])
    out = Path(__file__).parent / "results" / ("bench_dytsi_curving_quick.json" if a.quick else "bench_dytsi_curving.json")
    out.write_text(json.dumps(res, indent=1))
    print(f"{'item':44s} {'result':>40s}")
    print(f"{'up sweep: changes':44s} {str(up_rec['changes']):>40s}")
    print(f"{'down sweep: changes':44s} {str(down_rec['changes']):>40s}")
    print(f"{'branch: Hopf crossings [m/s]':44s} {str([round(h['speed'], 2) for h in branch['hopf']]):>40s}")
    print(f"{'branch: fold [m/s]':44s} {str(branch['fold_speed']):>40s}")
    print(f"{'sweep sim-s per wall-s (up, down)':44s} {up_rec['sim_s_per_s']:19.2f} {down_rec['sim_s_per_s']:20.2f}")
    print(f"{'branch wall [s] (with compile)':44s} {branch['wall_s']:40.1f}")
    print(f"load {load0[0]:.2f} -> {res['load_end']:.2f}; wrote {out}")


if __name__ == "__main__":
    main()
