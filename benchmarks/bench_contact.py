"""Contact-geometry and conicity throughput: jaxrail vs a straightforward NumPy implementation.

    python benchmarks/bench_contact.py [--quick]

Measures, in one process, on the S1002 wheel / UIC60 rail at 1:40:

(a) one contact table on 401 y-points after compilation (jaxrail) vs the same
    algorithm in NumPy looping over y (same discrete search, roll iteration and
    bisection refinement, same splines);
(b) a batch of hollow-wear variants in ONE vmapped call (tables per second) vs
    the NumPy loop over variants and y (timed on a few variants, per table);
(c) EN 15302 conicity functions (10 amplitudes) for those tables: jaxrail
    vmapped vs a NumPy loop (same Annex B integration: turning points by
    bisection, Gauss–Legendre in θ).

Prints a table and writes benchmarks/results/bench_contact.json with keys
``single_table_ms``, ``batch_tables_per_s``, ``batch_ratio_vs_numpy`` (and more).
Targets (issue 2): (a) < 50 ms; (b) >= 20x the NumPy baseline.  ``--quick`` (under a
minute): 64 variants, one NumPy variant, and the NumPy loop on every 10th shift (41 of 401)
with its time scaled by 401/41; writes bench_contact_quick.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

import jaxrail as jr
import jax
import jax.numpy as jnp

RESULTS = Path(__file__).resolve().parent / "results"


# --------------------------------------------------------------------------- NumPy baseline
class NpSpline:
    """Natural cubic spline (same formulas as jaxrail._spline), NumPy."""

    def __init__(self, x, y):
        x, y = np.asarray(x, float), np.asarray(y, float)
        n = x.size
        h = np.diff(x)
        rhs = 6 * (np.diff(y)[1:] / h[1:] - np.diff(y)[:-1] / h[:-1])
        a, b, c = h[:-1].copy(), 2 * (h[:-1] + h[1:]), h[1:].copy()
        d = rhs.copy()
        for i in range(1, n - 2):  # Thomas algorithm
            w = a[i] / b[i - 1]
            b[i] -= w * c[i - 1]
            d[i] -= w * d[i - 1]
        m = np.zeros(n - 2)
        m[-1] = d[-1] / b[-1]
        for i in range(n - 4, -1, -1):
            m[i] = (d[i] - c[i] * m[i + 1]) / b[i]
        self.x, self.y, self.m = x, y, np.concatenate([[0.0], m, [0.0]])

    def ev(self, xq):
        x = self.x
        xc = np.clip(xq, x[0], x[-1])
        i = np.clip(np.searchsorted(x, xc, side="right") - 1, 0, x.size - 2)
        h = x[i + 1] - x[i]
        t = (xc - x[i]) / h
        u = 1 - t
        y0, y1, m0, m1 = self.y[i], self.y[i + 1], self.m[i], self.m[i + 1]
        val = u * y0 + t * y1 + h * h / 6 * ((u**3 - u) * m0 + (t**3 - t) * m1)
        d1 = (y1 - y0) / h + h / 6 * (-(3 * u * u - 1) * m0 + (3 * t * t - 1) * m1)
        return val + d1 * (xq - xc), d1


def numpy_table(wy, wz, ry, rz, *, cant=1 / 40, gauge=1.435, flange_back=1.36, r0=0.46, y_max=0.01, n=401,
                step=4e-4, iterations=20, local=12):
    """The jaxrail contact search, written plainly in NumPy (loop over y): returns Δr(y)."""
    ang = np.arctan(cant)
    ryc, rzc = ry * np.cos(ang) - rz * np.sin(ang), ry * np.sin(ang) + rz * np.cos(ang)
    W, R = NpSpline(wy, wz), NpSpline(ryc, rzc)
    top = R.y.max()
    R.y = R.y - top
    # gauge point: gauge side, 14 mm below the top
    k_top = int(np.argmax(R.y))
    k = np.max(np.nonzero(R.y[:k_top] <= -0.014)[0])
    ug = R.x[k] + (R.x[k + 1] - R.x[k]) * (-0.014 - R.y[k]) / (R.y[k + 1] - R.y[k])
    for _ in range(4):
        v, d = R.ev(np.array([ug]))
        ug = ug - (v[0] + 0.014) / d[0]
    yr = 0.5 * gauge - ug
    yw = 0.5 * flange_back + 0.07
    lo_c = max(wy[np.argmin(wz)] - 1e-3, wy[0] + 1e-3)
    cand = np.arange(lo_c, wy[-1] - 2e-3, step)
    zc = W.ev(cand)[0]

    def gap_slope(s, y, phi):
        zw, dzw = W.ev(s)
        Y, Z = yw + s, -r0 + zw
        c, sn = np.cos(phi), np.sin(phi)
        zr, dzr = R.ev(y + Y * c - Z * sn - yr)
        return Y * sn + Z * c - zr, sn + dzw * c - dzr * (c - dzw * sn)

    def side(y, phi):
        Y, Z = yw + cand, -r0 + zc
        c, sn = np.cos(phi), np.sin(phi)
        u = y + Y * c - Z * sn - yr
        g = Y * sn + Z * c - R.ev(u)[0]
        g[(u <= R.x[0]) | (u >= R.x[-1])] = 1.0
        s0 = cand[np.argmin(g)]
        lo, hi = s0 - 2 * step, s0 + 2 * step
        for _ in range(local):
            mid = 0.5 * (lo + hi)
            if gap_slope(np.array([mid]), y, phi)[1][0] > 0:
                hi = mid
            else:
                lo = mid
        s = 0.5 * (lo + hi)
        g, _ = gap_slope(np.array([s]), y, phi)
        zw = W.ev(np.array([s]))[0][0]
        Yc, Zc = yw + s, -r0 + zw
        dzr = R.ev(np.array([y + Yc * c - Zc * sn - yr]))[1][0]
        return g[0], s, Yc * c - Zc * sn + dzr * (Yc * sn + Zc * c), zw

    out = np.empty(n)
    for i, y in enumerate(np.linspace(-y_max, y_max, n)):
        gl, _, _, _ = side(y, 0.0)
        gr, _, _, _ = side(-y, 0.0)
        phi = (gr - gl) / (2 * yw)
        lo, hi, dx_old = phi - 0.03, phi + 0.03, 0.12
        for _ in range(iterations):
            gl, _, dl, _ = side(y, phi)
            gr, _, dr, _ = side(-y, -phi)
            f, df = gl - gr, dl + dr
            if f < 0:
                lo = phi
            else:
                hi = phi
            dx = f / df
            if lo < phi - dx < hi and abs(2 * dx) <= abs(dx_old):
                phi, dx_old = phi - dx, dx
            else:
                phi, dx_old = 0.5 * (lo + hi), 0.5 * (hi - lo)
        _, _, _, zl = side(y, phi)
        _, _, _, zr_ = side(-y, -phi)
        out[i] = zr_ - zl  # (r0 - zl) - (r0 - zr)
    return out


def numpy_conicity(y, dr, amps, nq=96):
    """EN 15302 Annex B (Klingel), NumPy: turning points by bisection, Gauss–Legendre in θ."""
    x, w = np.polynomial.legendre.leggauss(nq)
    theta, wt = 0.5 * np.pi * x, 0.5 * np.pi * w  # θ in (-π/2, π/2)
    S_grid = np.concatenate([[0.0], np.cumsum(0.5 * (dr[1:] + dr[:-1]) * np.diff(y))])
    S = lambda q: np.interp(q, y, S_grid)  # noqa: E731
    D = lambda q: np.interp(q, y, dr)  # noqa: E731
    out = []
    for A in amps:
        lo, hi = -A, A
        for _ in range(40):  # centre c with S(c - A) = S(c + A)
            c = 0.5 * (lo + hi)
            if S(c + A) - S(c - A) > 0:
                hi = c
            else:
                lo = c
        c = 0.5 * (lo + hi)
        # ψ² = (2/(e r0))(S(ŷ) − S(y)); λ_wave = 2∫dy/ψ; tanγe = 2π² e r0 / λ² (e r0 cancels)
        yq = c + A * np.sin(theta)
        Sm = S(c + A)
        dS = np.maximum(Sm - S(yq), 1e-30)
        integrand = A * np.cos(theta) / np.sqrt(2 * dS)
        half = np.sum(wt * integrand)
        out.append(2 * np.pi**2 / (2 * half) ** 2)
    return np.array(out)


# --------------------------------------------------------------------------- timing helpers
def best_time(fn, repeat):
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t0)
    return min(ts)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="reduced sizes (under a minute)")
    ap.add_argument("--batch", type=int, default=None, help="number of hollow-wear variants")
    args = ap.parse_args(argv)
    batch = args.batch or (64 if args.quick else 1000)
    n_np_variants = 1 if args.quick else 3
    # --quick: the NumPy loop (the baseline, ~25 s per 401-point table) runs on every 10th
    # shift (41 points) and its time is scaled by 401/41 (each shift is an independent solve)
    n_np, stride = (41, 10) if args.quick else (401, 1)
    np_scale = 401 / n_np
    wheel, rail = jr.contact.s1002(), jr.contact.uic60()
    amps = jnp.linspace(1e-3, 6e-3, 10)

    load0 = os.getloadavg()  # the machine is shared: the figures scale with the free CPU
    # (a) single table
    jr.contact.geometry(wheel, rail).delta_r.block_until_ready()
    t_single = best_time(lambda: jr.contact.geometry(wheel, rail).delta_r, 5 if args.quick else 25)
    wy, wz, ry, rz = (np.asarray(a) for a in (wheel.y, wheel.z, rail.y, rail.z))
    t0 = time.perf_counter()
    dr_np = numpy_table(wy, wz, ry, rz, n=n_np)
    t_single_np = (time.perf_counter() - t0) * np_scale
    dr_jax = np.asarray(jr.contact.geometry(wheel, rail).delta_r)[::stride]
    agree = float(np.max(np.abs(dr_np - dr_jax)))

    # (b) batch of hollow-wear variants in one call
    depths = jnp.linspace(0.0, 1.2e-3, batch)
    widths = jnp.linspace(0.03, 0.05, batch)

    @jax.jit
    def tables(d, w):
        return jax.vmap(lambda di, wi: jr.contact.geometry(jr.contact.hollow_wear(wheel, di, wi, 0.003), rail))(d, w)

    tables(depths, widths).delta_r.block_until_ready()
    t_batch = best_time(lambda: tables(depths, widths).delta_r, 1 if args.quick else 2)
    batched = tables(depths, widths)
    worn = [jr.contact.hollow_wear(wheel, depths[i], widths[i], 0.003) for i in range(n_np_variants)]
    worn = [(np.asarray(wv.y), np.asarray(wv.z)) for wv in worn]   # profiles built outside the timer
    t0 = time.perf_counter()
    for wvy, wvz in worn:
        numpy_table(wvy, wvz, ry, rz, n=n_np)
    t_np_per_table = (time.perf_counter() - t0) / n_np_variants * np_scale
    rate = batch / t_batch
    rate_np = 1.0 / t_np_per_table

    # (c) conicity functions for the batch
    conf = jax.jit(jax.vmap(lambda t: jr.contact.conicity_function(t, amps)))
    conf(batched).block_until_ready()
    t_con = best_time(lambda: conf(batched), 3)
    y_np = np.asarray(batched.y[0])
    n_con_np = min(batch, 20 if args.quick else 50)
    t0 = time.perf_counter()
    lam_np = [numpy_conicity(y_np, np.asarray(batched.delta_r[i]), np.asarray(amps)) for i in range(n_con_np)]
    t_con_np = (time.perf_counter() - t0) / n_con_np * batch
    lam_jax = np.asarray(conf(batched))[:n_con_np]
    con_agree = float(np.max(np.abs(np.array(lam_np) - lam_jax)))

    res = {
        "single_table_ms": t_single * 1e3,
        "single_table_numpy_ms": t_single_np * 1e3,
        "single_ratio_vs_numpy": t_single_np / t_single,
        "single_table_max_abs_diff_vs_numpy_m": agree,
        "batch_size": batch,
        "batch_seconds": t_batch,
        "batch_tables_per_s": rate,
        "batch_numpy_tables_per_s": rate_np,
        "batch_ratio_vs_numpy": rate / rate_np,
        "conicity_functions_per_s": batch / t_con,
        "conicity_numpy_functions_per_s": batch / t_con_np,
        "conicity_ratio_vs_numpy": t_con_np / t_con,
        "conicity_max_abs_diff_vs_numpy": con_agree,
        "quick": bool(args.quick),
        "machine": f"{platform.machine()} {os.cpu_count()} cores",
        "jax": jax.__version__,
        "dtype": str(batched.delta_r.dtype),
        "load_average_start": load0,
        "load_average_end": os.getloadavg(),
    }
    rows = [
        ("(a) one table, 401 y", f"{t_single * 1e3:.1f} ms", f"{t_single_np * 1e3:.0f} ms", f"{t_single_np / t_single:.0f}x"),
        (f"(b) {batch} variants, tables/s", f"{rate:.1f}", f"{rate_np:.2f}", f"{rate / rate_np:.0f}x"),
        (f"(c) conicity fns/s ({len(amps)} amps)", f"{batch / t_con:.0f}", f"{batch / t_con_np:.0f}",
         f"{t_con_np / t_con:.0f}x"),
    ]
    print(f"load average {load0[0]:.1f} -> {os.getloadavg()[0]:.1f} ({os.cpu_count()} cores)")
    print(f"{'case':38s} {'jaxrail':>12s} {'NumPy':>12s} {'ratio':>8s}")
    for r in rows:
        print(f"{r[0]:38s} {r[1]:>12s} {r[2]:>12s} {r[3]:>8s}")
    print(f"agreement: Δr max |jax - numpy| = {agree:.2e} m; conicity max diff = {con_agree:.2e}")
    RESULTS.mkdir(exist_ok=True)
    out = RESULTS / ("bench_contact_quick.json" if args.quick else "bench_contact.json")  # quick keeps the full
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")
    return res


if __name__ == "__main__":
    main()
