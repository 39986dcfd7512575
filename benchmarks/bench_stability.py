"""Linear-stability throughput (issue 6) on the high-speed car, all in one process.

    python benchmarks/bench_stability.py [--quick] [--designs N] [--speeds K] [--mini] [--devices D]

Contenders of one ratio are timed in alternation (best of 3 each), so a slow spell of the
shared virtual machine hits both.  Every population runs through
`jaxrail.parallel.population_map`: chunks of 100 designs sharded over D XLA:CPU devices (default: one per core, set through
``--xla_force_host_platform_device_count`` before jax is imported), so the bare-eigvals
baseline and jaxrail run on the same devices; the critical speed is also timed on one
device for the scaling.

Model: ``VehicleModel(high_speed_car(), ContactTable.from_conicity(λ), config="lateral")``
(the default small-angle kinematics; the critical speeds are timed again beside
``kinematics="exact"``, keys ``critical_speeds_per_s_again`` and
``critical_speeds_per_s_exact_kinematics``)
(40 states: 17 coordinates, their rates, 4 yaw-damper and 2 lateral-damper Maxwell force
states).  Designs vary the conicity λ ∈ [0.05, 0.45], the primary longitudinal stiffness
kx ∈ [7, 22] MN/m (the primary yaw stiffness, kx·b²) and the yaw-damper damping
c ∈ [2, 7] MN s/m.

(a) root-locus points (design × speed) per second, with an exact Jacobian at every point
    and with the speed expansion A(v) = C₀ + C₁/v + C₂v (`speed_expansion`, exact for this
    model, columns compressed by `jacobian_sparsity` of the base design), beside bare
    batched ``jnp.linalg.eigvals`` on the same matrices (exact Jacobians of the first
    200 designs at the 50 speeds);
(b) critical speeds per second (`critical_speed` defaults — fitted A(v), mixed-precision
    8-point sweep, complex bordered Hopf Newton, verification, exact-rhs residual — with
    the same ``sparsity=``) beside plain bisection on full eigenvalues with an exact
    Jacobian per step (40 steps), and the cost split (expansion / float32 sweep
    eigenvalues / rest);
(c) cost of the full gradient of the critical speed (every leaf of the model) relative to
    the critical speed alone, and relative to central finite differences.
``--mini`` adds the 32-state composite test car of tests/test_stability_models.py;
``--quick`` runs only that car (100 designs, 20 speeds; ~40 s, a smoke test of every
section: the high-speed car's programs alone take ~10 min to compile) and writes
bench_stability_quick.json.
A GPU section runs when JAX sees a GPU.  Writes benchmarks/results/bench_stability.json
(keys rootlocus_ratio_vs_eigvals, critical_speeds_per_s, grad_cost_ratio, bisection_ratio).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

from _cpu_devices import N_CPU_DEVICES  # noqa: E402,F401  (sets XLA_FLAGS before jax)

import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxrail as jr  # noqa: E402
from jaxrail import _linalg as la  # noqa: E402
from jaxrail.parallel import population_map  # noqa: E402
from jaxrail import stability as st  # noqa: E402
from jaxrail.contact import ContactTable  # noqa: E402

BRACKET = (20.0, 300.0)   # m/s (72 ... 1080 km/h)
N_SWEEP = 8


def timeit(fn, *args, repeats=3):
    """(best wall time [s] of ``repeats`` runs after one warm-up, warm-up time [s])."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    t_first = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best, t_first


CHUNK = 100   # designs per executable call (split across the devices)


def chunked(fn, chunk=CHUNK, devices=None):
    """Population version of ``fn(*arrays)`` (leading axis = designs): chunks of ``chunk``
    designs sharded across ``devices`` (default: all) by `population_map`; NumPy out."""
    member = lambda shared, d: fn(*d)  # noqa: E731  (one object: one compilation)

    def run(*args):
        return population_map(member, None, tuple(args), chunk_size=chunk, devices=devices)
    return run


def loadavg():
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


def high_speed_car_designs(n, seed=0, kinematics="small_angle"):
    """Base model and a batch-builder ``build(lam, kx, c)`` (vmap-safe), with n random designs."""
    params = jr.vehicles.high_speed_car()
    r0 = float(params.wheelset.radius)
    base = jr.VehicleModel(params, ContactTable.from_conicity(0.18, r0=r0, name="linear conicity"),
                           config="lateral", kinematics=kinematics)

    def build(lam, kx, c):
        tab = ContactTable.from_conicity(lam, r0=r0, name="linear conicity")
        return eqx.tree_at(lambda m: (m.contact, m.params.primary.kx, m.params.yaw_damper.damper.damping),
                           base, (tab, kx, c))

    rng = np.random.default_rng(seed)
    x = (jnp.asarray(rng.uniform(0.05, 0.45, n)), jnp.asarray(rng.uniform(7e6, 2.2e7, n)),
         jnp.asarray(rng.uniform(2e6, 7e6, n)))
    return base, build, x


def mini_car_designs(n, seed=0):
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
    from test_stability_models import mini_car

    base = mini_car()

    def build(lam, kp, c):
        return eqx.tree_at(lambda q: (q.conicity, q.kpsi_p, q.c_yd), base, (lam, kp, c))

    rng = np.random.default_rng(seed)
    x = (jnp.asarray(rng.uniform(0.05, 0.45, n)), jnp.asarray(rng.uniform(1.5e7, 4.5e7, n)),
         jnp.asarray(rng.uniform(1.5e5, 4e5, n)))
    return base, build, x


def run(which, n_designs, n_speeds, repeats, n_bisect, n_grad):
    base, build, x = (high_speed_car_designs if which == "high_speed_car" else mini_car_designs)(n_designs)
    idx = st.lateral_indices(base)
    sp = st.jacobian_sparsity(base, states=idx)     # once, from the concrete base design
    m = int(idx.size)
    out = {"model": which, "states": m, "designs": n_designs, "speeds": n_speeds, "n_sweep": N_SWEEP,
           "bracket_m_s": BRACKET, "load_start": loadavg(),
           "jacobian_sparsity": {"nnz": sp.nnz, "colours": sp.n_colours}}
    speeds = jnp.linspace(100 / 3.6, 900 / 3.6, n_speeds)
    n_pts = n_designs * n_speeds
    times, compile_s = {}, {}

    def measure(name, fn, *args, reps=repeats):
        print(f"  {name} ...", flush=True)
        t, t_first = timeit(fn, *args, repeats=reps)
        times[name], compile_s[name] = t, t_first - t
        return t

    def measure_together(*named, reps=repeats):
        """Best times of several (name, fn, args) over max(``reps``, number of contenders)
        rounds run in alternation, so that a slow spell of the (shared, virtual) machine
        hits every contender of a ratio alike and each takes every place in the order once."""
        best = {}
        for name, fn, args in named:
            print(f"  {name} ...", flush=True)
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*args))
            compile_s[name], best[name] = time.perf_counter() - t0, np.inf
        # the order rotates every repeat: on this VM a fixed order favoured some positions
        # by ~10 % (eigvals of the same matrices: 2.08 s in first place, 1.86 s in third)
        for r in range(max(reps, len(named))):
            for name, fn, args in named[r % len(named):] + named[:r % len(named)]:
                t0 = time.perf_counter()
                jax.block_until_ready(fn(*args))
                best[name] = min(best[name], time.perf_counter() - t0)
        for name, _, _ in named:
            times[name] = best[name]
            compile_s[name] -= best[name]
        return [best[name] for name, _, _ in named]

    # (a) root locus
    rl_exact = chunked(lambda *d: la.eigvals(
        jax.vmap(lambda v: st.linearize(build(*d), v, states=idx))(speeds)))
    rl_fit = chunked(lambda *d: la.eigvals(
        st.speed_expansion(build(*d), BRACKET, states=idx, sparsity=sp)(speeds)))
    expansion = chunked(lambda *d: st.speed_expansion(build(*d), BRACKET, states=idx, sparsity=sp).coefficients)
    # the baseline: bare eigvals of the root locus's own matrices (those of the first
    # designs, ≤ 10 000 matrices: memory < 200 MB), exact Jacobians at the same speeds
    n_bd = max(1, min(n_designs, 10000 // n_speeds))
    n_bare = n_bd * n_speeds
    rand = jnp.asarray(np.asarray(chunked(lambda *d: jax.vmap(lambda v: st.linearize(build(*d), v, states=idx))(
        speeds))(*(a[:n_bd] for a in x))).reshape(n_bare, m, m))
    bare = chunked(la.eigvals, 1000)
    print(f"{which}: (a) root locus", flush=True)
    nrl = max(1, n_designs // 10)          # the exact-Jacobian locus on a tenth of the designs
    t_rl_exact = measure("rootlocus_exact_jacobian", rl_exact, *(a[:nrl] for a in x), reps=1)
    t_rl_fit, t_bare, t_exp = measure_together(("rootlocus_speed_expansion", rl_fit, x),
                                               ("bare_eigvals", bare, (rand,)), ("speed_expansion", expansion, x))
    out["rootlocus_points_per_s"] = n_pts / t_rl_fit
    out["rootlocus_exact_jacobian_points_per_s"] = nrl * n_speeds / t_rl_exact
    out["bare_eigvals_per_s"] = n_bare / t_bare
    out["rootlocus_ratio_vs_eigvals"] = (n_pts / t_rl_fit) / (n_bare / t_bare)
    out["rootlocus_exact_jacobian_ratio_vs_eigvals"] = (nrl * n_speeds / t_rl_exact) / (n_bare / t_bare)
    out["speed_expansions_per_s"] = n_designs / t_exp

    # (b) critical speeds
    print(f"{which}: (b) critical speeds", flush=True)

    def cs_one(*d, linearization="fit-velocity"):
        return st.critical_speed(build(*d), bracket=BRACKET, n_sweep=N_SWEEP, states=idx,
                                 linearization=linearization, sparsity=sp)

    cs = chunked(cs_one)
    # cost split: the expansion, the sweep's eigenvalues (float32, as the default
    # mixed-precision sweep) on precomputed matrices, the rest (Newton, checks) = the difference
    A_sweep = np.asarray(chunked(lambda *d: st.speed_expansion(build(*d), BRACKET, states=idx, sparsity=sp)(
        jnp.linspace(*BRACKET, N_SWEEP)))(*x))
    sweep_only = chunked(lambda A: la.eigvals(A.astype(jnp.float32)))
    t_cs, t_exp2, t_sweep = measure_together(("critical_speed", cs, x), ("speed_expansion_again", expansion, x),
                                             ("sweep_eigvals_float32", sweep_only, (jnp.asarray(A_sweep),)))
    del A_sweep
    r = cs(*x)
    status = np.asarray(r.status)
    out["critical_speeds_per_s"] = n_designs / t_cs
    if which == "high_speed_car":
        # the same designs with kinematics="exact" (the default is the small-angle form)
        _, build_x, _ = high_speed_car_designs(n_designs, kinematics="exact")
        cs_x = chunked(lambda *d: st.critical_speed(build_x(*d), bracket=BRACKET, n_sweep=N_SWEEP, states=idx,
                                                    sparsity=sp))
        t_cs_again, t_csx = measure_together(("critical_speed_again", cs, x),
                                             ("critical_speed_exact_kinematics", cs_x, x))
        out["critical_speeds_per_s_again"] = n_designs / t_cs_again
        out["critical_speeds_per_s_exact_kinematics"] = n_designs / t_csx
        rx = cs_x(*x)
        ok = np.isin(np.asarray(rx.status), [0, 1]) & np.isin(status, [0, 1])
        out["max_rel_diff_small_angle_vs_exact_kinematics"] = float(np.max(np.where(
            ok, np.abs(np.asarray(r.speed) - np.asarray(rx.speed)) / np.asarray(rx.speed), 0.0)))
    out["n_devices"] = len(jax.devices())
    if len(jax.devices()) > 1:
        cs1 = chunked(cs_one, devices=jax.devices()[:1])
        t_cs1 = measure("critical_speed_1_device", cs1, *x, reps=1)
        out["critical_speeds_per_s_1_device"] = n_designs / t_cs1
    out["status_counts"] = {st.STATUS[i]: int(c) for i, c in enumerate(np.bincount(status, minlength=6)) if c}
    out["max_residual_converged"] = float(np.max(np.where(np.isin(status, [0, 1]), np.asarray(r.residual), 0)))
    out["cost_split_s_per_design"] = {"speed_expansion": t_exp2 / n_designs,
                                      "sweep_eigvals_float32": t_sweep / n_designs,
                                      "newton_and_checks": (t_cs - t_exp2 - t_sweep) / n_designs}
    # the same algorithm with an exact Jacobian at every sweep point / Newton step
    nb = min(n_bisect, n_designs)
    ne = min(20, nb)
    cs_exact = chunked(lambda *d: cs_one(*d, linearization="exact"), 10)
    t_cse = measure("critical_speed_exact_linearization", cs_exact, *(a[:ne] for a in x), reps=1)
    out["critical_speeds_exact_linearization_per_s"] = ne / t_cse
    out["exact_linearization_designs"] = ne
    re_ = cs_exact(*(a[:ne] for a in x))

    def bisect(*d, steps=40):
        mdl = build(*d)
        f = lambda v: st.hopf_margin(la.eigvals(st.linearize(mdl, v, states=idx)), threshold=0.0)[0]  # noqa

        def body(_, ab):
            a, b = ab
            mid = 0.5 * (a + b)
            s = f(mid) >= 0
            return jnp.where(s, mid, a), jnp.where(s, b, mid)

        a, b = jax.lax.fori_loop(0, steps, body, (jnp.asarray(BRACKET[0]), jnp.asarray(BRACKET[1])))
        return 0.5 * (a + b)

    bs = chunked(bisect, 50)
    t_bs = measure("bisection_40_exact", bs, *(a[:nb] for a in x), reps=1)
    vb = np.asarray(bs(*(a[:nb] for a in x)))
    ok = np.isin(status[:nb], [0, 1])
    out["bisection_designs"] = nb
    out["bisection_per_s"] = nb / t_bs
    out["bisection_ratio"] = (n_designs / t_cs) / (nb / t_bs)
    out["max_rel_diff_vs_bisection_40"] = float(np.max(np.abs(np.asarray(r.speed)[:nb][ok] - vb[ok]) / vb[ok]))
    oke = ok[:ne]
    out["max_rel_diff_fit_vs_exact_linearization"] = float(np.max(
        np.abs(np.asarray(r.speed)[:ne][oke] - np.asarray(re_.speed)[oke]) / np.asarray(re_.speed)[oke]))

    # (c) gradient of the critical speed w.r.t. every leaf of each design
    print(f"{which}: (c) gradient", flush=True)
    ng = min(n_grad, n_designs)
    batch = eqx.filter_vmap(build)(*(a[:ng] for a in x))

    def total(b):
        return jnp.sum(eqx.filter_vmap(lambda q: st.critical_speed(q, bracket=BRACKET, n_sweep=N_SWEEP, sparsity=sp,
                                                                  states=idx).speed)(b))

    val = eqx.filter_jit(total)
    grad = eqx.filter_jit(eqx.filter_grad(total))
    t_v, t_g = measure_together(("critical_speed_sum", val, (batch,)), ("gradient", grad, (batch,)))
    leaves = [lf for lf in jax.tree_util.tree_leaves(base) if eqx.is_inexact_array(lf)]
    pleaves = [lf for lf in jax.tree_util.tree_leaves(getattr(base, "params", base)) if eqx.is_inexact_array(lf)]
    n_scalars = int(sum(lf.size for lf in leaves))
    n_pscalars = int(sum(lf.size for lf in pleaves))
    out["grad_designs"] = ng
    out["grad_cost_ratio"] = t_g / t_v
    out["n_leaves"] = len(leaves)
    out["n_scalar_parameters"] = n_scalars
    out["n_scalar_vehicle_parameters"] = n_pscalars
    # central FD needs 2 critical speeds per scalar parameter
    out["fd_cost_ratio"] = 2 * n_scalars * t_v / t_g
    out["fd_cost_ratio_vehicle_parameters"] = 2 * n_pscalars * t_v / t_g
    out["times_s"] = times
    out["compile_s"] = compile_s
    out["load_end"] = loadavg()
    return out


def table(c):
    rows = [("root-locus points/s, speed expansion + eigvals", c["rootlocus_points_per_s"]),
            ("root-locus points/s, exact Jacobian per point", c["rootlocus_exact_jacobian_points_per_s"]),
            ("bare eigvals/s (same size, same sharding)", c["bare_eigvals_per_s"]),
            ("ratio root locus / bare eigvals (target >= 0.9)", c["rootlocus_ratio_vs_eigvals"]),
            ("  the same with an exact Jacobian per point", c["rootlocus_exact_jacobian_ratio_vs_eigvals"]),
            (f"critical speeds/s on {c['n_devices']} device(s) (target >= 1000)", c["critical_speeds_per_s"]),
            ("  the same on 1 device", c.get("critical_speeds_per_s_1_device", c["critical_speeds_per_s"])),
            ("  again, beside the exact kinematics", c.get("critical_speeds_per_s_again", np.nan)),
            ("  kinematics='exact'", c.get("critical_speeds_per_s_exact_kinematics", np.nan)),
            ("  max rel. diff small-angle vs exact", c.get("max_rel_diff_small_angle_vs_exact_kinematics", np.nan)),
            ("  same algorithm, exact Jacobian per step", c["critical_speeds_exact_linearization_per_s"]),
            ("bisection (40 x exact Jacobian + eigvals)/s", c["bisection_per_s"]),
            ("speed-up vs bisection", c["bisection_ratio"]),
            ("max rel. diff vs 40-step bisection", c["max_rel_diff_vs_bisection_40"]),
            ("max rel. diff fitted vs exact linearisation", c["max_rel_diff_fit_vs_exact_linearization"]),
            ("grad cost / critical speed (target <= 2)", c["grad_cost_ratio"]),
            (f"central FD ({c['n_scalar_parameters']} scalars) cost / grad", c["fd_cost_ratio"]),
            (f"central FD ({c['n_scalar_vehicle_parameters']} vehicle scalars) / grad",
             c["fd_cost_ratio_vehicle_parameters"])]
    print(f"model: {c['model']}, {c['states']} states, {c['designs']} designs x {c['speeds']} speeds, "
          f"load {c['load_start']:.2f} -> {c['load_end']:.2f}")
    print(f"{'quantity':48s} {'value':>12s}")
    for k, v in rows:
        print(f"{k:48s} {v:12.4g}")
    print("cost split per design [ms]:", {k: round(v * 1e3, 4) for k, v in c["cost_split_s_per_design"].items()})
    print("statuses:", c["status_counts"])
    print("compile [s]:", {k: round(v, 1) for k, v in c["compile_s"].items()})


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true",
                   help="smoke run under a minute: the 32-state composite test car only, 100 designs, 20 speeds, "
                        "1 repeat (the high-speed car alone needs ~10 min of compilation)")
    p.add_argument("--designs", type=int, default=None)
    p.add_argument("--speeds", type=int, default=50)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--mini", action="store_true", help="also the 32-state composite test car")
    p.add_argument("--devices", type=int, default=None,
                   help="XLA:CPU devices (default: one per core; read by _cpu_devices at import)")
    a = p.parse_args()
    n = a.designs or (100 if a.quick else 1000)
    ns = 20 if a.quick else a.speeds
    reps = 1 if a.quick else a.repeats
    nb = 20 if a.quick else 100
    t0 = time.perf_counter()
    res = {"machine": platform.platform(), "xla_flags": os.environ.get("XLA_FLAGS", ""),
           "cpu_count": os.cpu_count(), "jax": jax.__version__, "dtype": str(jnp.result_type(float)),
           "quick": a.quick}
    which = "mini_car" if a.quick else "high_speed_car"
    res["cpu"] = run(which, n, ns, reps, nb, min(n, CHUNK))
    res.update({k: res["cpu"][k] for k in ("rootlocus_ratio_vs_eigvals", "critical_speeds_per_s", "grad_cost_ratio",
                                           "bisection_ratio")})
    if a.mini and not a.quick:
        res["cpu_mini_car"] = run("mini_car", n, ns, reps, nb, min(n, CHUNK))
    try:
        gpus = jax.devices("gpu")
    except RuntimeError:
        gpus = []
    if gpus:
        with jax.default_device(gpus[0]):
            res["gpu"] = {"device": str(gpus[0]), **run(which, n, ns, reps, nb, min(n, CHUNK))}
    res["wall_s"] = time.perf_counter() - t0
    table(res["cpu"])
    if "cpu_mini_car" in res:
        table(res["cpu_mini_car"])
    if "gpu" in res:
        print(f"GPU {res['gpu']['device']}:")
        table(res["gpu"])
    name = "bench_stability_quick.json" if a.quick else "bench_stability.json"
    path = os.path.join(os.path.dirname(__file__), "results", name)
    with open(path, "w") as f:
        json.dump(res, f, indent=2)
    print(f"wrote {path} ({res['wall_s']:.0f} s in all)")


if __name__ == "__main__":
    main()
