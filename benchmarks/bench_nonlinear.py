"""Nonlinear stability: one bifurcation diagram by continuation, beside brute force.

    python benchmarks/bench_nonlinear.py [--quick] [--points K] [--steps S]

Model: ``VehicleModel(high_speed_car(), default_contact(...), creep=Polach(), config="lateral")``
(S1002 on UIC60 1:40, 40 states).  All in one process:

(a) ``diagram_seconds``: `nonlinear_critical_speed` after compilation — the Hopf point
    (`critical_speed`), l₁, the cycle branch from the Hopf point with its Floquet
    multipliers, events and refined folds (first call = compile + run, second = run);
(b) brute force: constant-speed `simulate` runs at the branch's distinct speeds (the same
    speed resolution), each started on the large cycle's state and run ``--t-final``
    seconds, batched as one `simulate_batch` (RK4 at the default step);
    ``ratio_vs_bruteforce`` = brute-force seconds / diagram seconds (both after compile);
(c) ``fold_speeds_per_s``: `nonlinear_critical_speed` under `jax.vmap` over a population
    of yaw-damper dampings (``--designs``), after compilation.
Writes benchmarks/results/bench_nonlinear[_quick].json and prints a table; records the
machine load (the machine is shared).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxrail as jr
from jaxrail.stability import nonlinear as nl


def _timed(fn):
    t = time.perf_counter()
    out = jax.block_until_ready(fn())
    return out, time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--points", type=int, default=None)
    ap.add_argument("--steps", type=int, default=64)
    ap.add_argument("--designs", type=int, default=None)
    ap.add_argument("--t-final", type=float, default=None)
    a = ap.parse_args()
    points = a.points or (14 if a.quick else 40)
    designs = a.designs or (2 if a.quick else 64)
    t_final = a.t_final or (2.0 if a.quick else 10.0)
    load0 = os.getloadavg()
    veh = jr.vehicles.high_speed_car()
    model = jr.VehicleModel(veh, jr.vehicles.default_contact(veh), creep=jr.contact.Polach(), config="lateral")
    kw = dict(bracket=(100.0, 400.0), n_points=points, steps=a.steps, amplitude_limit=0.0095,
              amplitude_state="wheelset0.y")
    run = lambda m: nl.nonlinear_critical_speed(m, **kw)
    res, t_first = _timed(lambda: run(model))
    res, t_diagram = _timed(lambda: run(model))
    br = res.branch
    n = int(br.count)
    print(res)
    print(br)
    speeds = np.unique(np.round(np.asarray(br.parameter)[:n], 3))
    # brute force at the same speeds, started on the largest cycle's state
    x_big = jnp.asarray(br.states)[n - 1]
    bf = lambda: jr.simulate_batch(model, jr.track.straight(), jnp.asarray(speeds), t_final, speed_batched=True,
                                   x0=x_big, outputs=("wheelset0_y",), save_states=False, saveat=0.01)
    sols, t_bf_first = _timed(bf)
    sols, t_bf = _timed(bf)
    y = np.asarray(sols.outputs["wheelset0_y"])
    bf_amp = 0.5 * (y[:, -100:].max(axis=1) - y[:, -100:].min(axis=1))
    # population of designs
    dampings = jnp.linspace(0.8, 1.2, designs) * veh.yaw_damper.damper.damping
    pop = lambda c: nl.nonlinear_critical_speed(eqx.tree_at(lambda m: m.params.yaw_damper.damper.damping, model, c),
                                                **kw).speed
    vpop = jax.jit(jax.vmap(pop))
    vs, t_pop_first = _timed(lambda: vpop(dampings))
    vs, t_pop = _timed(lambda: vpop(dampings))
    load1 = os.getloadavg()
    out = {
        "diagram_seconds": t_diagram, "diagram_first_call_seconds": t_first,
        "bruteforce_seconds": t_bf, "bruteforce_first_call_seconds": t_bf_first,
        "ratio_vs_bruteforce": t_bf / t_diagram, "fold_speeds_per_s": designs / t_pop,
        "population_first_call_seconds": t_pop_first, "designs": designs, "branch_points": n,
        "bruteforce_speeds": int(speeds.size), "bruteforce_t_final": t_final,
        "nonlinear_critical_speed": float(res.speed), "hopf_speed": float(res.hopf_speed),
        "status": int(res.status), "lyapunov": float(res.lyapunov), "subcritical": bool(res.subcritical),
        "fold_speeds_population": np.asarray(vs).tolist(),
        "branch": {"speed": np.asarray(br.parameter)[:n].tolist(), "amplitude_m": np.asarray(br.amplitude)[:n].tolist(),
                   "frequency_hz": (1 / np.asarray(br.period)[:n]).tolist(), "stable": np.asarray(br.stable)[:n].tolist()},
        "bruteforce_amplitude_m": bf_amp.tolist(), "bruteforce_speed": speeds.tolist(),
        "load_before": load0, "load_after": load1, "machine": platform.machine(), "cpus": os.cpu_count(),
        "quick": a.quick, "steps": a.steps,
    }
    print(f"{'quantity':<34}{'value':>14}")
    for k in ("diagram_seconds", "diagram_first_call_seconds", "bruteforce_seconds", "ratio_vs_bruteforce",
              "fold_speeds_per_s", "population_first_call_seconds", "nonlinear_critical_speed", "hopf_speed"):
        print(f"{k:<34}{out[k]:>14.4g}")
    print(f"load average before/after: {load0} / {load1}")
    os.makedirs(os.path.join(os.path.dirname(__file__), "results"), exist_ok=True)
    path = os.path.join(os.path.dirname(__file__), "results", f"bench_nonlinear{'_quick' if a.quick else ''}.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
    print("wrote", path)


if __name__ == "__main__":
    main()
