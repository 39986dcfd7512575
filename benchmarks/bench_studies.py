"""The two published study sizes end to end (issue 24), each beside the same study run design
by design (no vmap, the papers' sequential workflow), in the same process.

    python benchmarks/bench_studies.py [--quick] [--devices D] [--only nsga2|mdrm] [--sequential K]

(a) ``nsga2_5000x12_seconds``: [Li-yaw]'s NSGA-II of notebook 07 — Bo-Bo locomotive
    (`bobo_locomotive(layout)`), lateral model, six design variables (C_sx, K_sx, A_sx, K_px,
    K_py, C_sy), objectives −ζ of the least-damped mode at conicity 0.04 and 0.40 at 200 km/h,
    population 5000 × 12 generations, crossover 0.8 — for each yaw-damper layout OI, OO, SS,
    ASS (the layout is a static field: one compilation per layout, included in the time).
(b) ``mdrm_study_seconds``: [Bogie-GSA]'s M-DRM of notebook 11 — one-car vehicle
    (`jaxrail.design.bogie_gsa.gsa_vehicle`, 52 states, S1002/UIC60), the 13 modelled
    suspension parameters of the 14 (k_TR has no counterpart in the model), lognormal inputs,
    N = 12 Gauss–Hermite points (the paper's §5.3), the five operational scenarios OS1–OS5 as
    one population of 5 (13 · 12 + 1) = 785 runs, RK4 1 ms, records of `BogieGSAStudy`'s
    default length, compilation included; with its default warm start (``run_in="nominal"``,
    recorded in the JSON) the nominal's run-in (5 runs) is included and each record is
    settle_warm + the window; the results recorded before the warm start ran every record from
    the start of the track (``run_in="full"``).
(c) ``ratio_vs_sequential``: the sequential time / the batched time, per study.  The
    sequential time is **extrapolated** from K designs run one at a time (a jitted single-design
    objective, warm, no vmap) times the number of designs; the JSON says so
    (``sequential_extrapolated_from``).

``--quick`` (smoke test, writes bench_studies_quick.json): NSGA-II population 100 × 2 on OI and
OO, M-DRM of the first two parameters (k_px, c_px) with N = 2 points and 0.5 s windows (the
52-state model's compilation, twice — batched and single — dominates: well over a minute on
the shared 2-core machine).  ``--layouts OI`` and ``--mdrm-designs K`` time a part of the full
studies (K designs of the M-DRM population, scaled by the design count; the JSON says so).
Writes benchmarks/results/bench_studies.json; the machine load (1-min load average) is
recorded at the start and end of every section, since the 2-core machine is shared.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

from _cpu_devices import N_CPU_DEVICES  # noqa: E402,F401  (sets XLA_FLAGS before jax)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxrail as jr  # noqa: E402
from jaxrail import stability as st  # noqa: E402
from jaxrail.contact import ContactTable  # noqa: E402
from jaxrail.design import DesignSpace, Parameter, mdrm, nsga2  # noqa: E402
from jaxrail.design.bogie_gsa import (INDICES, SYMMETRIC_PARAMETERS, BogieGSAStudy, gsa_vehicle,  # noqa: E402
                                      lognormal_space)
from jaxrail.parallel import population_map  # noqa: E402

LAYOUTS = ("OI", "OO", "SS", "ASS")
SPEED = 200 / 3.6
CONICITIES = (0.04, 0.40)


def loadavg():
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


# ----------------------------------------------------------------------------- (a) NSGA-II
def li_yaw_problem(layout):
    """Notebook 07's problem for one layout: (space, single-design objective)."""
    p = jr.vehicles.bobo_locomotive(layout, angle_deg=4.0)
    base = jr.VehicleModel(p, ContactTable.from_conicity(0.04, r0=float(p.wheelset.radius), name="linear conicity"),
                           config="lateral")
    idx = st.lateral_indices(base)
    space = DesignSpace([
        Parameter("C_sx", lambda m: m.params.yaw_damper.damper.damping, 2e5, 2e6, log=True),
        Parameter("K_sx", lambda m: m.params.yaw_damper.damper.series_stiffness, 1e7, 5e7),
        Parameter("A_sx", lambda m: m.params.yaw_damper.angle, 0.0, np.radians(10.0)),
        Parameter("K_px", lambda m: m.params.primary.kx, 1e7, 1e8),
        Parameter("K_py", lambda m: m.params.primary.ky, 2e6, 1e7),
        Parameter("C_sy", lambda m: m.params.secondary.lateral_damper.damping, 1e4, 6e4),
    ])

    def one(u):
        m = space.apply(base, u)
        return -jnp.stack([st.min_damping_ratio(st.with_conicity(m, lam), SPEED, states=idx) for lam in CONICITIES])

    return space, one


def bench_nsga2(pop, gen, layouts, k_seq):
    out = {"population": pop, "generations": gen, "layouts": {}, "load_start": loadavg()}
    total, seq_total = 0.0, 0.0
    for layout in layouts:
        space, one = li_yaw_problem(layout)

        def objectives(u, one=one):
            return population_map(lambda _, ui: one(ui), None, u, chunk_size=pop, pad_to_chunk=True)

        t = time.perf_counter()
        res = nsga2(objectives, space.dimension, key=jax.random.key(1), population=pop, generations=gen,
                    crossover=0.8)
        wall = time.perf_counter() - t
        # sequential: one design at a time, warm
        single = jax.jit(one)
        u = np.asarray(space.sample(jax.random.key(2), k_seq + 1))
        t = time.perf_counter()
        jax.block_until_ready(single(jnp.asarray(u[0])))
        compile_seq = time.perf_counter() - t
        t = time.perf_counter()
        for i in range(1, k_seq + 1):
            jax.block_until_ready(single(jnp.asarray(u[i])))
        per = (time.perf_counter() - t) / k_seq
        seq = compile_seq + per * res.evaluations
        zeta = -np.asarray(res.pareto_objectives)
        out["layouts"][layout] = {"seconds": wall, "evaluations": int(res.evaluations),
                                  "front_size": int(len(zeta)), "zeta_low_max": float(zeta[:, 0].max()),
                                  "zeta_high_max": float(zeta[:, 1].max()),
                                  "sequential_s_per_design": per, "sequential_compile_s": compile_seq,
                                  "sequential_seconds_extrapolated": seq}
        total += wall
        seq_total += seq
        print(f"NSGA-II {layout}: {pop} x {gen}, {res.evaluations} designs in {wall:.1f} s; sequential "
              f"{per * 1e3:.1f} ms/design -> {seq:.0f} s (extrapolated from {k_seq})", flush=True)
    out.update(seconds=total, sequential_seconds=seq_total, ratio_vs_sequential=seq_total / total,
               sequential_extrapolated_from=f"{k_seq} designs per layout, run one at a time (warm jit), "
                                            "times the study's evaluations, plus the single-design compilation",
               load_end=loadavg())
    return out


# ----------------------------------------------------------------------------- (b) M-DRM
def bench_mdrm(n_points, t_body, k_seq, n_params=None, designs=None):
    """The M-DRM study; ``n_params``: only the first parameters of Table 5 (smoke test);
    ``designs``: time only the first ``designs`` of the d·N + 1 (the full population's time is
    then extrapolated linearly and the JSON says so)."""
    out = {"n_points": n_points, "t_body_s": t_body, "load_start": loadavg()}
    t0 = time.perf_counter()
    p = gsa_vehicle()
    model = jr.VehicleModel(p, jr.vehicles.default_contact(p))
    params = SYMMETRIC_PARAMETERS[:n_params] if n_params else SYMMETRIC_PARAMETERS
    space, cut = lognormal_space(model, params)
    study = BogieGSAStudy(model, space, params, t_body=t_body)
    n_designs = space.dimension * n_points + 1
    t = time.perf_counter()
    if designs is None or designs >= n_designs:
        res = mdrm(study, space, n_points=n_points, distribution="normal", sigma=study.sigma, cut=cut)
        total_indices = {nm: np.round(res.total[..., j], 4).tolist() for j, nm in enumerate(INDICES)}
        wall = time.perf_counter() - t
        timed = n_designs
    else:                                       # the first designs of mdrm's population (the cut, then cuts of x1, ...)
        nodes = np.polynomial.hermite_e.hermegauss(n_points)[0]
        U = np.repeat(np.asarray(cut)[None], designs, axis=0)
        for r in range(1, designs):
            U[r, (r - 1) // n_points] = 0.5 + study.sigma * nodes[(r - 1) % n_points]
        study(jnp.asarray(U))                   # compilation + run
        first = time.perf_counter() - t
        t = time.perf_counter()
        study(jnp.asarray(U))                   # run only
        run = time.perf_counter() - t
        timed = designs
        wall = (first - run) + run * n_designs / designs
        total_indices = None
        out["extrapolated_from_designs"] = (f"{designs} of {n_designs} designs (x 5 scenarios) run twice as one "
                                            f"population: first call {first:.1f} s (compilation + run), second "
                                            f"{run:.1f} s; seconds = compilation + run x {n_designs}/{designs}")
    setup = t - t0
    members = n_designs * len(study.scenarios)
    failed = int(np.sum(study.last_status != 0))
    print(f"M-DRM: {space.dimension} parameters x {n_points} points + 1 = {n_designs} designs x "
          f"{len(study.scenarios)} scenarios = {members} runs of {study.t_final:.2f} s in {wall:.1f} s "
          f"({members * study.t_final / wall:.1f} sim-s/s; {failed} failed runs; {timed} designs timed)", flush=True)
    # sequential: one run (one design, one scenario) at a time, warm
    from jaxrail.simulate import simulate

    warm = study.run_in == "nominal"          # the same run as the batched one: from the nominal's state

    def single_run(theta, j):
        m = study.apply(model, theta)
        tr = jax.tree.map(lambda x: x[j], study.tracks_warm if warm else study.tracks)
        x0 = jnp.asarray(study.warm_states()[j]) if warm else None
        # the speed as an array: a Python float per scenario would compile once per scenario
        return simulate(m, tr, jnp.asarray(study.speeds)[j], study.t_final, x0=x0, outputs=study.outputs,
                        saveat=study.saveat, save_states=False, dt=study.dt)

    theta0 = jnp.asarray(study.nominal)
    t = time.perf_counter()
    jax.block_until_ready(single_run(theta0, 0).status)
    compile_seq = time.perf_counter() - t
    t = time.perf_counter()
    for i in range(k_seq):       # design-by-design: the other designs, the same scenario as the warm-up
        jax.block_until_ready(single_run(theta0 * (1.0 + 0.01 * (i + 1)), 0).status)
    per = (time.perf_counter() - t) / k_seq
    seq = compile_seq + per * members
    out.update(seconds=wall, setup_seconds=setup, designs=int(n_designs), runs=members,
               t_final_s=study.t_final, run_in=study.run_in, settle_warm_s=study.settle_warm, dt_s=study.dt,
               failed_runs=failed,
               sim_seconds_per_second=members * study.t_final / wall,
               sequential_s_per_run=per, sequential_compile_s=compile_seq, sequential_seconds=seq,
               ratio_vs_sequential=seq / wall,
               sequential_extrapolated_from=f"{k_seq} runs one at a time (jaxrail.simulate, warm, no vmap, "
                                            "simulation only: the indices are not timed), times the study's runs, "
                                            "plus the single-run compilation",
               total_indices=total_indices,
               parameters=list(space.names), scenarios=list(study.scenarios), load_end=loadavg())
    print(f"M-DRM sequential: {per:.2f} s per run -> {seq:.0f} s (extrapolated from {k_seq}); ratio "
          f"{seq / wall:.1f}", flush=True)
    return out


def table(res):
    print("\n| study | size | batched [s] | sequential [s] | ratio | load start/end |")
    print("|---|---|---|---|---|---|")
    if "nsga2" in res:
        n = res["nsga2"]
        print(f"| NSGA-II [Li-yaw], {'/'.join(n['layouts'])} | {n['population']} x {n['generations']} | "
              f"{n['seconds']:.1f} | {n['sequential_seconds']:.0f} (extrap.) | {n['ratio_vs_sequential']:.1f} | "
              f"{n['load_start']:.1f}/{n['load_end']:.1f} |")
        for k, v in n["layouts"].items():
            print(f"|   {k} | {v['evaluations']} designs | {v['seconds']:.1f} | "
                  f"{v['sequential_seconds_extrapolated']:.0f} | {v['sequential_seconds_extrapolated'] / v['seconds']:.1f} |"
                  f" |")
    if "mdrm" in res:
        m = res["mdrm"]
        print(f"| M-DRM [Bogie-GSA], OS1-OS5 | {m['designs']} designs x 5 = {m['runs']} runs of {m['t_final_s']:.1f} s | "
              f"{m['seconds']:.1f} | {m['sequential_seconds']:.0f} (extrap.) | {m['ratio_vs_sequential']:.1f} | "
              f"{m['load_start']:.1f}/{m['load_end']:.1f} |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smoke test (see the module docstring)")
    ap.add_argument("--only", choices=("nsga2", "mdrm"), default=None)
    ap.add_argument("--sequential", type=int, default=None, help="designs/runs timed one at a time")
    ap.add_argument("--layouts", default=None, help="comma-separated subset of OI,OO,SS,ASS")
    ap.add_argument("--mdrm-designs", type=int, default=None,
                    help="time only this many of the M-DRM designs and extrapolate (the JSON says so)")
    ap.add_argument("--devices", type=int, default=None,
                    help="XLA:CPU devices (default: one per core; read by _cpu_devices at import)")
    a = ap.parse_args()
    t0 = time.perf_counter()
    res = {"machine": platform.platform(), "xla_flags": os.environ.get("XLA_FLAGS", ""),
           "cpu_count": os.cpu_count(), "n_devices": len(jax.devices()), "jax": jax.__version__,
           "dtype": str(jnp.result_type(float)), "quick": a.quick, "load_start": loadavg()}
    if a.only in (None, "nsga2"):
        pop, gen, layouts = (100, 2, LAYOUTS[:2]) if a.quick else (5000, 12, LAYOUTS)
        if a.layouts:
            layouts = tuple(a.layouts.split(","))
        res["nsga2"] = bench_nsga2(pop, gen, layouts, a.sequential or (5 if a.quick else 50))
        res["nsga2_5000x12_seconds"] = res["nsga2"]["seconds"]
        if len(layouts) < len(LAYOUTS):
            res["nsga2_note"] = (f"layouts timed: {', '.join(layouts)} (of {', '.join(LAYOUTS)}); each layout is its own "
                                 "compilation and the same number of designs")
    if a.only in (None, "mdrm"):
        n_points, t_body, n_params = (2, 0.5, 2) if a.quick else (12, 5.0, None)
        res["mdrm"] = bench_mdrm(n_points, t_body, a.sequential or (1 if a.quick else 3), n_params, a.mdrm_designs)
        res["mdrm_study_seconds"] = res["mdrm"]["seconds"]
    res["ratio_vs_sequential"] = {k: res[k]["ratio_vs_sequential"] for k in ("nsga2", "mdrm") if k in res}
    res["load_end"] = loadavg()
    res["wall_s"] = time.perf_counter() - t0
    table(res)
    name = "bench_studies_quick.json" if a.quick else "bench_studies.json"
    path = os.path.join(os.path.dirname(__file__), "results", name)
    with open(path, "w") as f:
        json.dump(res, f, indent=2)
    print(f"wrote {path} ({res['wall_s']:.0f} s in all)")


if __name__ == "__main__":
    main()
