"""jaxrail.metrics in float32 (JAXRAIL_X64=0, in a subprocess) against float64: documented accuracy."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np

SCRIPT = textwrap.dedent("""
    import json
    import numpy as np
    import jax, jax.numpy as jnp
    import jaxrail.metrics as M
    dt, n = 1 / 400.0, 8000
    rng = np.random.default_rng(5)
    t = np.arange(n) * dt
    burst = np.exp(-((t - 10) / 3) ** 2)
    sig = lambda s: jnp.asarray(s, dtype=jnp.zeros(()).dtype)
    ay = sig(0.2 * np.sin(2 * np.pi * 1.1 * t) + rng.normal(0, 0.2, n))
    az = sig(0.3 * np.sin(2 * np.pi * 1.7 * t) + rng.normal(0, 0.3, n))
    fr = sig(10 * burst * np.sin(2 * np.pi * 6 * t) + rng.normal(0, 1, n))
    sy = sig(2e4 * burst * np.sin(2 * np.pi * 3.5 * t) + rng.normal(0, 2e3, n))
    q = sig(65e3 + rng.normal(0, 5e3, n))
    yc = sig(2e-3 * burst * np.sin(2 * np.pi * 6 * t) + rng.normal(0, 1e-3, n))
    tg = sig(50 + 30 * np.abs(rng.normal(size=n)))
    v = 300 / 3.6
    f = jax.jit(lambda: dict(
        sperling=M.sperling(ay, dt, "lateral"), nmv=M.nmv(None, ay, az, dt),
        gbt=M.gbt5599_stability(fr, dt).value, a_high=M.a_high(fr, dt),
        en=M.en14363_stability(sy, dt, speed=v, f0=3.5, static_wheel_load=65e3).value,
        tsf=M.track_shift_force(sy, dt, speed=v, static_wheel_load=65e3).value,
        yq=M.derailment_coefficient(sy, q, dt, speed=v).value, unl=M.wheel_unloading(q, dt).value,
        hwi=M.hollow_wear_index(yc, tg).value, hwi_s=M.hollow_wear_index_smooth(yc, tg).value))
    out = f()
    print(json.dumps({"dtype": str(out["gbt"].dtype), **{k: float(x) for k, x in out.items()}}))
""")

#: documented float32 accuracy (relative to float64): band-passed quantities (0.5 Hz edge at
#: 400 Hz) ~1e-4, everything else ~1e-6.
TOL = {"gbt": 2e-4, "a_high": 2e-4, "en": 2e-4, "unl": 1e-4}


def run(x64):
    env = dict(os.environ, JAXRAIL_X64="1" if x64 else "0")
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_float32_accuracy():
    r64, r32 = run(True), run(False)
    assert r64.pop("dtype") == "float64" and r32.pop("dtype") == "float32"
    for k, ref in r64.items():
        rel = abs(r32[k] - ref) / abs(ref)
        assert np.isfinite(r32[k]) and rel < TOL.get(k, 1e-5), (k, rel)
