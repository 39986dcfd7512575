"""Process overhead of multi-process populations (issue 25).

The same population -- `simulate_batch` of the lateral high-speed car (config "lateral"),
Polach creep, S1002/UIC60 table, German-low irregularities, 300 km/h, RK4 dt = 2 ms, the
yaw-damper damping of 256 designs -- on
    1 process  x 2 XLA:CPU devices (XLA_FLAGS=--xla_force_host_platform_device_count=2), and
    2 processes x 1 device each (jaxrail.parallel.initialize on 127.0.0.1, gloo),
in one run: the script spawns the processes (each a fresh Python, so neither layout
inherits the other's compilation).  Each layout calls `simulate_batch` once to compile,
then ``--repeat`` (3) times, timed (each after a barrier in the 2-process layout); a
call's wall time is that of its slowest process, gather included, and the best call is
kept (the machine is shared).  Throughput = designs x simulated seconds per wall second.  Keys: throughput_1proc, throughput_2proc, ratio_2proc_vs_1proc; the
two layouts' results are compared (largest difference of the saved signals).  A third
row, 1 process x 1 device (key throughput_1proc_1dev; ``--no-single-device`` skips it),
tells how much either layout gains from the second core.  The machine
load (os.getloadavg) is recorded at the start and the end.

    python benchmarks/bench_parallel.py [--quick] [--batch 256] [--t-sim 0.5]

``--quick``: 0.1 s simulated per design (about a minute on 2 cores, mostly compilation);
writes benchmarks/results/bench_parallel_quick.json (else bench_parallel.json).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

OUTS = ("carbody_front_ay", "frame0_ay_axle0", "wheelset0_y")
ROOT = Path(__file__).resolve().parents[1]


def _child(batch: int, t_sim: float, repeat: int) -> None:
    """One process of a layout: run the population once to compile, then ``repeat`` timed
    calls (each after a barrier with several processes); print JSON."""
    from jaxrail.parallel import initialize

    layout = initialize(quiet=True)
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.experimental import multihost_utils

    import jaxrail as jr
    from jaxrail.simulate import simulate_batch
    from jaxrail.vehicle.presets import default_contact, high_speed_car

    p = high_speed_car()
    model = jr.VehicleModel(p, default_contact(p), config="lateral")
    track = jr.track.straight(irregularity=jr.track.irregularity("german-low", 3000.0, seed=0))
    args = dict(where=lambda m: m.params.yaw_damper.damper.damping, values=jnp.linspace(2e6, 6e6, batch),
                s0=50.0, outputs=OUTS, save_states=False)
    t = time.perf_counter()
    simulate_batch(model, track, 300 / 3.6, t_sim, **args)
    first = time.perf_counter() - t
    walls = []
    for i in range(repeat):
        if jax.process_count() > 1:
            multihost_utils.sync_global_devices(f"bench_parallel: timed call {i}")
        t = time.perf_counter()
        sol = simulate_batch(model, track, 300 / 3.6, t_sim, **args)
        walls.append(time.perf_counter() - t)
    ay = np.asarray(sol.signal("frame0_ay_axle0"))
    print("JSON" + json.dumps(dict(layout=layout, process=jax.process_index(), walls_s=walls, first_call_s=first,
                                   ok=int(np.sum(np.asarray(sol.status) == 0)), checksum=float(np.sum(ay)),
                                   ay_members=ay[[0, batch // 2, batch - 1]].tolist())), flush=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _layout(n_processes: int, devices_per_process: int, batch: int, t_sim: float, repeat: int) -> dict:
    """Spawn one layout, wait for it, and merge its processes' reports."""
    port = _free_port()
    procs = []
    for i in range(n_processes):
        env = dict(os.environ, JAX_NUM_PROCESSES=str(n_processes), JAX_PROCESS_ID=str(i),
                   JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}", JAX_PLATFORMS="cpu",
                   PYTHONPATH=os.pathsep.join([str(ROOT)] + [q for q in [os.environ.get("PYTHONPATH")] if q]))
        flags = [f for f in env.get("XLA_FLAGS", "").split() if "xla_force_host_platform_device_count" not in f]
        env["XLA_FLAGS"] = " ".join(flags + [f"--xla_force_host_platform_device_count={devices_per_process}"])
        cmd = [sys.executable, __file__, "--child", "--batch", str(batch), "--t-sim", str(t_sim),
               "--repeat", str(repeat)]
        procs.append(subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    reports = []
    for q in procs:
        so, se = q.communicate(timeout=1800)
        if q.returncode != 0:
            raise RuntimeError(f"bench_parallel: a {n_processes}-process child failed:\n{se[-3000:]}")
        reports.append(json.loads([ln for ln in so.splitlines() if ln.startswith("JSON")][0][4:]))
    per_call = [max(r["walls_s"][i] for r in reports) for i in range(repeat)]   # the slowest process
    wall = min(per_call)                                                         # the best repetition
    return dict(processes=n_processes, devices_per_process=devices_per_process, wall_s=wall,
                first_call_s=max(r["first_call_s"] for r in reports), throughput=batch * t_sim / wall,
                walls_s=per_call, ok=reports[0]["ok"],
                layouts=[r["layout"] for r in reports], checksums=[r["checksum"] for r in reports],
                ay_members=reports[0]["ay_members"])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="0.1 s simulated per design (see the module docstring)")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--t-sim", type=float, default=None)
    ap.add_argument("--repeat", type=int, default=3, help="timed calls per layout (the best is kept)")
    ap.add_argument("--no-single-device", dest="single_device", action="store_false",
                    help="skip the reference row 1 process x 1 device")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    t_sim = a.t_sim or (0.1 if a.quick else 0.5)
    if a.child:
        _child(a.batch, t_sim, a.repeat)
        return
    res = dict(batch=a.batch, t_sim=t_sim, repeat=a.repeat, dt=2e-3, cpu_count=os.cpu_count(),
               loadavg_start=os.getloadavg(),
               model="high_speed_car lateral, Polach, S1002/UIC60, German low, 300 km/h, RK4 2 ms")
    print(f"simulate_batch, lateral car, batch {a.batch}, {t_sim} s simulated per design; "
          f"load {res['loadavg_start'][0]:.2f}", flush=True)
    one = _layout(1, 2, a.batch, t_sim, a.repeat)
    two = _layout(2, 1, a.batch, t_sim, a.repeat)
    single = _layout(1, 1, a.batch, t_sim, a.repeat) if a.single_device else None
    if single is not None:
        single.pop("ay_members")
        res.update(one_device=single, throughput_1proc_1dev=single["throughput"])
    res.update(one_process=one, two_processes=two, throughput_1proc=one["throughput"],
               throughput_2proc=two["throughput"], ratio_2proc_vs_1proc=two["throughput"] / one["throughput"])
    import numpy as np
    res["max_abs_diff_ay_1proc_vs_2proc"] = float(np.max(np.abs(np.asarray(one["ay_members"])
                                                                - np.asarray(two["ay_members"]))))
    res["loadavg_end"] = os.getloadavg()
    print(f"{'layout':>24s} {'wall [s]':>9s} {'first call [s]':>15s} {'design*sim-s/s':>15s} {'ok':>5s}")
    rows = [("1 process x 2 devices", one), ("2 processes x 1 device", two)]
    for name, r in rows + ([("1 process x 1 device", single)] if single else []):
        print(f"{name:>24s} {r['wall_s']:9.2f} {r['first_call_s']:15.2f} {r['throughput']:15.2f} {r['ok']:5d}")
    print(f"ratio 2 processes / 1 process: {res['ratio_2proc_vs_1proc']:.3f}; largest difference of the saved "
          f"signals {res['max_abs_diff_ay_1proc_vs_2proc']:.1e}; load {res['loadavg_start'][0]:.2f} -> "
          f"{res['loadavg_end'][0]:.2f}")
    for r in (one, two):
        r.pop("ay_members")
    out = Path(__file__).parent / "results" / ("bench_parallel_quick.json" if a.quick else "bench_parallel.json")
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
