"""Process-wide configuration applied when jaxrail is imported.

Float64
    jaxrail enables 64-bit floats in JAX on import, because eigenvalue analysis, stiff
    creep and critical-speed Newton iterations need them.  Set the environment variable
    ``JAXRAIL_X64=0`` *before* importing jaxrail to keep JAX's float32 default (every
    jaxrail function also runs in float32; accuracy is documented per function).

Persistent compilation cache
    Most first calls are XLA compiles (tens of seconds on a 2-core CPU).  jaxrail turns on
    JAX's persistent compilation cache so that a second Python process reuses them:

    - directory: ``$JAXRAIL_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/jaxrail/xla``
      (``~/.cache/jaxrail/xla`` when ``XDG_CACHE_HOME`` is unset);
    - ``JAXRAIL_CACHE=0`` turns it off;
    - a cache the caller configured for JAX itself (``JAX_COMPILATION_CACHE_DIR`` or
      ``jax.config.update("jax_compilation_cache_dir", ...)`` before importing jaxrail)
      is left as it is (the test suite uses its own per-session directory this way);
    - every program is written (``JAXRAIL_CACHE_MIN_COMPILE_S``, default 0 s, sets a
      minimum compile time instead).  The small ones matter: the ~270 programs of 20-50 ms
      (eager array operations on new shapes, small jitted helpers) took 7-10 s of a
      second ``jaxrail demo --quick`` at JAX's own 1 s threshold, and about 0.7 s to read back;
    - the folder is not bounded (JAX's size bound needs the ``filelock`` package and scans
      the folder on every write); the demo writes about 10 MB, and the folder can be
      deleted at any time.

    JAX keys each entry on the program, the jax/jaxlib versions, the backend and the XLA
    flags, so an upgrade or another flag never reuses a stale entry.  The cache is trusted
    code: do not point it at a directory others can write to.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import jax

_OFF = {"0", "false", "no", "off"}
DEFAULT_MIN_COMPILE_S = 0.0


def _x64_requested() -> bool:
    value = os.environ.get("JAXRAIL_X64", "1").strip().lower()
    return value not in _OFF


def default_cache_dir(environ: Optional[dict] = None) -> Optional[Path]:
    """Where jaxrail's compilation cache lives for these environment variables, or None if off.

    ``JAXRAIL_CACHE=0`` → None; ``JAXRAIL_CACHE_DIR`` → that folder; otherwise
    ``$XDG_CACHE_HOME/jaxrail/xla`` (``~/.cache/jaxrail/xla``).
    """
    env = os.environ if environ is None else environ
    if env.get("JAXRAIL_CACHE", "1").strip().lower() in _OFF:
        return None
    if env.get("JAXRAIL_CACHE_DIR", "").strip():
        return Path(env["JAXRAIL_CACHE_DIR"]).expanduser()
    xdg = env.get("XDG_CACHE_HOME", "").strip()
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "jaxrail" / "xla"


def _min_compile_s() -> float:
    text = os.environ.get("JAXRAIL_CACHE_MIN_COMPILE_S", "").strip()
    try:
        return float(text) if text else DEFAULT_MIN_COMPILE_S
    except ValueError:
        return DEFAULT_MIN_COMPILE_S


def _configure_cache() -> None:
    """Point JAX's persistent cache at jaxrail's folder unless the caller chose one or opted out."""
    if jax.config.jax_compilation_cache_dir:        # set by the caller (env var or config): keep it
        return
    path = default_cache_dir()
    if path is None:
        return
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:                                 # read-only home etc.: run without a cache
        return
    jax.config.update("jax_compilation_cache_dir", str(path))
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", _min_compile_s())


def cache_dir() -> Optional[str]:
    """The persistent compilation cache folder this process uses, or None when it has none."""
    if not jax.config.jax_enable_compilation_cache:
        return None
    return jax.config.jax_compilation_cache_dir or None


def cache_line() -> str:
    """One line for the CLI: where compiled programs are cached and how to change it."""
    path = cache_dir()
    if path is None:
        return "compilation cache: off (unset JAXRAIL_CACHE=0 to reuse compiled programs across runs)"
    return (f"compilation cache: {path} (later runs reuse compiled programs; "
            "JAXRAIL_CACHE_DIR moves it, JAXRAIL_CACHE=0 turns it off)")


def configure() -> None:
    """Enable float64 (unless ``JAXRAIL_X64=0``) and the persistent compilation cache (unless ``JAXRAIL_CACHE=0``)."""
    if _x64_requested():
        jax.config.update("jax_enable_x64", True)
    _configure_cache()
