"""Linear-stability throughput (issue 6), all in one process on the same machine.

    python benchmarks/bench_stability.py [--quick] [--designs N] [--speeds K]

(a) root-locus points (design × speed) per second, beside bare batched
    ``jnp.linalg.eigvals`` on random matrices of the same size;
(b) critical speeds per second (sweep + bordered Hopf Newton) beside plain bisection on
    full eigenvalues (40 steps);
(c) cost of the full gradient of the critical speed relative to the critical speed alone,
    and relative to central finite differences over every leaf.
A GPU section runs when JAX sees a GPU.

Model: the composite 4-wheelset lateral car of tests/test_stability_models.py (32 lateral
states) until `jaxrail.VehicleModel` presets are used here.  Writes
benchmarks/results/bench_stability.json (keys rootlocus_ratio_vs_eigvals,
critical_speeds_per_s, grad_cost_ratio, bisection_ratio, ...).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

# Batched LAPACK (eig) under XLA's multi-threaded Eigen pool hung this script three times
# at 1000 designs on the 2-core machine (idle CPUs, JAX-NOTES pitfall 6); single-threaded
# Eigen ran it through.  Set before jax is imported.
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")

import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
import jaxrail  # noqa: E402,F401
from jaxrail import stability as st  # noqa: E402
from test_stability_models import mini_car  # noqa: E402


def timeit(fn, *args, repeats=3):
    jax.block_until_ready(fn(*args))
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def designs(n, seed=0):
    rng = np.random.default_rng(seed)
    return (jnp.asarray(rng.uniform(0.05, 0.45, n)), jnp.asarray(rng.uniform(1.5e7, 4.5e7, n)),
            jnp.asarray(rng.uniform(1.5e5, 4e5, n)))


def run(n_designs, n_speeds, repeats, device=None):
    car = mini_car()
    idx = st.lateral_indices(car)
    m = idx.size
    lam, kp, cyd = designs(n_designs)

    def model(l, k, c):
        return eqx.tree_at(lambda q: (q.conicity, q.kpsi_p, q.c_yd), car, (l, k, c))

    speeds = jnp.linspace(100 / 3.6, 900 / 3.6, n_speeds)
    out = {"states": int(m), "designs": n_designs, "speeds": n_speeds}

    # (a) root locus: linearise + eigenvalues for every (design, speed)
    rl = jax.jit(jax.vmap(lambda l, k, c: jnp.linalg.eigvals(
        jax.vmap(lambda v: st.linearize(model(l, k, c), v, states=idx))(speeds))))
    rand = jnp.asarray(np.random.default_rng(1).normal(size=(n_designs * n_speeds, m, m)))
    bare = jax.jit(jax.vmap(jnp.linalg.eigvals))
    print("(a) root locus", flush=True)
    t_rl = timeit(rl, lam, kp, cyd, repeats=repeats)
    t_bare = timeit(bare, rand, repeats=repeats)
    n_pts = n_designs * n_speeds
    out["rootlocus_points_per_s"] = n_pts / t_rl
    out["bare_eigvals_per_s"] = n_pts / t_bare
    out["rootlocus_ratio_vs_eigvals"] = t_bare / t_rl
    # tracked root locus (eigenvectors + classification + tracking), fewer designs
    nt = max(1, n_designs // 10)
    tr = jax.jit(jax.vmap(lambda l, k, c: st.root_locus(model(l, k, c), speeds, states=idx).eigenvalues))
    t_tr = timeit(tr, lam[:nt], kp[:nt], cyd[:nt], repeats=repeats)
    out["tracked_rootlocus_points_per_s"] = nt * n_speeds / t_tr

    # (b) critical speeds
    bracket = (20.0, 300.0)
    cs = jax.jit(jax.vmap(lambda l, k, c: st.critical_speed(model(l, k, c), bracket=bracket, n_sweep=8,
                                                             states=idx)))
    print("(b) critical speeds", flush=True)
    t_cs = timeit(cs, lam, kp, cyd, repeats=repeats)
    r = cs(lam, kp, cyd)
    out["critical_speeds_per_s"] = n_designs / t_cs
    out["status_counts"] = {st.STATUS[i]: int(c) for i, c in enumerate(np.bincount(np.asarray(r.status), minlength=6))
                            if c}

    def bisect(l, k, c, steps=40):
        mdl = model(l, k, c)
        f = lambda v: st.hopf_margin(jnp.linalg.eigvals(st.linearize(mdl, v, states=idx)), threshold=0.0)[0]  # noqa: E731

        def body(_, ab):
            a, b = ab
            mid = 0.5 * (a + b)
            s = f(mid) >= 0
            return jnp.where(s, mid, a), jnp.where(s, b, mid)

        a, b = jax.lax.fori_loop(0, steps, body, (jnp.asarray(bracket[0]), jnp.asarray(bracket[1])))
        return 0.5 * (a + b)

    bs = jax.jit(jax.vmap(bisect))
    t_bs = timeit(bs, lam, kp, cyd, repeats=repeats)
    vb = np.asarray(bs(lam, kp, cyd))
    ok = np.isin(np.asarray(r.status), [0, 1])
    out["bisection_per_s"] = n_designs / t_bs
    out["bisection_ratio"] = t_bs / t_cs
    out["max_rel_diff_vs_bisection_40"] = float(np.max(np.abs(np.asarray(r.speed)[ok] - vb[ok]) / vb[ok]))

    # (c) gradient cost: grad of the summed critical speeds w.r.t. the whole model batch
    # (measured on at most 200 designs: a 1000-design reverse pass stalled with idle CPUs
    # on the 2-core machine — see the report)
    ng = min(n_designs, 200)
    batch = jax.vmap(model)(lam[:ng], kp[:ng], cyd[:ng])
    cs_m = jax.jit(lambda b: jnp.sum(eqx.filter_vmap(lambda q: st.critical_speed(q, bracket=bracket, n_sweep=8,
                                                                                   states=idx).speed)(b)))
    g_m = jax.jit(jax.grad(lambda b: jnp.sum(eqx.filter_vmap(
        lambda q: st.critical_speed(q, bracket=bracket, n_sweep=8, states=idx).speed)(b))))
    t_v = timeit(cs_m, batch, repeats=repeats)
    print("(c) gradient", flush=True)
    t_g = timeit(g_m, batch, repeats=repeats)
    n_leaves = len(jax.tree_util.tree_leaves(car))
    out["grad_cost_ratio"] = t_g / t_v
    out["n_leaves"] = n_leaves
    out["grad_designs"] = ng
    out["fd_cost_ratio"] = 2 * n_leaves * t_v / t_g   # central FD needs 2 critical speeds per leaf
    out["times_s"] = {"rootlocus": t_rl, "bare_eigvals": t_bare, "tracked_rootlocus": t_tr, "critical_speed": t_cs,
                      "bisection": t_bs, "critical_speed_sum": t_v, "gradient": t_g}
    return out


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true")
    p.add_argument("--designs", type=int, default=None)
    p.add_argument("--speeds", type=int, default=50)
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args()
    n = a.designs or (100 if a.quick else 1000)
    res = {"machine": platform.platform(), "xla_flags": os.environ.get("XLA_FLAGS", ""), "cpu_count": os.cpu_count(), "jax": jax.__version__,
           "dtype": str(jnp.result_type(float)), "cpu": run(n, a.speeds if not a.quick else 20, 1 if a.quick else a.repeats)}
    res.update({k: res["cpu"][k] for k in ("rootlocus_ratio_vs_eigvals", "critical_speeds_per_s", "grad_cost_ratio",
                                           "bisection_ratio")})
    try:
        gpus = jax.devices("gpu")
    except RuntimeError:
        gpus = []
    if gpus:
        with jax.default_device(gpus[0]):
            res["gpu"] = {"device": str(gpus[0]), **run(n, a.speeds, 3)}
    c = res["cpu"]
    print(f"model: {c['states']} lateral states, {c['designs']} designs x {c['speeds']} speeds ({res['dtype']})")
    print(f"{'quantity':44s} {'value':>12s}")
    rows = [("root-locus points/s (linearise + eigvals)", c["rootlocus_points_per_s"]),
            ("bare batched eigvals/s (same size)", c["bare_eigvals_per_s"]),
            ("ratio root locus / bare eigvals (target >= 0.9)", c["rootlocus_ratio_vs_eigvals"]),
            ("tracked root-locus points/s (vectors+tracking)", c["tracked_rootlocus_points_per_s"]),
            ("critical speeds/s (target >= 1000)", c["critical_speeds_per_s"]),
            ("bisection (40 eigvals) critical speeds/s", c["bisection_per_s"]),
            ("speed-up vs bisection", c["bisection_ratio"]),
            ("max rel. diff vs 40-step bisection", c["max_rel_diff_vs_bisection_40"]),
            ("grad cost / critical speed (target <= 2)", c["grad_cost_ratio"]),
            (f"central FD ({c['n_leaves']} leaves) cost / grad", c["fd_cost_ratio"])]
    for k, v in rows:
        print(f"{k:44s} {v:12.4g}")
    print("statuses:", c["status_counts"])
    if "gpu" in res:
        g = res["gpu"]
        print(f"GPU {g['device']}: rootlocus pts/s {g['rootlocus_points_per_s']:.4g}, eigvals/s "
              f"{g['bare_eigvals_per_s']:.4g}, critical speeds/s {g['critical_speeds_per_s']:.4g}, "
              f"grad ratio {g['grad_cost_ratio']:.3g}")
    path = os.path.join(os.path.dirname(__file__), "results", "bench_stability.json")
    with open(path, "w") as f:
        json.dump(res, f, indent=2)
    print("wrote", path)


if __name__ == "__main__":
    main()
