"""Stepped speed sweeps: a run at each speed in turn, each started from the previous run's
end state (the "bifurcation" runs of DYTSI, Bigoni's open-source code; and of many
bifurcation studies done by simulation, e.g. True 1999).

Going up in speed, the sweep stays on the steady state (straight track: the centred
equilibrium; a curve: steady curving) while it is stable, and leaves it where it loses its
stability; going down, it stays on the hunting cycle until that vanishes at its fold.  The
wheelset amplitude over the end of each run reads which attractor the car is on:

* **lost** — the first speed of the sweep at which the amplitude exceeds the threshold
  after a speed at which it did not;
* **regained** — the first speed at which it falls below it again.

With steps ``dv`` the speeds are known to ``dv``; a run must be long enough for the
transient of the speed step to decay (the peer's input uses 15 s per speed, 0.5 m/s
steps).  The runs are sequential by nature; they share one compiled program (the speed
is traced data), so a sweep costs its simulated time only.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from jaxrail.simulate.solution import SUCCESS
from jaxrail.simulate.solve import simulate

__all__ = ["SpeedSweep", "speed_sweep"]


class SpeedSweep(eqx.Module):
    """Result of `speed_sweep`.

    Attributes:
        speeds: the sweep's speeds [m/s], in the order run, shape (n,).
        amplitude: half peak-to-peak lateral displacement of each wheelset relative to the
            track (output ``wheelset{i}_y``) over the last ``tail`` seconds of each run [m],
            shape (n, n_wheelsets); NaN for a run that failed or was not run.
        mean: the mean of the same displacement over the same window [m], (n, n_wheelsets).
        final_state: the state at the end of each run (the next run's start), (n, n_states).
        status: each run's `jaxrail.simulate.STATUS` code, shape (n,).  A failed run ends the
            sweep: the speeds after it repeat its status and hold NaN.
        t_step: seconds run at each speed.
        tail: the window [s] at the end of each run over which ``amplitude`` is taken.
    """

    speeds: Float[Array, " n"]
    amplitude: Float[Array, "n nw"]
    mean: Float[Array, "n nw"]
    final_state: Float[Array, "n n_states"]
    status: Int[Array, " n"]
    t_step: float = eqx.field(static=True)
    tail: float = eqx.field(static=True)

    @property
    def max_amplitude(self) -> Float[Array, " n"]:
        """The largest wheelset amplitude at each speed [m]."""
        return jnp.max(self.amplitude, axis=-1)

    def changes(self, threshold: float = 5e-4) -> list[tuple[str, float]]:
        """Where the sweep leaves or returns to the steady state: ``("lost", v)`` at the
        first speed whose largest wheelset amplitude exceeds ``threshold`` [m] after one that
        did not, ``("regained", v)`` at the first speed below it after one above.  Host-side
        (concrete results only); failed runs end the list."""
        amp = np.asarray(self.max_amplitude)
        v = np.asarray(self.speeds)
        out, above = [], None
        for a, s in zip(amp, v):
            if not np.isfinite(a):
                break
            now = bool(a > threshold)
            if above is not None and now != above:
                out.append(("lost" if now else "regained", float(s)))
            above = now
        return out

    def __repr__(self) -> str:
        v = np.asarray(self.speeds)
        a = np.asarray(self.max_amplitude) * 1e3
        rows = "\n".join(f"    {s:8.2f} m/s   {x:8.3f} mm   status {int(st)}"
                         for s, x, st in zip(v, a, np.asarray(self.status)))
        return (f"SpeedSweep({v.size} speeds, {self.t_step:g} s each, amplitude over the last {self.tail:g} s:\n"
                f"{rows}\n    changes (0.5 mm): {self.changes()})")


def speed_sweep(model, speeds, t_step: float, *, x0=None, track=None, tail: float | None = None,
                **simulate_kwargs) -> SpeedSweep:
    """Run ``model`` for ``t_step`` seconds at each of ``speeds`` [m/s] in turn, each run
    starting from the end state of the one before (module docstring).

    Args:
        model: a jaxrail model with ``wheelset{i}_y`` outputs (`jaxrail.VehicleModel`).
        speeds: 1-D sequence of positive speeds [m/s], in the order to run them (increasing
            for an "up" sweep, decreasing for a "down" sweep, or any path).
        t_step: seconds run at each speed (> 0).
        x0: the first run's initial state (default ``model.equilibrium_state``); e.g. the end
            of a run through a curve's transition, or a state on a hunting cycle.
        track: ``None`` (ideal straight track) or an autonomous track: a curve of constant
            radius along the whole run (each run starts at the same ``s0``).
        tail: the window at the end of each run for the amplitudes [s] (default t_step/3).
        simulate_kwargs: passed to `jaxrail.simulate.simulate` (``solver``, ``dt``,
            ``saveat`` (default 0.01 s), ``s0``, ...).

    Returns:
        `SpeedSweep`.
    """
    from jaxrail.track import straight

    v = np.asarray(speeds, dtype=float).ravel()
    if v.size == 0 or not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ValueError(f"speed_sweep: speeds must be a non-empty sequence of finite speeds > 0 [m/s], got {speeds!r}")
    if not t_step > 0:
        raise ValueError(f"speed_sweep: t_step must be > 0 [s], got {t_step!r}")
    tail = t_step / 3.0 if tail is None else float(tail)
    if not 0 < tail <= t_step:
        raise ValueError(f"speed_sweep: tail must lie in (0, t_step] [s], got {tail!r}")
    if "outputs" in simulate_kwargs or "save_states" in simulate_kwargs:
        raise ValueError("speed_sweep: outputs and save_states are set by the sweep (the wheelset y outputs)")
    track = straight() if track is None else track
    nw = model.n_wheelsets
    outputs = tuple(f"wheelset{i}_y" for i in range(nw))
    kw = dict(simulate_kwargs)
    kw.setdefault("saveat", 0.01)
    x = jnp.asarray(model.equilibrium_state(model.inputs(float(v[0]), track)) if x0 is None else x0)
    n = v.size
    amp = np.full((n, nw), np.nan)
    mean = np.full((n, nw), np.nan)
    final = np.full((n, x.shape[0]), np.nan)
    status = np.zeros(n, np.int32)
    for k, speed in enumerate(v):
        sol = simulate(model, track, float(speed), t_step, x0=x, outputs=outputs, **kw)
        status[k] = int(sol.status)
        if status[k] != SUCCESS:
            status[k:] = status[k]
            break
        ts = np.asarray(sol.ts)
        y = np.stack([np.asarray(sol.outputs[o]) for o in outputs])
        last = ts >= ts[-1] - tail
        amp[k] = 0.5 * (y[:, last].max(axis=1) - y[:, last].min(axis=1))
        mean[k] = y[:, last].mean(axis=1)
        x = sol.ys[-1]
        final[k] = np.asarray(x)
    return SpeedSweep(speeds=jnp.asarray(v), amplitude=jnp.asarray(amp), mean=jnp.asarray(mean),
                      final_state=jnp.asarray(final), status=jnp.asarray(status), t_step=float(t_step), tail=tail)
