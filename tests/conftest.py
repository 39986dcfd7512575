"""Test-session settings: a session-wide XLA compilation cache, single-threaded Eigen, and
the release of compiled executables between modules.

Batched LAPACK (eig/eigvals under vmap) on XLA:CPU deadlocked on this 2-core class of
machine: jaxlib's batched kernels block pool threads on chunks queued to the same pool.
The library now routes its LAPACK calls through jaxrail._linalg, which avoids it (see
docs/conventions.md, "Batched LAPACK on CPU"); single-threaded Eigen is kept for the
suite as a second guard for reference code in tests and notebooks that calls jnp.linalg
directly.  The flag must be set before the first computation, which is why it lives here
(notebook kernels inherit it).
"""

import atexit
import gc
import os
import shutil
import tempfile

import pytest

def _add_xla_flag(flag: str) -> None:
    """Append ``--name=value`` to XLA_FLAGS unless the caller already sets ``name``."""
    name = flag.split("=")[0]
    if name not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + flag).strip()


_add_xla_flag("--xla_cpu_multi_thread_eigen=false")

# LLVM optimisation level 1 instead of XLA's default 2 for the suite (a caller's own
# setting is kept): the suite is compile-bound.  Measured on the 2-core machine: the
# second derivative of the high-speed car's rhs (what jax.grad of `critical_speed`
# compiles) 130 s -> 92 s (84 s at level 0) with the same run time (7.4 vs 7.6 ms); the
# fixed-step-vs-adaptive simulation test, which is run-time-bound, 97.5 s -> 97.8 s
# (119 s at level 0, hence not 0); the conicity `characterise` test's compiles 42 -> 38 s.
# Same IEEE semantics (fast-math stays off); see docs/conventions.md, "Compile time".
_add_xla_flag("--xla_backend_optimization_level=1")

# One persistent XLA compilation cache for the whole session: the suite's cost is mostly
# compilation, and several programs are compiled again by a later module (after the
# in-memory caches are cleared, see below) or by a notebook kernel (a separate process,
# which inherits this environment variable).  Measured: the high-speed car's
# `critical_speed` compiles in 59 s, then 17 s (tracing and lowering only) in a second
# process; notebook 05 recompiles the gradient the vehicle tests compiled (~200 s).
# The directory is new for every session (a clean clone never sees a stale entry) and is
# removed at exit; a JAX_COMPILATION_CACHE_DIR set by the caller is used as it is.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _CACHE = tempfile.mkdtemp(prefix="jaxrail-test-xla-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _CACHE
    atexit.register(shutil.rmtree, _CACHE, True)
# The suite keeps JAX's own 1 s minimum compile time (jaxrail's default for users is 0 s).
# Measured from a fresh clone (2026-12-25): with 0 s (and that day's other changes) 582
# passed in 40:34, against 39:08 the day before at 1 s: no gain, as the suite's cost is its
# big programs, each compiled by one test; and there was one
# "Error reading persistent compilation cache entry ... truncated stream" warning: JAX
# writes entries without a lock, and a read that races a write of the same small program
# by the other worker warns and compiles.


# Files that compile the same programs, kept on one pytest-xdist worker and run one after the
# other (in collection order), so the first compiles and the others read the persistent
# cache: the high-speed car's critical speed and its gradient (`critical_speed_gradient`,
# bracket 20-400 m/s), ~250 s to compile on the 2-core machine.  Run concurrently on two
# workers (the first xdist run), each compiled it: the README's `--grad` command 313 s and
# the gradient-vs-FD test 320 s.
# The files run in this order (`pytest_collection_modifyitems`): the gradient-vs-FD test
# compiles the program, the README's `--grad` command and notebook 05 then read it (measured
# in the second two-worker run, with notebook 05 first: notebook 05 464 s and the README
# command 273 s cold, the gradient test 76 s warm).
SHARED_PROGRAMS = {
    "tests/test_stability_vehicle.py": "critical-speed-gradient",
    "tests/test_readme.py": "critical-speed-gradient",
    "notebooks/05_linear_stability.ipynb": "critical-speed-gradient",
}


def _path(item) -> str:
    return item.nodeid.split("::", 1)[0]


def pytest_collection_modifyitems(config, items):
    """Run the files of `SHARED_PROGRAMS` one after the other in the dict's order, starting
    where the first of them was collected (deterministic: every xdist worker collects the
    same order)."""
    order = list(SHARED_PROGRAMS)
    shared = [it for it in items if _path(it) in SHARED_PROGRAMS]
    if not shared:
        return
    first = next(i for i, it in enumerate(items) if _path(it) in SHARED_PROGRAMS)
    rest = [it for it in items if _path(it) not in SHARED_PROGRAMS]
    shared.sort(key=lambda it: order.index(_path(it)))           # stable within a file
    items[:] = rest[:first] + shared + rest[first:]


def pytest_xdist_make_scheduler(config, log):
    """``--dist loadfile`` with the files of `SHARED_PROGRAMS` as one scope (one worker)."""
    if config.getoption("dist", None) != "loadfile":
        return None
    from xdist.scheduler import LoadFileScheduling

    class _SharedProgramScheduling(LoadFileScheduling):
        def _split_scope(self, nodeid: str) -> str:
            path = nodeid.split("::", 1)[0]
            return SHARED_PROGRAMS.get(path, path)

    return _SharedProgramScheduling(config, log)


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_executables():
    """Drop every compiled XLA executable after each test module.

    Each XLA:CPU executable holds a few memory mappings of JIT-compiled code; the full suite
    compiles thousands of programs and, in one process, passed the kernel's default
    ``vm.max_map_count`` (65 530) inside ``tests/test_stability.py``, where the next compile
    segfaulted (measured: 61 838 mappings on entering that module).  Clearing the caches
    between modules keeps the peak near that of the largest single module (~15 000).
    """
    yield
    import jax

    _PEAK_MAPPINGS[0] = max(_PEAK_MAPPINGS[0], _memory_mappings())
    jax.clear_caches()
    gc.collect()


_PEAK_MAPPINGS = [0]


def _memory_mappings() -> int:
    try:
        with open(f"/proc/{os.getpid()}/maps") as f:
            return sum(1 for _ in f)
    except OSError:  # not Linux
        return 0


def pytest_terminal_summary(terminalreporter):
    if _PEAK_MAPPINGS[0]:
        terminalreporter.write_line(
            f"peak memory mappings at a module end: {_PEAK_MAPPINGS[0]} (vm.max_map_count default 65530)"
        )
