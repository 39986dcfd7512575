"""Tracing without host callbacks, so that compiled programs can enter JAX's persistent cache.

JAX never writes a program that contains a host callback to its persistent compilation
cache (it logs "Not writing persistent cache entry ... uses host callbacks").  diffrax's
``diffeqsolve`` checks its arguments with ``equinox.error_if`` -- ``(t1 - t0) * dt0 >= 0``,
``SaveAt.ts`` increasing and inside ``[t0, t1]`` -- and in equinox's default ``"raise"``
mode each check on a *traced* value is a host callback.  jaxrail passes the final time, the
step and the save grid as traced data (so that runs of nearby durations share one program),
which made every simulation program uncacheable: a second process compiled it again.

jaxrail validates those inputs in Python before the call (a positive, finite final time and
step; a save grid it builds itself, non-decreasing and inside ``[0, t_final]``), so the checks
cannot fire.  `errors_as_nan` switches equinox to its ``"nan"`` mode -- the same checks as
pure array operations that would return NaN, which jaxrail's status logic flags -- while such
a function is traced.  A user who chose another mode (``EQX_ON_ERROR=off``, ``breakpoint``
or ``nan``) keeps it.
"""

from __future__ import annotations

import contextlib
from typing import Iterator

try:                                    # equinox's module-level mode, read at trace time
    from equinox import _errors as _eqx_errors
except ImportError:                     # pragma: no cover - a future equinox without it
    _eqx_errors = None


@contextlib.contextmanager
def errors_as_nan() -> Iterator[None]:
    """Within this block, ``equinox.error_if`` checks traced here are pure (``"nan"`` mode).

    Use it around code that is being *traced* (inside a jitted function body).  It changes
    nothing when equinox's mode is not the default ``"raise"``, or when equinox no longer
    exposes the mode (then programs are simply not cached).
    """
    if _eqx_errors is None or getattr(_eqx_errors, "EQX_ON_ERROR", None) != "raise":
        yield
        return
    _eqx_errors.EQX_ON_ERROR = "nan"
    try:
        yield
    finally:
        _eqx_errors.EQX_ON_ERROR = "raise"
