"""Vehicle-model throughput: rhs evaluations and exact Jacobians, beside finite differences.

    python benchmarks/bench_model.py [--quick]

Full high-speed car (``jaxrail.vehicles.high_speed_car()``, config "full", 52 states) on
the S1002/UIC60 1:40 contact table with Polach creep, all in one process; rows (a)-(c) with
``kinematics="exact"``, (d) with the default small-angle kinematics:

(a) ``rhs`` evaluations per second, batch 1 (jitted call) and batch 1024 (vmapped over
    states);
(b) ``jax.jacfwd`` Jacobians per second (batch 1 and vmapped over 256 designs) beside
    central finite differences of the same jitted rhs (2 n evaluations, batched in one
    vmapped call — the fastest FD possible in JAX) and the max relative difference.

(c) ``rhs`` with the table's contact patch tabulated (``contact.tabulate_patch``: Hertz
    semi-axes and Kalker coefficients at the nodes), batch 1 and batched, beside (a).
(d) the same with ``kinematics="small_angle"`` (keys ``rhs_us_fast``, ``rhs_batch_us_fast``,
    ``rhs_batch_us_fast_tabulated_patch``, ``jacobians_per_s_fast``), the exact batched rhs
    timed again beside it (``rhs_speedup_fast``) and the design Jacobians compared.

Prints a table and writes benchmarks/results/bench_model.json with keys ``n_states``,
``rhs_us``, ``rhs_us_tabulated_patch``, ``jacobians_per_s`` (and more).  ``--quick`` (under a minute): batch 128 and 32
designs, without the ``prepared`` and batch-1 Jacobian rows (null in bench_model_quick.json),
the FD check on the first design.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxrail as jr

RESULTS = Path(__file__).resolve().parent / "results"


def _time(fn, *args, min_time=1.0, max_reps=10000):
    jax.block_until_ready(fn(*args))
    reps, t0 = 0, time.perf_counter()
    while True:
        jax.block_until_ready(fn(*args))
        reps += 1
        el = time.perf_counter() - t0
        if el > min_time or reps >= max_reps:
            return el / reps


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="reduced sizes (< 1 min)")
    a = ap.parse_args(argv)
    min_time = 0.3 if a.quick else 2.0
    batch = 128 if a.quick else 1024
    n_designs = 32 if a.quick else 256

    params = jr.vehicles.high_speed_car()
    table = jr.vehicles.default_contact(params)
    model = jr.VehicleModel(params, table, jr.contact.Polach(), kinematics="exact")
    n = model.n_states
    args = model.inputs(300 / 3.6)
    rng = np.random.default_rng(0)
    lay = model.layout
    scale = np.where(np.asarray(lay.kinds) == "internal", 1.0, 1e-3)
    x = jnp.asarray(rng.normal(size=n) * scale)
    xs = jnp.asarray(rng.normal(size=(batch, n)) * scale)

    rhs1 = eqx.filter_jit(lambda m, x: m.rhs(0.0, x, args))
    rhsb = eqx.filter_jit(lambda m, xs: jax.vmap(lambda x: m.rhs(0.0, x, args))(xs))
    t_rhs1 = _time(rhs1, model, x, min_time=min_time)
    t_rhsb = _time(rhsb, model, xs, min_time=min_time)
    # the parameter-only part hoisted out (as jaxrail.simulate does): rhs(..., prepared=)
    # (skipped by --quick: each variant below is another ~10 s compilation)
    rhsp = eqx.filter_jit(lambda m, xs: jax.vmap(lambda x: m.rhs(0.0, x, args, prepared=m.prepare()))(xs))
    t_rhsp = np.nan if a.quick else _time(rhsp, model, xs, min_time=min_time)
    t_rhsb2 = np.nan if a.quick else _time(rhsb, model, xs, min_time=min_time)  # again, interleaved
    # the same table with its Hertz ellipse and Kalker coefficients tabulated at the nodes
    # (contact.tabulate_patch): the rhs scales the tabulated semi-axes instead of computing them
    model_tab = jr.VehicleModel(params, jr.contact.tabulate_patch(table, young=params.contact.young,
                                                                 poisson=params.contact.poisson),
                                jr.contact.Polach(), kinematics="exact")
    t_rhs1_tab = _time(rhs1, model_tab, x, min_time=min_time)
    t_rhsb_tab = _time(rhsb, model_tab, xs, min_time=min_time)
    # (d) the small-angle kinematics (VehicleModel(kinematics="small_angle")): constant
    # connection Jacobian B and preload geometric stiffness G, here from prepare() once
    # per call as the plain rows do; with and without the tabulated patch
    fast = jr.VehicleModel(params, table, jr.contact.Polach(), kinematics="small_angle")
    fast_tab = jr.VehicleModel(params, model_tab.contact, jr.contact.Polach(), kinematics="small_angle")
    t_rhs1_fast = _time(rhs1, fast, x, min_time=min_time)
    t_rhsb_fast = _time(rhsb, fast, xs, min_time=min_time)
    t_rhsb_fast_tab = _time(rhsb, fast_tab, xs, min_time=min_time)
    t_rhsb_again = _time(rhsb, model, xs, min_time=min_time)          # exact again, interleaved

    jac1 = eqx.filter_jit(lambda m, x: jax.jacfwd(lambda x: m.rhs(0.0, x, args))(x))
    h = jnp.asarray(np.where(np.asarray(lay.kinds) == "internal", 1e-4, 1e-7))

    def fd(m, x):
        E = jnp.diag(h)
        f = jax.vmap(lambda dx: m.rhs(0.0, x + dx, args))
        return ((f(E) - f(-E)) / (2 * h[:, None])).T
    fd1 = eqx.filter_jit(fd)
    t_jac1 = np.nan if a.quick else _time(jac1, model, x, min_time=min_time)
    t_fd1 = np.nan if a.quick else _time(fd1, model, x, min_time=min_time)

    # designs: vary the yaw damping and primary kx; Jacobians at the equilibrium
    cs = jnp.linspace(1e6, 6e6, n_designs)
    kxs = jnp.linspace(5e6, 30e6, n_designs)
    x0 = model.equilibrium_state(args)

    def design(c, kx):
        return eqx.tree_at(lambda m: (m.params.yaw_damper.damper.damping, m.params.primary.kx), model, (c, kx))
    jacb = eqx.filter_jit(lambda cs, kxs: jax.vmap(lambda c, k: jax.jacfwd(
        lambda x: design(c, k).rhs(0.0, x, args))(x0))(cs, kxs))
    fdb = eqx.filter_jit(lambda cs, kxs: jax.vmap(lambda c, k: fd(design(c, k), x0))(cs, kxs))
    t_jacb = _time(jacb, cs, kxs, min_time=min_time, max_reps=50)
    x0f = fast.equilibrium_state(args)
    jacb_fast = eqx.filter_jit(lambda cs, kxs: jax.vmap(lambda c, k: jax.jacfwd(lambda x: eqx.tree_at(
        lambda m: (m.params.yaw_damper.damper.damping, m.params.primary.kx), fast, (c, k)).rhs(0.0, x, args))(x0f))(
        cs, kxs))
    t_jacb_fast = _time(jacb_fast, cs, kxs, min_time=min_time, max_reps=50)
    jac_fast_rel = float(np.max(np.abs(np.asarray(jacb_fast(cs, kxs)) - np.asarray(jacb(cs, kxs))))
                         / np.max(np.abs(np.asarray(jacb(cs, kxs)))))
    t_fdb = _time(fdb, cs, kxs, min_time=min_time, max_reps=50)
    # jacfwd vs central FD: at the random state (full run) or at the first design (--quick)
    J, Jfd = ((np.asarray(jacb(cs, kxs))[0], np.asarray(fdb(cs, kxs))[0]) if a.quick
              else (np.asarray(jac1(model, x)), np.asarray(fd1(model, x))))
    rel = float(np.max(np.abs(J - Jfd) / (np.max(np.abs(J), axis=1, keepdims=True) + 1e-30)))

    rows = [
        ("rhs, batch 1", f"{t_rhs1 * 1e6:.1f} us/eval", f"{1 / t_rhs1:.3g}/s"),
        (f"rhs, batch {batch}", f"{t_rhsb / batch * 1e6:.2f} us/eval", f"{batch / t_rhsb:.3g}/s"),
        ("rhs tabulated patch, batch 1", f"{t_rhs1_tab * 1e6:.1f} us/eval", f"{1 / t_rhs1_tab:.3g}/s"),
        (f"rhs tabulated patch, batch {batch}", f"{t_rhsb_tab / batch * 1e6:.2f} us/eval",
         f"{batch / t_rhsb_tab:.3g}/s"),
        (f"rhs prepared, batch {batch}", f"{t_rhsp / batch * 1e6:.2f} us/eval",
         f"{batch / t_rhsp:.3g}/s  (plain again: {t_rhsb2 / batch * 1e6:.2f} us)"),
        ("rhs small-angle, batch 1", f"{t_rhs1_fast * 1e6:.1f} us/eval", f"{1 / t_rhs1_fast:.3g}/s"),
        (f"rhs small-angle, batch {batch}", f"{t_rhsb_fast / batch * 1e6:.2f} us/eval",
         f"{batch / t_rhsb_fast:.3g}/s  (exact again: {t_rhsb_again / batch * 1e6:.2f} us, "
         f"{t_rhsb_again / t_rhsb_fast:.2f}x)"),
        (f"rhs small-angle tabulated patch, batch {batch}", f"{t_rhsb_fast_tab / batch * 1e6:.2f} us/eval",
         f"{batch / t_rhsb_fast_tab:.3g}/s  ({t_rhsb_again / t_rhsb_fast_tab:.2f}x exact)"),
        ("jacfwd, batch 1", f"{t_jac1 * 1e3:.2f} ms", f"{1 / t_jac1:.3g}/s"),
        ("central FD, batch 1", f"{t_fd1 * 1e3:.2f} ms", f"{1 / t_fd1:.3g}/s  (max rel diff {rel:.1e})"),
        (f"jacfwd, {n_designs} designs", f"{t_jacb / n_designs * 1e3:.3f} ms/design", f"{n_designs / t_jacb:.3g}/s"),
        (f"jacfwd small-angle, {n_designs} designs", f"{t_jacb_fast / n_designs * 1e3:.3f} ms/design",
         f"{n_designs / t_jacb_fast:.3g}/s  (max rel diff vs exact {jac_fast_rel:.1e})"),
        (f"central FD, {n_designs} designs", f"{t_fdb / n_designs * 1e3:.3f} ms/design", f"{n_designs / t_fdb:.3g}/s"),
    ]
    print(f"high-speed car, {n} states, S1002/UIC60 + Polach, {jax.devices()[0].platform}, "
          f"{os.cpu_count()} cpus{' (quick)' if a.quick else ''}")
    w = max(len(r[0]) for r in rows)
    for r in rows:
        print(f"  {r[0]:<{w}}  {r[1]:>20}  {r[2]}")
    out = dict(n_states=n, rhs_us=t_rhs1 * 1e6, rhs_batch_us=t_rhsb / batch * 1e6, rhs_batch=batch,
               rhs_us_tabulated_patch=t_rhs1_tab * 1e6, rhs_batch_us_tabulated_patch=t_rhsb_tab / batch * 1e6,
               rhs_prepared_batch_us=t_rhsp / batch * 1e6, rhs_batch_again_us=t_rhsb2 / batch * 1e6,
               rhs_us_fast=t_rhs1_fast * 1e6, rhs_batch_us_fast=t_rhsb_fast / batch * 1e6,
               rhs_batch_us_fast_tabulated_patch=t_rhsb_fast_tab / batch * 1e6,
               rhs_batch_us_exact_again=t_rhsb_again / batch * 1e6,
               rhs_speedup_fast=t_rhsb_again / t_rhsb_fast, jacobians_per_s_fast=n_designs / t_jacb_fast,
               jacobian_fast_vs_exact_max_rel_diff=jac_fast_rel,
               loadavg=os.getloadavg(),
               rhs_per_s_batch=batch / t_rhsb, jacobians_per_s=n_designs / t_jacb, jacobian_single_ms=t_jac1 * 1e3,
               fd_jacobians_per_s=n_designs / t_fdb, jacobian_speedup_vs_fd=t_fdb / t_jacb,
               jacobian_fd_max_rel_diff=rel, n_designs=n_designs, quick=a.quick,
               device=str(jax.devices()[0]), machine=platform.machine(), cpus=os.cpu_count())
    out = {k: (None if isinstance(v, float) and np.isnan(v) else v) for k, v in out.items()}  # skipped by --quick
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / ("bench_model_quick.json" if a.quick else "bench_model.json")).write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
