"""Compile time: what a new user waits for before the first result.

    python benchmarks/bench_compile.py [--quick] [--demo | --no-demo] [--entries a,b]

Each entry runs in a fresh Python process with the persistent compilation cache off
(``JAXRAIL_CACHE=0``, no ``JAX_COMPILATION_CACHE_DIR``), so its numbers are a cold compile:

- ``contact.geometry``: S1002 with hollow wear (depth the argument) on UIC60 1:40, 401 points
  (121 with --quick);
- ``VehicleModel.rhs``: the full high-speed car (52 states, S1002/UIC60, Polach), one rhs call;
- ``simulate``: the lateral high-speed car on a linear table (C3 0.18), German low, 300 km/h,
  0.2 s with the default RK4 step (the full car without --quick);
- ``stability.critical_speed``: the lateral car, bracket 20-400 m/s (the model the argument);
- ``stability.modes``: the lateral car at a speed (the argument);
- ``design.nsga2``: one generation of NSGA-II on the lateral car's min damping ratio at two
  conicities (population 16; 32 without --quick), first call minus second call;
- ``metrics.evaluate``: `default_spec` on a 4-member batch of 10 s synthetic signals at 200 Hz,
  first call minus second call.

For the jittable entries ``compile_seconds.<entry>`` is the ahead-of-time
``jax.jit(f).lower(*args).compile()`` wall time (lowering included, tracing too) and
``jaxpr_eqns.<entry>`` the equation count of ``jax.make_jaxpr(f)`` summed over every nested
jaxpr; for the two Python-driven entries it is the first call's wall time minus the second's.

``demo_first_s`` / ``demo_second_s``: wall time of two ``jaxrail demo --quick`` runs in fresh
processes sharing one new cache folder (the library's default cache, moved there with
``JAXRAIL_CACHE_DIR``); on by default, off with --quick unless --demo is given.

The vehicle entries use the default small-angle kinematics; ``--exact-too`` runs them again
with ``kinematics="exact"`` (keys ``compile_seconds_exact.<entry>``).

Prints a table and writes benchmarks/results/bench_compile.json (bench_compile_quick.json with
--quick), with the load average before and after each entry (the machine may be shared).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "results"
ENTRIES = ("contact.geometry", "VehicleModel.rhs", "simulate", "stability.critical_speed", "stability.modes",
           "design.nsga2", "metrics.evaluate")


def count_eqns(jaxpr) -> int:
    """Equations of a (closed) jaxpr, summed over every nested jaxpr (scan/while/cond/pjit bodies)."""
    from jax.extend.core import ClosedJaxpr, Jaxpr

    jaxpr = getattr(jaxpr, "jaxpr", jaxpr)
    n = 0
    for eqn in jaxpr.eqns:
        n += 1
        for v in eqn.params.values():
            for sub in (v if isinstance(v, (tuple, list)) else (v,)):
                if isinstance(sub, (Jaxpr, ClosedJaxpr)):
                    n += count_eqns(sub)
    return n


VEHICLE_ENTRIES = ("VehicleModel.rhs", "simulate", "stability.critical_speed", "stability.modes", "design.nsga2")


def _kinematics() -> str:
    """The `VehicleModel` kinematics of this child process (--exact-too runs the exact one)."""
    return os.environ.get("BENCH_COMPILE_KINEMATICS", "small_angle")


def _lateral_car(lam: float = 0.18):
    import jaxrail as jr

    p = jr.vehicles.high_speed_car()
    table = jr.contact.ContactTable.from_conicity(lam, r0=float(p.wheelset.radius), name="linear conicity")
    return jr.VehicleModel(p, table, config="lateral", kinematics=_kinematics())


def _full_car():
    import jaxrail as jr

    p = jr.vehicles.high_speed_car()
    return jr.VehicleModel(p, jr.vehicles.default_contact(p), creep=jr.contact.Polach(), kinematics=_kinematics())


def _jittable(entry: str, quick: bool):
    """(function, example arguments) of a jittable entry."""
    import jax.numpy as jnp

    import jaxrail as jr
    from jaxrail import stability as st

    if entry == "contact.geometry":
        wheel, rail = jr.contact.s1002(), jr.contact.uic60()
        n = 121 if quick else 401
        return (lambda d: jr.contact.geometry(jr.contact.hollow_wear(wheel, d, 0.04, 0.003), rail, n=n)), \
            (jnp.asarray(0.5e-3),)
    if entry == "VehicleModel.rhs":
        model = _full_car()
        args = model.inputs(300 / 3.6)
        return (lambda x: model.rhs(0.0, x, args)), (model.equilibrium_state(args),)
    if entry == "simulate":
        model = _lateral_car() if quick else _full_car()
        trk = jr.track.straight(irregularity=jr.track.irregularity("german-low", 400.0, seed=0))
        return (lambda v: jr.simulate(model, trk, v, 0.2, s0=30.0)), (jnp.asarray(300 / 3.6),)
    if entry == "stability.critical_speed":
        import equinox as eqx

        model = _lateral_car()
        dyn, static = eqx.partition(model, eqx.is_array)
        return (lambda d: st.critical_speed(eqx.combine(d, static), bracket=(20.0, 400.0))), (dyn,)
    if entry == "stability.modes":
        model = _lateral_car()
        return (lambda v: st.modes(model, speed=v)), (jnp.asarray(300 / 3.6),)
    raise KeyError(entry)


def _python_driven(entry: str, quick: bool):
    """A zero-argument callable whose first call compiles (first minus second call is the compile)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxrail as jr

    if entry == "design.nsga2":
        from jaxrail.design import DesignSpace, Parameter, nsga2

        m = _lateral_car()
        space = DesignSpace([Parameter("C_sx", lambda q: q.params.yaw_damper.damper.damping, 2e5, 2e6, log=True),
                             Parameter("K_px", lambda q: q.params.primary.kx, 1e7, 1e8)])
        zeta = lambda q: jnp.stack([jr.stability.min_damping_ratio(jr.stability.with_conicity(q, c), 200 / 3.6)  # noqa: E731
                                    for c in (0.04, 0.40)])
        objectives = jax.jit(jax.vmap(lambda u: -zeta(space.apply(m, u))))
        pop = 16 if quick else 32
        return lambda: jax.block_until_ready(nsga2(objectives, 2, key=jax.random.key(0), population=pop,
                                                   generations=1).pareto_objectives)
    if entry == "metrics.evaluate":
        from jaxrail.metrics.evaluate import default_spec, evaluate

        class Synthetic:
            """Duck-typed solution: ts and signal(name) (4 members, 10 s at 200 Hz)."""

            ts = jnp.arange(2000) * 0.005

            def signal(self, name):
                seed = sum(map(ord, name))
                x = np.random.default_rng(seed).standard_normal((4, self.ts.size))
                return jnp.asarray(x * (1e4 if name.endswith(("_Y", "_Q")) else 1.0)
                                   + (7e4 if name.endswith("_Q") else 0.0))

        spec = default_spec(speed=300 / 3.6, static_wheel_load=7e4, bogie_mass=2500.0, f0=3.5)
        return lambda: jax.block_until_ready(jax.tree.leaves(evaluate(Synthetic(), spec)))
    raise KeyError(entry)


def run_entry(entry: str, quick: bool) -> dict:
    """Measure one entry in this process (called in a fresh subprocess by `main`)."""
    import jax

    import jaxrail  # noqa: F401  (float64)

    t0 = time.perf_counter()
    if entry in ("design.nsga2", "metrics.evaluate"):
        fn = _python_driven(entry, quick)
        setup = time.perf_counter() - t0
        t1 = time.perf_counter()
        fn()
        first = time.perf_counter() - t1
        t2 = time.perf_counter()
        fn()
        second = time.perf_counter() - t2
        # a second call that is not faster means the entry compiles again on every call: no compile
        # time can be separated (reported as None with that note)
        again = second >= 0.8 * first
        return {"method": "first call - second call", "setup_s": setup, "first_s": first, "second_s": second,
                "compile_s": None if again else first - second, "eqns": None,
                "note": "compiles again on every call (second call not faster)" if again else ""}
    f, args = _jittable(entry, quick)
    setup = time.perf_counter() - t0
    eqns = count_eqns(jax.make_jaxpr(f)(*args))
    t1 = time.perf_counter()
    lowered = jax.jit(f).lower(*args)
    t2 = time.perf_counter()
    compiled = lowered.compile()
    t3 = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    run = time.perf_counter() - t3
    return {"method": "aot lower+compile", "setup_s": setup, "lower_s": t2 - t1, "xla_compile_s": t3 - t2,
            "compile_s": t3 - t1, "run_s": run, "eqns": eqns}


def _env(cache: str | None, kinematics: str = "small_angle") -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", "JAXRAIL_CACHE_DIR")}
    env["BENCH_COMPILE_KINEMATICS"] = kinematics
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    if cache is None:
        env["JAXRAIL_CACHE"] = "0"
    else:
        env["JAXRAIL_CACHE"], env["JAXRAIL_CACHE_DIR"] = "1", cache
    return env


def _fresh(entry: str, quick: bool, cache: str | None = None, kinematics: str = "small_angle") -> dict:
    cmd = [sys.executable, __file__, "--child", entry] + (["--quick"] if quick else [])
    load0 = os.getloadavg()[0]
    res = subprocess.run(cmd, env=_env(cache, kinematics), capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"{entry} failed:\n{res.stderr[-3000:]}")
    out = json.loads(res.stdout.strip().splitlines()[-1])
    out["load_before"], out["load_after"] = load0, os.getloadavg()[0]
    return out


def _demo_twice() -> dict:
    """Wall time of two `jaxrail demo --quick` processes sharing one new cache folder."""
    times = []
    with tempfile.TemporaryDirectory(prefix="bench-compile-") as tmp:
        env = _env(str(Path(tmp) / "xla"))
        for i in range(2):
            t0 = time.perf_counter()
            res = subprocess.run([sys.executable, "-m", "jaxrail.cli", "demo", "--quick", "--out",
                                  str(Path(tmp) / f"out{i}")], env=env, capture_output=True, text=True)
            if res.returncode != 0:
                raise RuntimeError(f"demo failed:\n{res.stderr[-3000:]}")
            times.append(time.perf_counter() - t0)
        same = (Path(tmp) / "out0" / "summary.json").read_text() == (Path(tmp) / "out1" / "summary.json").read_text()
    return {"demo_first_s": times[0], "demo_second_s": times[1], "demo_summary_identical": same}


def _record(result: dict, entry: str, r: dict, suffix: str, label: str) -> None:
    """Store ``compile_seconds{suffix}.<entry>`` and ``jaxpr_eqns{suffix}.<entry>``; print the row."""
    result[f"compile_seconds{suffix}.{entry}"] = r["compile_s"]
    result[f"jaxpr_eqns{suffix}.{entry}"] = r["eqns"]
    eq = "-" if r["eqns"] is None else str(r["eqns"])
    cs = "-" if r["compile_s"] is None else f"{r['compile_s']:.1f}"
    print(f"{label:26s} {cs:>11s} {eq:>10s} {r['method']:>26s} "
          f"{r['load_before']:4.1f}/{r['load_after']:<4.1f} {r.get('note', '')}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes (lateral car for simulate), no demo")
    ap.add_argument("--demo", action=argparse.BooleanOptionalAction, default=None,
                    help="also time two `jaxrail demo --quick` runs (default: on without --quick)")
    ap.add_argument("--entries", default=",".join(ENTRIES), help="comma-separated subset of " + ", ".join(ENTRIES))
    ap.add_argument("--cached", action="store_true",
                    help="also run each entry in two more fresh processes sharing a new cache folder: the "
                         "second one's compile is what a user's later runs pay (key compile_cached_seconds.<entry>)")
    ap.add_argument("--output", default=None, help="JSON file name under benchmarks/results/ "
                    "(default bench_compile[_quick].json)")
    ap.add_argument("--exact-too", action="store_true",
                    help="also the vehicle entries with kinematics='exact' beside the small-angle default "
                         "(keys compile_seconds_exact.<entry>, jaxpr_eqns_exact.<entry>)")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        print(json.dumps(run_entry(a.child, a.quick)))
        return
    entries = [e for e in a.entries.split(",") if e]
    unknown = set(entries) - set(ENTRIES)
    if unknown:
        ap.error(f"unknown entries {sorted(unknown)}; choose from {', '.join(ENTRIES)}")
    import jax

    result = {"quick": a.quick, "platform": platform.platform(), "cpu_count": os.cpu_count(),
              "jax": jax.__version__, "xla_flags": os.environ.get("XLA_FLAGS", ""),
              "load_average_start": list(os.getloadavg()), "entries": {}}
    print(f"{'entry':26s} {'compile [s]':>11s} {'jaxpr eqns':>10s} {'method':>26s} {'load':>9s}")
    for e in entries:
        r = _fresh(e, a.quick)
        result["entries"][e] = r
        _record(result, e, r, "", e)
        if a.exact_too and e in VEHICLE_ENTRIES:
            rx = _fresh(e, a.quick, kinematics="exact")
            result["entries"][e]["exact"] = rx
            _record(result, e, rx, "_exact", f"  {e} (exact)")
        if a.cached and r["compile_s"] is not None:
            with tempfile.TemporaryDirectory(prefix="bench-compile-cache-") as tmp:
                _fresh(e, a.quick, tmp)                      # writes the cache
                rc = _fresh(e, a.quick, tmp)                 # reads it
            result["entries"][e]["cached"] = rc
            result[f"compile_cached_seconds.{e}"] = rc["compile_s"]
            print(f"{'  ' + e + ' (cached)':26s} {rc['compile_s']:11.1f} {'':>10s} {'second process':>26s} "
                  f"{rc['load_before']:4.1f}/{rc['load_after']:<4.1f}", flush=True)
    demo = (not a.quick) if a.demo is None else a.demo
    result.update({"demo_first_s": None, "demo_second_s": None})
    if demo:
        load0 = os.getloadavg()[0]
        result.update(_demo_twice())
        result["demo_load"] = [load0, os.getloadavg()[0]]
        print(f"jaxrail demo --quick: first {result['demo_first_s']:.1f} s, second {result['demo_second_s']:.1f} s "
              f"(x{result['demo_first_s'] / result['demo_second_s']:.1f}); summary.json identical: "
              f"{result['demo_summary_identical']}")
    result["load_average_end"] = list(os.getloadavg())
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / (a.output or ("bench_compile_quick.json" if a.quick else "bench_compile.json"))
    path.write_text(json.dumps(result, indent=2))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
