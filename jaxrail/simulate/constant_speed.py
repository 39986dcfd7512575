"""Constant-speed method ([EMU-wear] and [Loco-hunting]): excite on an irregular section, then watch the
wheelset lateral motion on smooth track decay (stable) or persist/grow (hunting).

    res = constant_speed_method(model, speeds, irregularity=irr, t_final=8.0)
    res.stable            # (n_designs, n_speeds) bool
    res.critical_speed    # lowest unstable speed of each design [m/s] (inf: none)
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from jaxrail.simulate.batch import simulate_batch
from jaxrail.simulate.solution import SUCCESS

__all__ = ["constant_speed_method", "ConstantSpeedResult", "lateral_amplitudes"]


class ConstantSpeedResult(eqx.Module):
    """Result of `constant_speed_method`, arrays of shape (n_designs, n_speeds) (SI).

    Attributes:
        speeds: the speeds [m/s], (n_speeds,).
        amplitude: max over wheelsets of max |y_rel| [m] in the last ``tail`` seconds.
        previous_amplitude: the same over the ``tail`` seconds before that.
        excited_amplitude: max |y_rel| [m] before the two tail windows (the excitation).
        growth: amplitude / previous_amplitude (< 1 decaying, ~1 limit cycle, > 1 growing).
        stable: amplitude < threshold, or growth < max_growth (still decaying).
        status: the runs' `Solution.status`; a failed run is never ``stable``.
        critical_speed: per design, the lowest speed that is not stable [m/s], +inf when
            every speed is stable (a lower bound of the nonlinear critical speed of the
            method, not interpolated), (n_designs,).
    """

    speeds: Array
    amplitude: Array
    previous_amplitude: Array
    excited_amplitude: Array
    growth: Array
    stable: Array
    status: Array
    critical_speed: Array


def lateral_amplitudes(y: Array, ts: Array, tail: float) -> tuple[Array, Array, Array]:
    """(last-tail, previous-tail, earlier) max |y| of a (..., n_wheelsets, n_t) signal over
    the time windows [T - tail, T], [T - 2 tail, T - tail) and [0, T - 2 tail)."""
    T = ts[..., -1:]
    last = ts >= T - tail
    prev = (ts >= T - 2 * tail) & ~last
    early = ~(last | prev)
    a = jnp.abs(y)

    def mx(mask):
        return jnp.max(jnp.where(mask[..., None, :], a, 0.0), axis=(-1, -2))
    return mx(last), mx(prev), mx(early)


def constant_speed_method(model, speeds, *, irregularity, t_final: float, where=None, values=None,
                          tail: float = 1.0, threshold: float = 1e-4, max_growth: float = 0.8,
                          start: float = 0.0, x0=None, chunk_size: int | None = None, **simulate_kwargs
                          ) -> ConstantSpeedResult:
    """Run every (design, speed) pair through the irregular section, then on smooth track.

    Args:
        model: base `VehicleModel`.
        speeds: constant speeds [m/s], (n_speeds,).
        irregularity: a `jaxrail.track.Irregularity` (window it to "L metres, then smooth
            track" with `jaxrail.track.window`) or a full `Track` with one.
        t_final: simulated time [s] of every run; choose it so that the slowest speed
            leaves the irregular section at least 2 ``tail`` seconds before the end.
        where, values: the design population (as in `simulate_batch`), or None for one.
        tail: length [s] of each of the two final observation windows.
        threshold: amplitude [m] below which the motion counts as decayed (default 0.1 mm).
        max_growth: amplitude ratio of the last two windows below which it still decays.
        start: distance [m] of the carbody at t = 0.
        **simulate_kwargs: forwarded (solver, dt, ...); the saved outputs are the wheelset
            lateral displacements only.

    Returns:
        `ConstantSpeedResult` (designs x speeds).
    """
    from jaxrail.track import Track, straight

    speeds = jnp.atleast_1d(jnp.asarray(speeds, dtype=jnp.result_type(float)))
    if speeds.ndim != 1 or not np.all(np.asarray(speeds) > 0):
        raise ValueError("constant_speed_method: speeds must be a 1-D array of positive speeds [m/s]")
    track = irregularity if isinstance(irregularity, Track) else straight(irregularity=irregularity)
    n_speeds = speeds.shape[0]
    if values is None:
        n_designs = 1
        vals = None
    else:
        leaves = jax.tree.leaves(values)
        n_designs = int(np.shape(leaves[0])[0])
        vals = jax.tree.map(lambda v: jnp.repeat(jnp.asarray(v), n_speeds, axis=0), values)
    sp = jnp.tile(speeds, n_designs)
    nw = model.n_wheelsets
    outputs = tuple(f"wheelset{i}_y" for i in range(nw))
    kw = dict(simulate_kwargs)
    kw.setdefault("saveat", 0.01)
    kw.setdefault("save_states", False)
    if vals is None:
        sols = simulate_batch(model, track, sp, t_final, speed_batched=True, x0=x0, s0=start, outputs=outputs,
                              chunk_size=chunk_size, **kw)
    else:
        sols = simulate_batch(model, track, sp, t_final, where=where, values=vals, speed_batched=True, x0=x0,
                              s0=start, outputs=outputs, chunk_size=chunk_size, **kw)
    y = jnp.stack([jnp.asarray(sols.outputs[n]) for n in outputs], axis=1)      # (B, nw, n_t)
    last, prev, early = lateral_amplitudes(y, jnp.asarray(sols.ts), tail)
    growth = last / jnp.maximum(prev, 1e-12)
    status = jnp.asarray(sols.status)
    stable = ((last < threshold) | (growth < max_growth)) & (status == SUCCESS)
    shape = (n_designs, n_speeds)
    stable = stable.reshape(shape)
    unstable_v = jnp.where(~stable, speeds[None, :], jnp.inf)
    return ConstantSpeedResult(speeds=speeds, amplitude=last.reshape(shape), previous_amplitude=prev.reshape(shape),
                               excited_amplitude=early.reshape(shape), growth=growth.reshape(shape), stable=stable,
                               status=status.reshape(shape), critical_speed=jnp.min(unstable_v, axis=1))
