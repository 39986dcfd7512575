"""Creep-law throughput: jaxrail (jit + vmap) vs a vectorised NumPy implementation of
the same formulas, in the same process; FASTSIM accuracy-cost table vs grid size.

    python benchmarks/bench_creep.py [--quick] [--n N]

Prints a table and writes benchmarks/results/bench_creep.json (keys
polach_evals_per_s, she_evals_per_s, fastsim_evals_per_s (10x10), ...).
Target (issue 3): Polach and SHE >= 1e7 contact evaluations/s on the 2-core CPU.

Three paths for the Kalker coefficients of the saturating laws:
* ``<law>_evals_per_s``: the default call, C_ij(a/b, nu) computed inside the call by the
  fast path of `kalker_coefficients` (quintic Hermite table, docs/creep.md);
* ``<law>_exact_kalker_evals_per_s``: C_ij computed inside the call by ``method="exact"``
  (the evaluation used before the fast path existed);
* ``<law>_precomputed_kalker_evals_per_s``: C_ij passed in (``kalker=``).
The machine is shared with other jobs: the load average before and after is recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxrail  # noqa: F401  (x64)
from jaxrail.contact import kalker as _k
from jaxrail.contact.creep import BLOCK_SIZE
from jaxrail.contact.kalker import kalker_coefficients
from jaxrail.contact.creep import Fastsim, KalkerLinear, Polach, ShenHedrickElkins, VermeulenJohnson
from jaxrail.contact.fastsim import fastsim_normalized, uniform_strips

G, NU, MU = 8.0e10, 0.28, 0.3


def inputs(n, seed=0):
    rng = np.random.default_rng(seed)
    xi = rng.normal(0, 3e-3, n)
    eta = rng.normal(0, 3e-3, n)
    phi = rng.normal(0, 0.3, n)
    N = rng.uniform(2e4, 1.2e5, n)
    a = rng.uniform(3e-3, 8e-3, n)
    b = a / rng.uniform(0.4, 2.5, n)
    return xi, eta, phi, N, a, b


def timeit(fn, repeats):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        jax.block_until_ready(out)
        best = min(best, time.perf_counter() - t0)
    return best


# ----------------------------------------------------------------------------- NumPy baseline
def np_kalker(g, nu):
    """Same spline in ln(a/b) and CONTACT nu-parabola as jaxrail (inside the table)."""
    t = np.clip(np.log(g), _k._T_MIN, _k._T_MAX)
    knots = _k._KNOTS
    i = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, knots.size - 2)
    h = (knots[i + 1] - knots[i])[:, None]
    tt = ((t - knots[i]))[:, None] / h
    u = 1 - tt
    y, m2 = _k._LOGC, _k._M2
    logc = u * y[i] + tt * y[i + 1] + h * h / 6 * ((u**3 - u) * m2[i] + (tt**3 - tt) * m2[i + 1])
    c = np.exp(logc).reshape(-1, 4, 3)
    w0, w1, w2 = 8 * (nu - .25) * (nu - .5), -16 * nu * (nu - .5), 8 * nu * (nu - .25)
    C = 1.0 / (w0 / c[..., 0] + w1 / c[..., 1] + w2 / c[..., 2])
    return C[:, 0], C[:, 1], C[:, 2], C[:, 3]


def np_linear(xi, eta, phi, N, a, b):
    c11, c22, c23, c33 = np_kalker(a / b, NU)
    ab = a * b
    f11, f22, f23, f33 = G * ab * c11, G * ab * c22, G * ab * np.sqrt(ab) * c23, G * ab * ab * c33
    return -f11 * xi, -f22 * eta - f23 * phi, f23 * eta - f33 * phi, f11


def np_she(xi, eta, phi, N, a, b, eps=1e-9):
    fx, fy, mz, f11 = np_linear(xi, eta, phi, N, a, b)
    u = np.sqrt(fx * fx + fy * fy + (f11 * eps) ** 2) / (MU * N)
    r = np.where(u < 3, 1 - u / 3 + u * u / 27, 1 / np.maximum(u, 3))
    return r * fx, r * fy, r * mz


def np_polach(xi, eta, phi, N, a, b, eps=1e-9):
    c11, c22, c23, c33 = np_kalker(a / b, NU)
    s1 = np.sqrt((eta + phi * a) ** 2 + eps**2)
    s0 = np.sqrt(eta**2 + eps**2)
    syc = s0 + eps * np.logaddexp(0, (s1 - s0) / eps)
    sc = np.sqrt(xi**2 + syc**2)
    s = np.sqrt(xi**2 + eta**2 + eps**2)
    w = np.sqrt((c11 * xi) ** 2 + (c22 * eta) ** 2 + (c11 * eps) ** 2)
    mun = MU * N
    e = np.pi * G * a * b * (w / s) * sc / (4 * mun)
    F = 2 * mun / np.pi * (e / (1 + e * e) + np.arctan(e))
    ks = 1 + 6.3 * (1 - np.exp(-a / b))
    ab = a * b
    ep = 8 * b * np.sqrt(ab) * G * c23 * syc / (3 * ks * mun)
    e2 = ep * ep
    d = (e2 - 1) / (e2 + 1)
    fys = 9 / 16 * a * mun * ks * (ep * (-d**3 / 3 + d**2 / 2 - 1 / 6) + 8 * ep * e2 / (1 + e2) ** 3 / 3)
    Fx = -F * c11 * xi * s / (w * sc)
    Fy = -F * c22 * eta * s / (w * sc) - fys * phi / sc
    red = 0.5 * (1 / (1 + e * e) + np.arctan(e) / e)
    Mz = red * (G * ab * np.sqrt(ab) * c23 * eta - G * ab * ab * c33 * phi)
    return Fx, Fy, Mz


def np_fastsim(xi, eta, phi, N, a, b, n):
    c11, c22, c23, _ = np_kalker(a / b, NU)
    L1, L2 = 8 * a / (3 * c11 * G), 8 * a / (3 * c22 * G)
    L3 = np.pi * a * np.sqrt(a / b) / (4 * c23 * G)
    muz0 = MU * 2 * N / (np.pi * a * b)
    ux, uy = (a * xi / (muz0 * L1))[:, None], (a * eta / (muz0 * L2))[:, None]
    fx, fy = (a * b * phi / (muz0 * L3))[:, None], (a * a * phi / (muz0 * L3))[:, None]
    y, dy = uniform_strips(n)
    x0 = np.sqrt(1 - y * y)
    dx = 2 * x0 / n
    sx = ux - y * fx
    px = np.zeros((xi.size, n))
    py = np.zeros_like(px)
    tx = np.zeros(xi.size)
    ty = np.zeros(xi.size)
    for k in range(n):
        xp = x0 if k == 0 else x0 - (k - 0.5) * dx
        x = x0 - (k + 0.5) * dx
        hh = xp - x
        px = px - sx * hh
        py = py - (uy + fy * 0.5 * (xp + x)) * hh
        g = 1 - x * x - y * y
        q = (px * px + py * py) / (g * g)
        f = 1 / np.sqrt(1 + 1e-3 * np.logaddexp(0, (q - 1) / 1e-3))
        px, py = px * f, py * f
        tx += (px * dx * dy).sum(1)
        ty += (py * dx * dy).sum(1)
    return MU * N * tx * 2 / np.pi, MU * N * ty * 2 / np.pi


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="small sizes (< 1 minute)")
    ap.add_argument("--n", type=int, default=None, help="contacts per batch (default 1e6, quick 2e5)")
    args = ap.parse_args()
    n = args.n or (200_000 if args.quick else 1_000_000)
    n_fs = n // 4 if args.quick else n // 2
    repeats = 3 if args.quick else 7
    xi, eta, phi, N, a, b = inputs(n)
    dev = jax.devices()[0]
    load0 = os.getloadavg()  # the machine is shared: the figures scale with the free CPU

    def jax_rate(law, m):
        f = jax.jit(lambda *c: law((c[0], c[1], c[2]), c[3], c[4], c[5], G, NU)[:3])
        arrs = [jnp.asarray(v[:m]) for v in (xi, eta, phi, N, a, b)]
        jax.block_until_ready(f(*arrs))  # compile
        return m / timeit(lambda: f(*arrs), repeats)

    def np_rate(fn, m, reps=None):
        arrs = [v[:m] for v in (xi, eta, phi, N, a, b)]
        return m / timeit(lambda: fn(*arrs), reps or max(1, repeats - 2))

    def jax_rate_pre(law, m):
        """Kalker coefficients precomputed per contact (e.g. tabulated along a contact table)."""
        f = jax.jit(lambda *c: law((c[0], c[1], c[2]), c[3], c[4], c[5], G, NU, kalker=c[6:])[:3])
        arrs = [jnp.asarray(v[:m]) for v in (xi, eta, phi, N, a, b)]
        arrs += list(jax.jit(kalker_coefficients)(arrs[4] / arrs[5], NU))
        jax.block_until_ready(f(*arrs))
        return m / timeit(lambda: f(*arrs), repeats)

    def jax_rate_exact(law, m):
        """Kalker coefficients computed in the call by the exact (pre-fast-path) evaluation."""
        def call(*c):
            C = kalker_coefficients(c[4] / c[5], NU, method="exact")
            return law((c[0], c[1], c[2]), c[3], c[4], c[5], G, NU, kalker=C)[:3]
        f = jax.jit(call)
        arrs = [jnp.asarray(v[:m]) for v in (xi, eta, phi, N, a, b)]
        jax.block_until_ready(f(*arrs))
        return m / timeit(lambda: f(*arrs), repeats)

    def kalker_rate(method, m):
        f = jax.jit(lambda g: kalker_coefficients(g, NU, method=method))
        g = jnp.asarray(a[:m] / b[:m])
        jax.block_until_ready(f(g))
        return m / timeit(lambda: f(g), repeats)

    rows = []
    res = {}
    laws = [("kalker_linear", KalkerLinear(), lambda *c: np_linear(*c)[:3], n),
            ("she", ShenHedrickElkins(mu=MU), np_she, n),
            ("polach", Polach(mu=MU), np_polach, n),
            ("vj", VermeulenJohnson(mu=MU), None, n),
            ("fastsim", Fastsim(mu=MU, nx=10, ny=10), lambda *c: np_fastsim(*c, 10), n_fs),
            ("fastsim_20x20", Fastsim(mu=MU, nx=20, ny=20), lambda *c: np_fastsim(*c, 20), n_fs // 4)]
    for name, law, npf, m in laws:
        r = jax_rate(law, m)
        rn = np_rate(npf, min(m, 200_000)) if npf is not None else float("nan")
        res[f"{name}_evals_per_s"] = r
        res[f"numpy_{name}_evals_per_s"] = rn
        res[f"{name}_speedup_vs_numpy"] = r / rn
        rows.append((name, m, r, rn, r / rn))

    for method in ("fast", "exact"):
        r = kalker_rate(method, n)
        res[f"kalker_coefficients_{method}_evals_per_s"] = r
        rows.append((f"kalker_coeffs ({method})", n, r, float("nan"), float("nan")))
    for name, law in (("kalker_linear", KalkerLinear()), ("she", ShenHedrickElkins(mu=MU)), ("polach", Polach(mu=MU))):
        r = jax_rate_exact(law, n)
        res[f"{name}_exact_kalker_evals_per_s"] = r
        rows.append((name + " (exact C_ij)", n, r, float("nan"), float("nan")))
        r = jax_rate_pre(law, n)
        res[f"{name}_precomputed_kalker_evals_per_s"] = r
        rows.append((name + " (C_ij given)", n, r, float("nan"), float("nan")))

    # FASTSIM accuracy-cost table vs grid size (reference: 160 x 160, same cases)
    cases = np.array([[0.0, -2.0, 2.0, 4.0], [1.0, -2.0, 2.0, 4.0], [1.0, -2.0, 2.0, 1.0],
                      [0.3, 0.2, 0.1, 0.15], [2.0, 1.0, 0.0, 0.0]])

    def norm_forces(ng):
        y, dy = uniform_strips(ng)
        f = jax.jit(jax.vmap(lambda c: jnp.stack(fastsim_normalized(c[0], c[1], c[2], c[3], nx=ng, y=y, dy=dy)[:2])))
        return np.asarray(f(jnp.asarray(cases))), f

    ref, _ = norm_forces(160)
    acc = []
    for ng in (5, 10, 20, 40):
        val, _ = norm_forces(ng)
        err = float(np.max(np.abs(val - ref)))
        law = Fastsim(mu=MU, nx=ng, ny=ng)
        rate = jax_rate(law, max(2000, n_fs // (ng * ng // 25 + 1)))
        acc.append({"grid": f"{ng}x{ng}", "max_abs_error_T": err, "evals_per_s": rate})
    res["fastsim_accuracy_cost"] = acc
    res.update(load_average_start=load0, load_average_end=os.getloadavg(), block_size=BLOCK_SIZE,
               n_contacts=n, dtype=str(jnp.zeros(()).dtype), device=str(dev), platform=platform.platform(),
               cpu_count=os.cpu_count(), quick=bool(args.quick), jax_version=jax.__version__,
               target_polach_she_evals_per_s=1e7)

    print(f"\ncreep laws, {dev}, {res['dtype']}, batch up to {n:,} contacts, load average "
          f"{load0[0]:.1f} -> {res['load_average_end'][0]:.1f} (2 cores)")
    print(f"{'law':<22}{'batch':>10}{'jaxrail eval/s':>17}{'numpy eval/s':>15}{'ratio':>8}")
    for name, m, r, rn, q in rows:
        print(f"{name:<22}{m:>10,}{r:>17.3e}{rn:>15.3e}{q:>8.1f}")
    print("\nFASTSIM accuracy vs grid (max |T - T_160x160| over 5 normalised cases, T = F/(mu N))")
    print(f"{'grid':<8}{'max err':>10}{'eval/s':>12}")
    for row in acc:
        print(f"{row['grid']:<8}{row['max_abs_error_T']:>10.4f}{row['evals_per_s']:>12.3e}")
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results",
                       "bench_creep_quick.json" if args.quick else "bench_creep.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as fh:
        json.dump(res, fh, indent=2)
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
