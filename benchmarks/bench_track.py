"""Track-irregularity synthesis and track-evaluation throughput: jaxrail (jit + vmap) vs NumPy.

    python benchmarks/bench_track.py [--quick]

Synthesis: German-low, four channels, 2000 m at ds = 0.125 m (16001 points per
channel, FFT harmonic set), a batch of seeds; NumPy baseline: the same
random-phase FFT synthesis with numpy.fft, one sample at a time.  Also the
direct harmonic sum (300 harmonics, [Loco-hunting]'s ride setting) and the cost of
evaluating a curved irregular `Track` (TrackState at many s, as a time
integrator does).  Prints a table and writes benchmarks/results/bench_track.json.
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
from jaxrail import track as T

LENGTH, DS = 2000.0, 0.125


def _time(fn, repeat=3):
    fn()  # compile / warm up
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def numpy_amplitudes(sp, length=LENGTH, ds=DS):
    """Harmonic amplitudes sqrt(2 S dOmega) on the FFT grid (computed once; seed-independent)."""
    lo, hi = sp.wavelengths
    n = int(round(length / ds)) + 1
    k = np.arange(n // 2 + 1)
    om = 2 * np.pi * k / (n * ds)
    d_om = 2 * np.pi / (n * ds)
    band = (om >= 2 * np.pi / hi) & (om <= 2 * np.pi / lo) & (k > 0)
    amp = np.zeros((4, k.size))
    for i, c in enumerate(T.CHANNELS):
        amp[i, band] = np.sqrt(2 * np.asarray(sp.psd(c, om[band])) * d_om)
    return n, amp


def numpy_sample(rng, n, amp):
    theta = rng.uniform(0, 2 * np.pi, amp.shape)
    return np.fft.irfft(0.5 * n * amp * np.exp(1j * theta), n, axis=-1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    batch = 16 if args.quick else 128
    sp = T.spectrum("german-low")
    n_pts = int(round(LENGTH / DS)) + 1
    rows = {}

    seeds = jnp.arange(batch)
    f_samp = jax.jit(jax.vmap(lambda k: T.sample(sp, LENGTH, k, ds=DS)[1]))
    t = _time(lambda: f_samp(seeds).block_until_ready())
    rows["synthesis_jax_samples_per_s"] = batch / t
    f_batch = jax.jit(lambda k: T.irregularities(sp, LENGTH, k, ds=DS).m)
    t = _time(lambda: f_batch(seeds).block_until_ready())
    rows["irregularity_with_spline_fit_jax_per_s"] = batch / t
    f_one = jax.jit(lambda k: T.irregularity(sp, LENGTH, k, ds=DS).values)
    t1 = _time(lambda: f_one(jnp.asarray(0)).block_until_ready())
    rows["synthesis_jax_single_s"] = t1
    rng = np.random.default_rng(0)
    n_np, amp = numpy_amplitudes(sp)
    tn = _time(lambda: [numpy_sample(rng, n_np, amp) for _ in range(batch)])
    rows["synthesis_numpy_samples_per_s"] = batch / tn
    rows["synthesis_ratio_jax_batch_vs_numpy"] = rows["synthesis_jax_samples_per_s"] / rows["synthesis_numpy_samples_per_s"]

    nh = 300
    f_h = jax.jit(lambda k: T.irregularity("erri-b176-low", LENGTH, k, ds=DS, wavelengths=(1.0, 139.0),
                                           n_harmonics=nh).values)
    rows["harmonic_sum_300_single_s"] = _time(lambda: f_h(jnp.asarray(0)).block_until_ready())

    irr = T.irregularity(sp, LENGTH, 0, ds=DS)
    tr = T.curve(1000.0, 0.1, length=800.0, transition=300.0, irregularity=irr, start=200.0)
    n_eval = 100_000 if not args.quick else 20_000
    s = jnp.linspace(0.0, LENGTH, n_eval)
    ev = jax.jit(jax.vmap(lambda tr, x: tr(x), in_axes=(None, 0)))
    te = _time(lambda: ev(tr, s).roll.block_until_ready())
    rows["track_states_per_s"] = n_eval / te

    meta = {"device": str(jax.devices()[0]), "platform": platform.platform(), "cpu_count": os.cpu_count(),
            "batch": batch, "points_per_channel": n_pts, "x64": bool(jax.config.jax_enable_x64),
            "quick": args.quick}
    print(f"{'quantity':45s} value")
    for k, v in rows.items():
        print(f"{k:45s} {v:.4g}")
    out = os.path.join(os.path.dirname(__file__), "results", "bench_track_quick.json" if args.quick else "bench_track.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as fh:
        json.dump(rows | meta, fh, indent=2)
    print("wrote", out)


if __name__ == "__main__":
    main()
