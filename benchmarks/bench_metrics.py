"""Index throughput: every index of jaxrail.metrics for a population of runs in one
batched (jit + vmap) call, beside a SciPy/NumPy loop over the runs with the same
definitions, in the same process.

    python benchmarks/bench_metrics.py [--quick] [--runs N] [--seconds T] [--no-float32]

Per run (T = 20 s at 400 Hz, 8000 samples; synthetic signals, 19 channels):
carbody lateral/vertical acceleration at front/middle/rear, one bogie-frame
lateral acceleration, one wheelset's ΣY, one wheel's Y and Q, a contact position
and wear-number series, the six creep quantities of one contact, the forward speed.
Indices per run (20): Sperling lateral + vertical at front and rear (GB/T form),
N_MV at front/middle/rear (y, z; Wd/Wb by FFT) and [Bogie-GSA]'s norm, GB/T 5599
max AP(t) and longest run, A_high, EN 14363 frame-acceleration and ΣY stability,
track shift force, Y/Q, wheel unloading, wheelset lateral force, HWI (exact),
Γ_W, DELR.

Prints a table and writes benchmarks/results/bench_metrics.json (keys
batch_seconds, ratio_vs_numpy, numpy_seconds, compile_seconds, index_seconds,
max_rel_difference_vs_numpy, float32 {batch_seconds, ratio_vs_numpy, ...} from a
JAXRAIL_X64=0 child process, load averages, ...).
Target (issue 7): the batched JAX evaluation faster than the SciPy/NumPy loop on the
2-core machine and under 5 s total for 1000 runs x 20 s at 400 Hz.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.fft as sfft
import scipy.signal as ss

import jaxrail  # noqa: F401  (x64)
import jaxrail.metrics as M

FS = 400.0
DT = 1.0 / FS
SPEED = 300 / 3.6     # m/s, EN 14363 windows
Q0 = 65e3             # static wheel load [N]
M_BOGIE = 2400.0      # kg
F0 = 3.5              # Hz ([Loco-hunting])
CHANNELS = ["ay_f", "az_f", "ay_m", "az_m", "ay_r", "az_r", "frame", "sumY", "Y", "Q", "yc", "tg",
            "Fx", "Fy", "Mz", "xi", "eta", "phi", "v"]
INDICES = ["W_lat_front", "W_vert_front", "W_lat_rear", "W_vert_rear", "nmv_front", "nmv_middle", "nmv_rear",
           "comfort_norm", "gbt_ap_max", "gbt_longest_run", "a_high", "en14363_accel", "en14363_force",
           "track_shift_force", "derailment", "unloading", "wheelset_force", "hwi", "gamma_w", "delr"]


# ----------------------------------------------------------------------------- synthetic runs
def synth(n_runs: int, n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    R = lambda lo, hi: rng.uniform(lo, hi, (n_runs, 1))  # noqa: E731
    lp = ss.butter(2, 15.0, fs=FS, output="sos")

    def noise(scale):
        return ss.sosfilt(lp, rng.normal(0.0, 1.0, (n_runs, n)), axis=-1) * scale

    def tones(a, f):
        return a * np.sin(2 * np.pi * f * t + R(0, 2 * np.pi))

    burst = np.exp(-((t - R(6, 14)) / R(1, 4)) ** 2)
    fh = R(3.0, 8.0)
    hunt = np.sin(2 * np.pi * fh * t)
    out = {}
    for pos in "fmr":
        out[f"ay_{pos}"] = tones(R(0.05, 0.4), R(0.8, 1.5)) + 0.3 * burst * hunt * R(0, 1) + noise(0.3)
        out[f"az_{pos}"] = tones(R(0.1, 0.5), R(1.0, 2.0)) + tones(0.1, 8.0) + noise(0.4)
    out["frame"] = R(0, 12) * burst * hunt + noise(2.0)
    out["sumY"] = R(0, 2e4) * burst * hunt + noise(3e3) + 2e3
    out["Y"] = 0.5 * out["sumY"] + noise(1e3)
    out["Q"] = Q0 + noise(6e3) + 5e3 * burst * hunt
    out["yc"] = 3e-3 * R(0.2, 1.0) * burst * hunt + noise(1e-3)
    out["tg"] = 40.0 + 60.0 * np.abs(burst * hunt) + np.abs(noise(10.0))
    out["Fx"], out["Fy"], out["Mz"] = noise(5e3), noise(5e3), noise(50.0)
    out["xi"], out["eta"], out["phi"] = noise(1e-3), noise(1e-3), noise(0.05)
    v0 = R(60.0, 90.0)
    out["v"] = v0 - R(0.01, 0.2) * t + 0.01 * noise(1.0)
    return {k: np.ascontiguousarray(out[k]) for k in CHANNELS}


# ----------------------------------------------------------------------------- jaxrail
def jax_indices(s: dict) -> dict:
    d = {}
    d["W_lat_front"] = M.sperling(s["ay_f"], DT, "lateral")
    d["W_vert_front"] = M.sperling(s["az_f"], DT, "vertical")
    d["W_lat_rear"] = M.sperling(s["ay_r"], DT, "lateral")
    d["W_vert_rear"] = M.sperling(s["az_r"], DT, "vertical")
    n_f = M.nmv(None, s["ay_f"], s["az_f"], DT)
    n_m = M.nmv(None, s["ay_m"], s["az_m"], DT)
    n_r = M.nmv(None, s["ay_r"], s["az_r"], DT)
    d["nmv_front"], d["nmv_middle"], d["nmv_rear"] = n_f, n_m, n_r
    d["comfort_norm"] = M.comfort_norm(n_f, n_m, n_r)
    fa = M.butter_filter(s["frame"], DT, (0.5, 10.0), "bandpass")
    g = M.gbt5599_stability(fa, DT, prefiltered=True, series=False)
    d["gbt_ap_max"], d["gbt_longest_run"] = g.value, g.longest_run
    d["a_high"] = M.a_high(fa, DT, prefiltered=True)
    d["en14363_accel"] = M.en14363_stability(s["frame"], DT, speed=SPEED, f0=F0, quantity="acceleration",
                                             bogie_mass=M_BOGIE).value
    d["en14363_force"] = M.en14363_stability(s["sumY"], DT, speed=SPEED, f0=F0, static_wheel_load=Q0).value
    d["track_shift_force"] = M.track_shift_force(s["sumY"], DT, speed=SPEED, static_wheel_load=Q0).value
    d["derailment"] = M.derailment_coefficient(s["Y"], s["Q"], DT, speed=SPEED).value
    d["unloading"] = M.wheel_unloading(s["Q"], DT, static_load=Q0).value
    d["wheelset_force"] = M.wheelset_lateral_force(s["sumY"], DT, axle_load=2 * Q0).value
    d["hwi"] = M.hollow_wear_index(s["yc"], s["tg"]).value
    d["gamma_w"] = M.energy_wear_index(s["Fx"], s["Fy"], s["Mz"], s["xi"], s["eta"], s["phi"], DT)
    d["delr"] = M.delr(s["v"], DT)
    return d


# ----------------------------------------------------------------------------- SciPy / NumPy, same definitions
_SOS = {}


def np_butter(x, cutoff, btype):
    key = (cutoff, btype)
    if key not in _SOS:
        sos = ss.butter(4, cutoff, btype, fs=FS, output="sos")
        _SOS[key] = (sos, ss.sosfilt_zi(sos))
    sos, zi = _SOS[key]
    return ss.sosfilt(sos, x, zi=zi * x[0])[0]


def np_weighting(name, f):
    s = 2j * np.pi * f
    h = np.ones_like(s)
    for (b0, b1, b2), (a0, a1, a2) in M.filters._analog_biquads(name):
        h = h * (b0 + b1 * s + b2 * s * s) / (a0 + a1 * s + a2 * s * s)
    return h


_WCACHE = {}


def np_weighted(x, name):
    n = x.size
    if (name, n) not in _WCACHE:
        _WCACHE[(name, n)] = np_weighting(name, np.fft.rfftfreq(n, DT))
    return sfft.irfft(sfft.rfft(x) * _WCACHE[(name, n)], n)


def np_F(f, vertical):
    c, f1, k2, f2 = (0.325, 5.9, 400.0, 20.0) if vertical else (0.8, 5.4, 650.0, 26.0)
    with np.errstate(divide="ignore"):
        return np.where(f < f1, c * f * f, np.where(f <= f2, k2 / (f * f), 1.0))


def np_sperling(x, vertical):
    x = x - x.mean()
    n = x.size
    a = 2 * np.abs(sfft.rfft(x)) / n
    f = np.fft.rfftfreq(n, DT)
    band = (f >= 0.5) & (f <= 40.0)
    return 3.57 * np.sum(a[band] ** 3 * np_F(f[band], vertical) / f[band]) ** 0.1


def np_nmv(ay, az):
    w = 2000

    def p95(x, name):
        aw = np_weighted(x, name)
        r = np.sqrt((aw[: aw.size // w * w].reshape(-1, w) ** 2).mean(1))
        return np.percentile(r, 95)

    return 6 * np.sqrt(p95(ay, "Wd") ** 2 + p95(az, "Wb") ** 2)


def np_peaks(a, limit=8.0, m=6):
    pos = a >= 0
    starts = np.r_[0, np.flatnonzero(pos[1:] != pos[:-1]) + 1]
    peaks = np.maximum.reduceat(np.abs(a), starts)
    ap = np.lib.stride_tricks.sliding_window_view(peaks, m).min(1).max() if peaks.size >= m else 0.0
    ex = np.r_[False, peaks >= limit, False]
    d = np.flatnonzero(ex[1:] != ex[:-1])
    run = (d[1::2] - d[0::2]).max() if d.size else 0
    return ap, run


def np_windows(x, w, s):
    c = np.r_[0.0, np.cumsum(x)]
    st = np.arange((x.size - w) // s + 1) * s
    return (c[st + w] - c[st]) / w


def np_dist(window, step):
    ds = SPEED * DT
    return max(1, int(round(window / ds))), max(1, int(np.floor(step / ds + 1e-9)))


def np_two_sided(x):
    return max(abs(np.percentile(x, 99.85)), abs(np.percentile(x, 0.15)))


def np_hwi(y, tg):
    lo, hi = np.percentile(y, [0.15, 99.85])
    k = np.floor((y + 0.04) / 0.5e-3).astype(int)
    keep = (y >= lo) & (y <= hi) & (k >= 0) & (k < 160)
    wwn = np.bincount(k[keep], weights=tg[keep], minlength=160) / keep.sum()
    return wwn.max() / (hi - lo)


def np_indices(s: dict) -> dict:
    d = {}
    d["W_lat_front"] = np_sperling(s["ay_f"], False)
    d["W_vert_front"] = np_sperling(s["az_f"], True)
    d["W_lat_rear"] = np_sperling(s["ay_r"], False)
    d["W_vert_rear"] = np_sperling(s["az_r"], True)
    n_f, n_m, n_r = np_nmv(s["ay_f"], s["az_f"]), np_nmv(s["ay_m"], s["az_m"]), np_nmv(s["ay_r"], s["az_r"])
    d["nmv_front"], d["nmv_middle"], d["nmv_rear"] = n_f, n_m, n_r
    d["comfort_norm"] = np.sqrt(n_f ** 2 + n_m ** 2 + n_r ** 2)
    fa = np_butter(s["frame"], (0.5, 10.0), "bandpass")
    d["gbt_ap_max"], d["gbt_longest_run"] = np_peaks(fa)
    d["a_high"] = np.percentile(np.abs(fa), 99.85)
    w, st = np_dist(100.0, 10.0)
    band = (F0 - 2, F0 + 2)
    d["en14363_accel"] = np.sqrt(np_windows(np_butter(s["frame"], band, "bandpass") ** 2, w, st)).max()
    d["en14363_force"] = np.sqrt(np_windows(np_butter(s["sumY"], band, "bandpass") ** 2, w, st)).max()
    w2, st2 = np_dist(2.0, 0.5)
    d["track_shift_force"] = np_two_sided(np_windows(np_butter(s["sumY"], 20.0, "lowpass"), w2, st2))
    ratio = s["Y"] / np.maximum(s["Q"], 100.0)
    d["derailment"] = np_two_sided(np_windows(np_butter(ratio, 20.0, "lowpass"), w2, st2))
    d["unloading"] = np.max((Q0 - np_butter(s["Q"], 20.0, "lowpass")) / Q0)
    d["wheelset_force"] = np.max(np.abs(s["sumY"]))
    d["hwi"] = np_hwi(s["yc"], s["tg"])
    p = np.abs(s["Fx"] * s["xi"]) + np.abs(s["Fy"] * s["eta"]) + np.abs(s["Mz"] * s["phi"])
    d["gamma_w"] = np.sqrt(np.trapezoid(p * p, dx=DT) / ((p.size - 1) * DT))
    v = s["v"]
    d["delr"] = (v[-1] ** 2 - v[0] ** 2) / (2 * (v.size - 1) * DT)
    return d


# ----------------------------------------------------------------------------- main
def best_of(fn, repeats):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="100 runs (< 1 minute)")
    ap.add_argument("--runs", type=int, default=None, help="population size (default 1000, quick 100)")
    ap.add_argument("--seconds", type=float, default=20.0, help="record length [s] at 400 Hz")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--float32", action="store_true", help="evaluate in float32 (signals cast)")
    ap.add_argument("--no-float32", action="store_true", help="skip the float32 run (a JAXRAIL_X64=0 subprocess)")
    ap.add_argument("--emit-json", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--no-breakdown", action="store_true", help="skip the per-index timing")
    args = ap.parse_args()
    n_runs = args.runs or (100 if args.quick else 1000)
    n = int(round(args.seconds * FS))
    dtype = jnp.float32 if (args.float32 or not jax.config.jax_enable_x64) else jnp.float64
    load_before = os.getloadavg()

    data = synth(n_runs, n)
    jdata = {k: jnp.asarray(v, dtype=dtype) for k, v in data.items()}
    batched = jax.jit(jax.vmap(jax_indices))

    t0 = time.perf_counter()
    jax.block_until_ready(batched(jdata))
    compile_s = time.perf_counter() - t0
    batch_s = best_of(lambda: batched(jdata), args.repeats)
    jres = {k: np.asarray(v) for k, v in batched(jdata).items()}
    if args.emit_json:  # the float32 child: hand the figures back to the parent
        print(json.dumps(dict(batch_seconds=batch_s, compile_seconds=compile_s, dtype=str(jnp.zeros(()).dtype),
                              indices={k: jres[k].astype(float).tolist() for k in INDICES})))
        return

    def numpy_loop():
        rows = [np_indices({k: data[k][i] for k in CHANNELS}) for i in range(n_runs)]
        return {k: np.array([r[k] for r in rows]) for k in INDICES}

    np_indices({k: data[k][0] for k in CHANNELS})  # warm caches
    numpy_s = best_of(numpy_loop, max(1, args.repeats - 1))
    nres = numpy_loop()
    agree = {k: float(np.max(np.abs(jres[k] - nres[k]) / np.maximum(np.abs(nres[k]), 1e-300))) for k in INDICES}

    breakdown = {}
    if not args.no_breakdown:
        groups = {
            "sperling (4 signals)": lambda s: [
                M.sperling(s["ay_f"], DT, "lateral"), M.sperling(s["az_f"], DT, "vertical"),
                M.sperling(s["ay_r"], DT, "lateral"), M.sperling(s["az_r"], DT, "vertical")],
            "nmv (3 positions)": lambda s: [M.nmv(None, s[f"ay_{p}"], s[f"az_{p}"], DT) for p in "fmr"],
            "bandpass 0.5-10 Hz": lambda s: M.butter_filter(s["frame"], DT, (0.5, 10.0), "bandpass"),
            "gbt5599 + a_high (incl. filter)": lambda s: [
                M.gbt5599_stability(s["frame"], DT, series=False).value, M.a_high(s["frame"], DT)],
            "gbt5599 with AP(t) series": lambda s: M.gbt5599_stability(s["frame"], DT).ap,
            "en14363 (2 signals)": lambda s: [
                M.en14363_stability(s["frame"], DT, speed=SPEED, f0=F0, quantity="acceleration",
                                    bogie_mass=M_BOGIE).value,
                M.en14363_stability(s["sumY"], DT, speed=SPEED, f0=F0, static_wheel_load=Q0).value],
            "track shift + Y/Q + unloading + H": lambda s: [
                M.track_shift_force(s["sumY"], DT, speed=SPEED, static_wheel_load=Q0).value,
                M.derailment_coefficient(s["Y"], s["Q"], DT, speed=SPEED).value,
                M.wheel_unloading(s["Q"], DT, static_load=Q0).value,
                M.wheelset_lateral_force(s["sumY"], DT, axle_load=2 * Q0).value],
            "hwi exact": lambda s: M.hollow_wear_index(s["yc"], s["tg"]).value,
            "hwi smooth": lambda s: M.hollow_wear_index_smooth(s["yc"], s["tg"]).value,
            "gamma_w + delr": lambda s: [
                M.energy_wear_index(s["Fx"], s["Fy"], s["Mz"], s["xi"], s["eta"], s["phi"], DT), M.delr(s["v"], DT)],
        }
        for name, fn in groups.items():
            f = jax.jit(jax.vmap(fn))
            jax.block_until_ready(f(jdata))
            breakdown[name] = best_of(lambda: f(jdata), args.repeats)

    res = dict(
        batch_seconds=batch_s,
        ratio_vs_numpy=numpy_s / batch_s,
        numpy_seconds=numpy_s,
        compile_seconds=compile_s,
        runs_per_second=n_runs / batch_s,
        n_runs=n_runs,
        n_samples=n,
        record_seconds=args.seconds,
        sample_rate_hz=FS,
        n_channels=len(CHANNELS),
        n_indices=len(INDICES),
        max_rel_difference_vs_numpy=agree,
        index_seconds=breakdown,
        target_batch_seconds=5.0,
        dtype=str(jnp.zeros((), dtype).dtype),
        device=str(jax.devices()[0]),
        platform=platform.platform(),
        cpu_count=os.cpu_count(),
        load_average_before=load_before,
        load_average_after=os.getloadavg(),
        quick=bool(args.quick),
        jax_version=jax.__version__,
        numpy_baseline="per-run loop: scipy.signal.sosfilt (steady-state zi), scipy.fft, numpy percentile/bincount/"
                       "reduceat/cumsum windows; same definitions and parameters",
    )
    print(f"\njaxrail.metrics, {n_runs} runs x {args.seconds:g} s at {FS:g} Hz ({n} samples), "
          f"{len(CHANNELS)} channels, {len(INDICES)} indices, {res['dtype']}, {res['device']}")
    print(f"  batched jit+vmap : {batch_s:8.3f} s   (compile {compile_s:.1f} s)")
    print(f"  SciPy/NumPy loop : {numpy_s:8.3f} s   ratio {numpy_s / batch_s:.2f}x")
    if not args.no_float32 and jax.config.jax_enable_x64:
        cmd = [sys.executable, os.path.abspath(__file__), "--runs", str(n_runs), "--seconds", str(args.seconds),
               "--repeats", str(args.repeats), "--no-breakdown", "--emit-json"]
        child = subprocess.run(cmd, env=dict(os.environ, JAXRAIL_X64="0"), capture_output=True, text=True, check=True)
        r32 = json.loads(child.stdout.strip().splitlines()[-1])
        rel = {k: float(np.max(np.abs(np.asarray(r32["indices"][k]) - jres[k]) / np.maximum(np.abs(jres[k]), 1e-300)))
               for k in INDICES}
        res["float32"] = dict(batch_seconds=r32["batch_seconds"], ratio_vs_numpy=numpy_s / r32["batch_seconds"],
                              compile_seconds=r32["compile_seconds"], dtype=r32["dtype"],
                              max_rel_difference_vs_float64=rel)
        print(f"  float32 (JAXRAIL_X64=0): {r32['batch_seconds']:8.3f} s   ratio {numpy_s / r32['batch_seconds']:.2f}x"
              f"   (largest relative change vs float64 {max(rel.values()):.1e}, in {max(rel, key=rel.get)})")
    print(f"  load average     : {load_before[0]:.1f} -> {res['load_average_after'][0]:.1f} "
          f"on {os.cpu_count()} cores")
    print("  largest relative difference jaxrail vs NumPy per index:")
    for k, v in agree.items():
        print(f"    {k:<20}{v:10.2e}")
    if breakdown:
        print("  batched time per index group:")
        for k, v in breakdown.items():
            print(f"    {k:<36}{v:8.3f} s")
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results",
                       "bench_metrics_quick.json" if args.quick else "bench_metrics.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as fh:
        json.dump(res, fh, indent=2)
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
