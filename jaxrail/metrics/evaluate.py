"""`evaluate(solution, spec)`: a named set of indices for every member of a batch.

The solution is duck-typed (the simulation layer's ``Solution`` or anything
like it) and needs

* ``solution.ts`` -- the sample times, 1-D, uniformly spaced [s];
* ``solution.signal(name)`` -- an array whose last axis is time (same length
  as ``ts``) and whose leading axes, if any, are batch axes (the same for
  every signal).

Signal names (the scheme the simulation layer follows)
------------------------------------------------------
================================  ==============================================  =====
name                              meaning                                         unit
================================  ==============================================  =====
``carbody_{pos}_ay``              carbody floor lateral acceleration,             m/s²
                                  pos in front / middle / rear
``carbody_{pos}_az``              carbody floor vertical acceleration             m/s²
``frame{i}_ay_axle{j}``           bogie frame i lateral acceleration above the    m/s²
                                  axlebox of its axle j
``wheelset{k}_sum_Y``             wheelset k track shift force ΣY                 N
``wheel{k}_{left|right}_Y``       lateral wheel/rail force on wheel of wheelset k N
``wheel{k}_{left|right}_Q``       vertical wheel/rail force                       N
``wheelset{k}_y``                 wheelset k lateral displacement                 m
================================  ==============================================  =====

Indices are numbered from ``index_base`` (default 1: wheelsets 1..4, frames
1..2, axles 1..2 within a frame).  The helpers `carbody_signal`,
`frame_signal`, `wheelset_signal` and `wheel_signal` build these names.

Spec
----
A spec is a mapping ``index name -> Index(fn, signals, options)``: ``fn`` is
called as ``fn(*arrays, dt, **options)`` on one member's signals (``None``
entries in ``signals`` are passed as ``None``), so any function of this
package -- or the user's own -- can be listed.  `default_spec` builds the
standard set; `rename_signals` maps signal names of a spec to other names
(e.g. a solution that calls them differently).  `worst_of` turns a
per-location criterion into "the worst over several locations" (largest
``value``; the whole result of that location is kept).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxrail.metrics.comfort import comfort_norm, nmv, sperling
from jaxrail.metrics.safety import (a_high, derailment_coefficient, en14363_stability, gbt5599_stability,
                                    track_shift_force, wheel_unloading, wheelset_lateral_force)

__all__ = [
    "Index",
    "evaluate",
    "default_spec",
    "rename_signals",
    "worst_of",
    "carbody_signal",
    "frame_signal",
    "wheelset_signal",
    "wheel_signal",
    "CARBODY_POSITIONS",
]

CARBODY_POSITIONS = ("front", "middle", "rear")


# ----------------------------------------------------------------------------- names
def carbody_signal(position: str, axis: str) -> str:
    """``carbody_{position}_a{axis}`` (position front/middle/rear, axis y or z)."""
    if position not in CARBODY_POSITIONS:
        raise ValueError(f"position must be one of {CARBODY_POSITIONS}, got {position!r}")
    if axis not in ("y", "z"):
        raise ValueError(f"axis must be 'y' or 'z', got {axis!r}")
    return f"carbody_{position}_a{axis}"


def frame_signal(frame: int, axle: int) -> str:
    """``frame{frame}_ay_axle{axle}``: frame lateral acceleration above an axlebox."""
    return f"frame{frame}_ay_axle{axle}"


def wheelset_signal(wheelset: int, quantity: str) -> str:
    """``wheelset{k}_sum_Y`` (quantity ``"sum_Y"``) or ``wheelset{k}_y`` (``"y"``)."""
    if quantity not in ("sum_Y", "y"):
        raise ValueError(f"quantity must be 'sum_Y' or 'y', got {quantity!r}")
    return f"wheelset{wheelset}_{quantity}"


def wheel_signal(wheelset: int, side: str, quantity: str) -> str:
    """``wheel{k}_{left|right}_{Y|Q}``."""
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    if quantity not in ("Y", "Q"):
        raise ValueError(f"quantity must be 'Y' or 'Q', got {quantity!r}")
    return f"wheel{wheelset}_{side}_{quantity}"


# ----------------------------------------------------------------------------- spec
class Index(NamedTuple):
    """One named index: ``fn(*signals, dt, **options)``."""

    fn: Callable
    signals: tuple
    options: Mapping[str, Any] = {}


def worst_of(fn: Callable, group: int = 1) -> Callable:
    """Apply ``fn`` to each consecutive ``group`` of signals and keep the worst location.

    ``worst_of(track_shift_force)(s1, s2, s3, s4, dt, ...)`` evaluates the four
    wheelsets (vectorised) and returns the `Assessment` with the largest value;
    ``group=2`` pairs signals, e.g. (Y, Q) per wheel.  Scalar-valued ``fn``
    give the maximum.
    """

    def worst(*args, **options):
        *arrays, dt = args
        if len(arrays) % group or not arrays:
            raise ValueError(f"worst_of needs a multiple of {group} signals, got {len(arrays)}")
        slots = [jnp.stack(arrays[i::group]) for i in range(group)]
        res = jax.vmap(lambda *a: fn(*a, dt, **options))(*slots)
        if isinstance(res, eqx.Module) and hasattr(res, "value"):
            i = jnp.argmax(res.value)
            return jax.tree_util.tree_map(lambda leaf: leaf[i], res)
        return jnp.max(res, axis=0)

    worst.__name__ = f"worst_of_{getattr(fn, '__name__', 'fn')}"
    return worst


def _comfort_norm_fn(ay_f, az_f, ay_m, az_m, ay_r, az_r, dt, **options):
    return comfort_norm(nmv(None, ay_f, az_f, dt, **options), nmv(None, ay_m, az_m, dt, **options),
                        nmv(None, ay_r, az_r, dt, **options))


def _max_abs(*args):
    *arrays, _dt = args
    return jnp.max(jnp.abs(jnp.stack(arrays)))


def default_spec(*, speed: float, static_wheel_load: float, bogie_mass: float, f0: float,
                 n_wheelsets: int = 4, n_frames: int = 2, axles_per_frame: int = 2, index_base: int = 1,
                 sperling_window: float | None = None, sperling_method: str = "gbt5599",
                 gbt_band=(0.5, 10.0), order: int = 4) -> dict[str, Index]:
    """The standard index set over the signal scheme of the module docstring.

    Args:
        speed: running speed [m/s] (constant; fixes the EN 14363 distance windows).
        static_wheel_load: Q0 [N] (EN 14363 and track-shift limits); the axle
            load 2 Q0 sets the wheelset lateral-force limit.
        bogie_mass: m_b [kg] (EN 14363 frame-acceleration limit).
        f0: dominant frequency of unstable running [Hz] ([Loco-hunting] uses 3.5 Hz).
        n_wheelsets, n_frames, axles_per_frame, index_base: topology and numbering.
        sperling_window: Sperling window [s] (None = whole record, else the
            per-window maximum is reported).
        order: Butterworth prototype order for every filter.

    Returns:
        ``{name: Index}`` with sperling_{lateral,vertical}_{front,middle,rear},
        nmv_{front,middle,rear} (x not in the scheme: y and z only),
        comfort_norm, gbt5599, a_high, en14363_force, en14363_acceleration,
        track_shift_force, derailment, unloading, wheelset_lateral_force and
        wheelset_y_max (largest |y| of any wheelset).
    """
    b = index_base
    wheelsets = range(b, b + n_wheelsets)
    frame_sigs = tuple(frame_signal(i, j) for i in range(b, b + n_frames) for j in range(b, b + axles_per_frame))
    sum_y = tuple(wheelset_signal(k, "sum_Y") for k in wheelsets)
    yq = tuple(s for k in wheelsets for side in ("left", "right")
               for s in (wheel_signal(k, side, "Y"), wheel_signal(k, side, "Q")))
    q_sigs = tuple(wheel_signal(k, side, "Q") for k in wheelsets for side in ("left", "right"))

    def sperling_fn(acc, dt, **options):
        w = sperling(acc, dt, **options)
        return w if sperling_window is None else jnp.max(w)

    spec: dict[str, Index] = {}
    for pos in CARBODY_POSITIONS:
        for direction, axis in (("lateral", "y"), ("vertical", "z")):
            spec[f"sperling_{direction}_{pos}"] = Index(
                sperling_fn, (carbody_signal(pos, axis),),
                dict(direction=direction, window=sperling_window, method=sperling_method))
    for pos in CARBODY_POSITIONS:
        spec[f"nmv_{pos}"] = Index(nmv, (None, carbody_signal(pos, "y"), carbody_signal(pos, "z")), {})
    spec["comfort_norm"] = Index(_comfort_norm_fn, tuple(carbody_signal(p, a) for p in CARBODY_POSITIONS
                                                         for a in ("y", "z")), {})
    filt = dict(order=order)
    spec["gbt5599"] = Index(worst_of(gbt5599_stability), frame_sigs, dict(band=gbt_band, **filt))
    spec["a_high"] = Index(worst_of(a_high), frame_sigs, dict(band=gbt_band, **filt))
    spec["en14363_force"] = Index(worst_of(en14363_stability), sum_y,
                                  dict(speed=speed, f0=f0, quantity="force", static_wheel_load=static_wheel_load,
                                       **filt))
    spec["en14363_acceleration"] = Index(worst_of(en14363_stability), frame_sigs,
                                         dict(speed=speed, f0=f0, quantity="acceleration", bogie_mass=bogie_mass,
                                              **filt))
    spec["track_shift_force"] = Index(worst_of(track_shift_force), sum_y,
                                      dict(speed=speed, static_wheel_load=static_wheel_load, **filt))
    spec["derailment"] = Index(worst_of(derailment_coefficient, group=2), yq, dict(speed=speed, **filt))
    spec["unloading"] = Index(worst_of(wheel_unloading), q_sigs, dict(static_load=static_wheel_load, **filt))
    spec["wheelset_lateral_force"] = Index(worst_of(wheelset_lateral_force), sum_y,
                                           dict(axle_load=2.0 * static_wheel_load, **filt))
    spec["wheelset_y_max"] = Index(_max_abs, tuple(wheelset_signal(k, "y") for k in wheelsets), {})
    return spec


def rename_signals(spec: Mapping[str, Index], mapping: Mapping[str, str] | Callable[[str], str]) -> dict[str, Index]:
    """A copy of ``spec`` with signal names replaced (a dict, or a function of the name)."""
    f = mapping if callable(mapping) else (lambda s: mapping.get(s, s))
    return {k: v._replace(signals=tuple(None if s is None else f(s) for s in v.signals)) for k, v in spec.items()}


# ----------------------------------------------------------------------------- evaluate
def _uniform_dt(ts) -> float:
    ts = np.asarray(ts, dtype=float)
    if ts.ndim != 1 or ts.size < 2:
        raise ValueError(f"solution.ts must be 1-D with >= 2 samples, got shape {ts.shape}")
    d = np.diff(ts)
    dt = float(d.mean())
    if dt <= 0 or np.max(np.abs(d - dt)) > 1e-6 * dt:
        raise ValueError("solution.ts must be uniformly spaced and increasing")
    return dt


def evaluate(solution, spec: Mapping[str, Index], *, names=None, jit: bool = True) -> dict[str, Any]:
    """Compute the indices of ``spec`` for every member of ``solution``'s batch.

    Args:
        solution: object with ``ts`` (1-D times) and ``signal(name)`` (array
            ``(*batch, n_t)``), see the module docstring.
        spec: ``{name: Index}``, e.g. `default_spec`.
        names: evaluate only these index names (default all).
        jit: compile each index's batched function.

    Returns:
        ``{name: result}``: arrays or result modules whose leaves have the
        solution's batch shape in front.
    """
    dt = _uniform_dt(solution.ts)
    n_t = int(np.asarray(solution.ts).shape[0])
    cache: dict[str, jax.Array] = {}

    def get(name):
        if name not in cache:
            a = jnp.asarray(solution.signal(name))
            if a.ndim < 1 or a.shape[-1] != n_t:
                raise ValueError(f"signal {name!r} has shape {a.shape}; its last axis must match ts ({n_t})")
            cache[name] = a
        return cache[name]

    out = {}
    for key in (spec if names is None else names):
        index = spec[key]
        arrays = [None if s is None else get(s) for s in index.signals]
        present = [a for a in arrays if a is not None]
        if not present:
            raise ValueError(f"index {key!r} names no signals")
        batch = present[0].shape[:-1]
        for s, a in zip(index.signals, arrays):
            if a is not None and a.shape[:-1] != batch:
                raise ValueError(f"index {key!r}: signal {s!r} has batch shape {a.shape[:-1]}, expected {batch}")
        slots = [a is not None for a in arrays]
        fn, options = index.fn, dict(index.options)

        def member(*xs, fn=fn, options=options, slots=slots):
            it = iter(xs)
            full = [next(it) if present_ else None for present_ in slots]
            return fn(*full, dt, **options)

        flat = [a.reshape((-1, n_t)) for a in present]
        f = jax.vmap(member) if batch else member
        if jit:
            f = jax.jit(f)
        res = f(*flat) if batch else f(*present)
        if batch:
            res = jax.tree_util.tree_map(lambda leaf: leaf.reshape(batch + leaf.shape[1:]), res)
        out[key] = res
    return out
