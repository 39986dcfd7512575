"""One XLA:CPU device per core for the benchmarks (import before jax).

The populations are sharded across the devices by `jaxrail.parallel.population_map`
(`simulate_batch`, `critical_speed_batch`), so single-threaded parts (LAPACK calls, Newton
loops, the small fused kernels of a batched rhs) use every core.  The LAPACK calls go through
jaxrail._linalg, whose sequential kernels do not deadlock the way jaxlib's batched ones do on
several CPU devices (docs/conventions.md, "Batched LAPACK on CPU").

``--devices D`` on the command line overrides the count; an ``XLA_FLAGS`` that already sets
``--xla_force_host_platform_device_count`` wins.
"""

from __future__ import annotations

import os
import sys

_FLAG = "xla_force_host_platform_device_count"
if "jax" in sys.modules and _FLAG not in os.environ.get("XLA_FLAGS", ""):
    # a programming error in a benchmark script: the count is read when the backend starts
    raise RuntimeError("import _cpu_devices before jax (or set XLA_FLAGS=--xla_force_host_platform_device_count)")


def cpu_devices_from_argv(default: int) -> int:
    """The value of ``--devices D`` / ``--devices=D`` in sys.argv, else ``default``."""
    for i, a in enumerate(sys.argv):
        if a == "--devices" and i + 1 < len(sys.argv):
            return int(sys.argv[i + 1])
        if a.startswith("--devices="):
            return int(a.split("=", 1)[1])
    return default


N_CPU_DEVICES = cpu_devices_from_argv(os.cpu_count() or 1)
if _FLAG not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + f" --xla_force_host_platform_device_count={N_CPU_DEVICES}").strip()
