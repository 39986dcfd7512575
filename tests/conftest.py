"""Test-session settings.

Batched LAPACK (eig/eigvals under vmap) on XLA:CPU with the multi-threaded Eigen pool
has deadlocked and crashed on this 2-core class of machine (JAX-NOTES pitfall 6; seen
again in the full suite here).  Single-threaded Eigen avoids it; the flag must be set
before the first computation, which is why it lives here (notebook kernels inherit it).
"""

import os

_FLAG = "--xla_cpu_multi_thread_eigen=false"
if _FLAG not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + _FLAG).strip()
